"""View sizes given in metres (``--map-sizes-m``, ``--train-window-m``): converted to whole
downsampled pixels with each orthophoto's own ground resolution, and checked against the same
pixel bounds as ``--map-sizes`` / ``--train-window``.

The ground resolution of an orthophoto is taken at its centre: the WGS84 geodesic length of one
downsampled pixel there along its column (north-south) and along its row (east-west), averaged,
so that a square view of that many pixels has the asked side as the mean of its two sides (the
two differ only where the orthophoto's pixels are not square on the ground). A size becomes
``floor(metres / resolution + 0.5)`` pixels: at the centre its side is within half a pixel of
the asked one.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

from ..bounds import Range
from ..geo import geodesic_m

if TYPE_CHECKING:
    from ..sources.orthophoto import Orthophoto

#: Metre sizes before conversion: positive and finite; the pixel bounds apply after it.
METRES = Range(0, 100_000, low_open=True, integer=False)


@lru_cache(maxsize=4096)
def ground_resolution_m(ortho: Orthophoto, downsample: int) -> float:
    """Metres per downsampled pixel at the centre of ``ortho``: the mean of its north-south and
    east-west geodesic lengths."""
    row, col, half = ortho.height / 2, ortho.width / 2, downsample / 2
    north, lon = ortho.source_px_to_latlon(row - half, col)
    south, _ = ortho.source_px_to_latlon(row + half, col)
    lat, west = ortho.source_px_to_latlon(row, col - half)
    _, east = ortho.source_px_to_latlon(row, col + half)
    ns, ew = geodesic_m([north, lat], [lon, west], [south, lat], [lon, east])  # arrays: it loops over them
    return float(ns + ew) / 2


def to_px(metres: float, resolution_m: float) -> int:
    """Whole pixels nearest ``metres`` (halves round up)."""
    return int(math.floor(metres / resolution_m + 0.5))


def metres_text(value: float) -> str:
    """A ground length as a report prints it: whole metres from 100 m, else 3 digits."""
    return f"{value:.0f}" if value >= 100 else f"{value:.3g}"


def size_problem(flag: str, sizes_m, bound: Range, max_per_side: int, orthos, downsample: int) -> str | None:
    """Why ``sizes_m`` (metres) cannot be built on ``orthos`` (the build's orthophotos): the
    first orthophoto on which one converts to a pixel size outside ``bound``, or to more than
    ``max_per_side`` x its longest (downsampled) side; None when every size fits everywhere."""
    bad = []
    for ortho in sorted(orthos, key=lambda o: str(o.path)):
        res = ground_resolution_m(ortho, downsample)
        side = max(ortho.height, ortho.width) // downsample
        px = [to_px(m, res) for m in sizes_m]
        where = f"on {ortho.path} ({res:.3g} m per px after --downsample {downsample})"
        big = [(m, p) for m, p in zip(sizes_m, px) if bound.high is not None and p > bound.high]
        small = [(m, p) for m, p in zip(sizes_m, px) if bound.low is not None and p < bound.low]
        padded = [(m, p) for m, p in zip(sizes_m, px) if p > max_per_side * side]
        if big:
            needed = math.ceil(downsample * max(p for _, p in big) / bound.high)
            fix = f"give --downsample {needed} or more" if needed <= 64 else "give smaller sizes"
            bad.append(f"{_listed(flag, big)} {where}: above the largest view of {bound.high:g} px; {fix}")
        elif small:
            fix = "give a smaller --downsample or larger sizes" if downsample > 1 else "give larger sizes"
            bad.append(f"{_listed(flag, small)} {where}: below the smallest view of {bound.low:g} px; {fix}")
        elif padded:
            bad.append(f"{_listed(flag, padded)} {where}: more than {max_per_side} x its longest side "
                       f"({side} px); a larger view is nearly all padding")
    if not bad:
        return None
    return bad[0] + (f" (and {len(bad) - 1} more orthophoto(s))" if len(bad) > 1 else "")


def _listed(flag: str, pairs) -> str:
    return f"{flag} {','.join(f'{m:g}' for m, _ in pairs)} = {','.join(str(p) for _, p in pairs)} px"


def describe(label: str, sizes_px_of, sizes_m, orthos, downsample: int,
             name=str) -> tuple[str | None, list[dict]]:
    """(one summary line, a record per orthophoto) of the sizes of a build: ``sizes_px_of(o)``
    gives the pixel sizes on orthophoto ``o``; ``sizes_m`` the asked metres (None: a pixel
    build, whose metres are shown); ``name(path)`` the orthophoto as its record names it (the
    build gives its path relative to SRC, as ``sources.json`` names it). Several orthophotos
    give ranges."""
    orthos = sorted(orthos, key=lambda o: str(o.path))
    if not orthos:
        return None, []
    records = []
    for ortho in orthos:
        res = ground_resolution_m(ortho, downsample)
        px = list(sizes_px_of(ortho))
        records.append({"orthophoto": name(ortho.path), "m_per_px": res, "px": px,
                        "m": list(sizes_m) if sizes_m is not None else [p * res for p in px]})
    items = []
    for k in range(len(records[0]["px"])):
        px = sorted({r["px"][k] for r in records})
        if sizes_m is not None:
            items.append(f"{sizes_m[k]:g} m = {_span(px, str)} px")
        else:
            m = sorted(r["m"][k] for r in records)
            items.append(f"{px[0]} px = {_span([m[0], m[-1]], metres_text)} m")
    res = sorted(r["m_per_px"] for r in records)
    where = f"{len(records)} orthophoto(s), {_span([res[0], res[-1]], lambda v: f'{v:.3g}')} m per px " \
            f"after --downsample {downsample}"
    return f"{label}: {', '.join(items)} ({where})", records


def _span(values, text) -> str:
    low, high = text(values[0]), text(values[-1])
    return low if low == high else f"{low}-{high}"
