"""The corners file of the UL14 sources: one line per orthophoto,
``<name> TN<top lat> TE<left lon> BN<bottom lat> BE<right lon>``."""
from __future__ import annotations

import math
import re
from pathlib import Path

from .. import atomic
from ..errors import LayoutError
from ..geo import Corners

POSINFO_NAME = "PosInfo.txt"
_FIELD = re.compile(r"^(TN|TE|BN|BE)([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)$")


def parse_posinfo(path: Path, problems: list[str] | None = None) -> dict[str, Corners]:
    """{orthophoto name: corners}. Malformed lines are reported (file and line) and skipped;
    without a ``problems`` list the first one raises :class:`LayoutError`."""
    path = Path(path)
    local: list[str] = []
    out: dict[str, Corners] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        local.append(f"{path}: unreadable: {exc}")
        lines = []
    for no, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{path}: line {no}"
        parts = line.split()
        values = {}
        for token in parts[1:]:
            m = _FIELD.match(token)
            if m is None:
                local.append(f"{where}: cannot read {token!r}; expected TN<lat>, TE<lon>, BN<lat> or BE<lon>")
                break
            if m[1] in values:
                local.append(f"{where}: {m[1]} given twice")
                break
            values[m[1]] = float(m[2])
        else:
            missing = [k for k in ("TN", "TE", "BN", "BE") if k not in values]
            if len(parts) < 2 or missing:
                local.append(f"{where}: expected '<name> TN<lat> TE<lon> BN<lat> BE<lon>'"
                             + (f", missing {', '.join(missing)}" if missing else ""))
            elif not all(math.isfinite(v) for v in values.values()):
                local.append(f"{where}: corner values must be finite")
            elif not all(-90 <= values[k] <= 90 for k in ("TN", "BN")) \
                    or not all(-180 <= values[k] <= 180 for k in ("TE", "BE")):
                local.append(f"{where}: latitudes (TN, BN) must lie in [-90, 90] and "
                             "longitudes (TE, BE) in [-180, 180]")
            elif not (values["TN"] > values["BN"] and values["BE"] > values["TE"]):
                local.append(f"{where}: TN must be north of BN and BE east of TE")
            elif parts[0] in out:
                local.append(f"{where}: {parts[0]!r} listed twice")
            else:
                out[parts[0]] = Corners(tl_lon=values["TE"], tl_lat=values["TN"],
                                        br_lon=values["BE"], br_lat=values["BN"])
    if problems is None and local:
        raise LayoutError(local)
    if problems is not None:
        problems.extend(local)
    return out


def format_posinfo(entries: dict[str, Corners]) -> str:
    return "".join(f"{name} TN{c.tl_lat!r} TE{c.tl_lon!r} BN{c.br_lat!r} BE{c.br_lon!r}\n"
                   for name, c in sorted(entries.items()))


def write_posinfo(path: Path, entries: dict[str, Corners]) -> None:
    atomic.write_text(path, format_posinfo(entries))
