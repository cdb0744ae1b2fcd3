"""Reporting: the JSON result, Markdown tables, CSV rows and MA-versus-threshold plots."""
from __future__ import annotations

import csv
import io
import json
import math
import re

import numpy as np

from .. import __version__, jsonread
from ..errors import ProblemsError
from .evaluate import PairResults
from .protocol import PROTOCOLS, get_protocol, number_key, protocol_from_dict, threshold_key
from .summary import (COVERAGE, MAP_SIZE_UNITS, MEDIAN_ERROR, RDS, SIDE, Metric, Report, Summary,
                      is_number, ma, scale_text)

RESULT_FORMAT = "ul14tools-result/1"
GROUPS = (("by_map_size", "map size"), ("by_place", "place"), ("by_height", "UAV height (m)"))
SHOWN_INCONSISTENT = 10


def _json_key(group) -> str:
    """A group's key in the result JSON: the place, or the number as text (``"700"``)."""
    return group if isinstance(group, str) else threshold_key(group)


def to_dict(report: Report, submission: str | None = None) -> dict:
    """The result JSON (schema in ``docs/formats.md``); rds and ma are fractions in [0, 1]
    (the report's ``rds_fraction`` and ``ma_fraction``), group keys are text."""
    return {
        "format": RESULT_FORMAT,
        "tool": {"name": "ul14tools", "version": __version__},
        "protocol": report.protocol.name,
        "protocol_details": report.protocol.as_dict(),
        "dataset": {
            "fingerprint": report.fingerprint, "pairs": report.pairs, "queries": report.queries,
            "inconsistent_views": report.n_inconsistent,
            "inconsistency_tolerance_px": report.tolerance_px,
        },
        "submission": submission,
        "thresholds_m": list(report.thresholds),
        # only where the map sizes are metres: absent means pixels, so pixel results keep their bytes
        **({"map_size_unit": report.map_size_unit} if report.map_size_unit != "px" else {}),
        "overall": report.overall.as_dict(),
        **{attr: {_json_key(k): s.as_dict() for k, s in getattr(report, attr).items()}
           for attr, _ in GROUPS},
    }


def to_json(report: Report, submission: str | None = None) -> str:
    return json.dumps(to_dict(report, submission), indent=2, allow_nan=False) + "\n"


def markdown_metrics(thresholds) -> list[Metric]:
    """The metric columns of a Markdown table of ``ul14 score``, in their order."""
    return [COVERAGE, SIDE, RDS, *(ma(k) for k in thresholds), MEDIAN_ERROR]


def csv_metrics(thresholds) -> list[Metric]:
    """The metric columns of the CSV of ``ul14 score`` (after count and covered)."""
    return [RDS, *(ma(k) for k in thresholds), MEDIAN_ERROR, SIDE]


def tables(report: Report) -> list[tuple[str, list[str], list[list[str]]]]:
    """The tables ``ul14 score`` prints, as (title, header, rows of cell texts): overall, then
    one per group. The Markdown and the server's team page are both drawn from these."""
    columns = markdown_metrics(report.thresholds)

    def table(title, label, rows):
        head = [label, "pairs"] + [m.label for m in columns]
        # an infinite median (more than half the pairs unpredicted) prints as such
        return title, head, [[str(name), str(s.count)] + [m.text(m.shown(s), missing="inf") for m in columns]
                             for name, s in rows.items()]

    out = [table("Overall", "", {"all": report.overall})]
    for attr, label in GROUPS:
        if attr == "by_map_size":
            label = f"{label} ({report.map_size_unit})"
        out.append(table(f"By {label}", label, getattr(report, attr)))
    return out


def to_markdown(report: Report) -> str:
    """Tables with RDS x 100 and MA in %, as the paper prints them."""
    p = report.protocol
    lines = [
        f"## UL14 scores, protocol `{p.name}`", "",
        f"- protocol: {p.description}",
        f"- data set: `{report.fingerprint}`, {report.queries} queries, {report.pairs} pairs",
        "- RDS x 100; MA@K = % of pairs with error "
        f"{'<=' if p.inclusive else '<'} K metres",
    ]
    bad = report.inconsistent_views
    if bad:
        lines.append(f"- WARNING: {len(bad)} view(s) whose label, mapped through the corners, "
                     f"lies more than {report.tolerance_px:g} px from the UAV's GPS: their metre "
                     "errors mean nothing. First ones:")
        lines += [f"  - {q}/Satellite/{s}: {r:.1f} px" for q, s, r in bad[:SHOWN_INCONSISTENT]]
    else:
        lines.append(f"- ground truth consistent: every label lies within "
                     f"{report.tolerance_px:g} px of the UAV's GPS")
    lines.append("")
    for title, head, rows in tables(report):
        lines += [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(cells) + " |" for cells in rows] + [""]
    return "\n".join(lines)


def csv_group_by(attr: str, unit: str) -> str:
    """The ``group_by`` of a group's CSV rows: ``map_size`` (pixels, as always) or
    ``map_size_m`` where the map sizes are metres; ``place``, ``height``."""
    return "map_size_m" if attr == "by_map_size" and unit == "m" else attr[3:]


def to_csv(report: Report) -> str:
    """One row per group; rds and ma as fractions."""
    columns = csv_metrics(report.thresholds)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["protocol", "fingerprint", "group_by", "group", "count", "covered"]
                    + [m.name for m in columns])
    rows = [("overall", "all", report.overall)]
    for attr, _ in GROUPS:
        rows += [(csv_group_by(attr, report.map_size_unit), name, s) for name, s in getattr(report, attr).items()]
    for group_by, name, s in rows:
        writer.writerow([report.protocol.name, report.fingerprint, group_by, name, s.count,
                         s.covered] + [repr(m.read(s)) for m in columns])
    return out.getvalue()


def plot_png(results: PairResults, report: Report) -> bytes:
    """MA-versus-threshold curves, one per map size and one overall, as PNG bytes."""
    from ..plotting import style

    with style() as plt:
        top = max(max(report.thresholds), 1.0)
        ks = np.linspace(0.0, top, 401)
        err = results.error_m
        hits = results.protocol.hits
        sizes = results.truth.scale
        fig, ax = plt.subplots(figsize=(9.5, 5), dpi=100)
        cmap = plt.get_cmap("viridis")
        names = list(report.by_map_size)
        for i, name in enumerate(names):
            e = np.sort(err[sizes == float(name)])
            ax.plot(ks, [hits(e, k).mean() * 100 for k in ks], color=cmap(i / max(len(names) - 1, 1)),
                    lw=1.2, label=f"map size {scale_text(name, report.map_size_unit)}")
        ax.plot(ks, [hits(err, k).mean() * 100 for k in ks], color="black", lw=2.5, label="overall")
        ax.set_xlabel("threshold K (m)")
        ax.set_ylabel("MA@K (%)")
        ax.set_xlim(0, top)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.set_title(f"MA versus threshold, protocol {report.protocol.name}")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        return buf.getvalue()


# --- the one reader of result files ------------------------------------------------------

FINGERPRINT = re.compile(r"^sha256:[0-9a-f]{64}$")
#: What a summary of a result file must hold (``coverage`` is derived, checked when present).
SUMMARY_KEYS = ("count", "covered", RDS.name, "ma", MEDIAN_ERROR.name, SIDE.name)
DATASET_COUNTS = ("pairs", "queries", "inconsistent_views")


class ResultError(ProblemsError):
    what = "not a sound result file"


def _unique_keys(pairs):
    obj = {}
    for key, value in pairs:
        if key in obj:
            raise ValueError(f"duplicate key {key!r}")
        obj[key] = value
    return obj


def _no_constants(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(text: str):
    """JSON as result files hold it: a repeated key or NaN / Infinity is an error."""
    return jsonread.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constants)


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _positive_number(key: str) -> float | None:
    """``key`` as a threshold or map size: a finite number > 0, else None."""
    try:
        value = float(key)
    except ValueError:
        return None
    return value if math.isfinite(value) and value > 0 else None


def _ma_problems(data, where: str) -> list[str]:
    if not isinstance(data, dict) or not data:
        return [f"{where}: expected an object of threshold -> fraction"]
    problems, seen = [], {}
    for key, value in data.items():
        k = _positive_number(key)
        if k is None:
            problems.append(f"{where}: key {key!r} is not a threshold in metres (a positive number)")
        elif k in seen:
            problems.append(f"{where}: key {key!r} is the threshold of key {seen[k]!r} again")
        else:
            seen[k] = key
            why = ma(k).problem(value)
            if why:
                problems.append(f"{where}.{key}: {why}")
    return problems


def _summary_problems(data, where: str) -> list[str]:
    if not isinstance(data, dict):
        return [f"{where}: expected an object"]
    problems = [f"{where}: missing {key!r}" for key in SUMMARY_KEYS if key not in data]
    count, covered = data.get("count"), data.get("covered")
    if "count" in data and not _is_count(count):
        problems.append(f"{where}.count: must be a whole number >= 0, got {count!r}")
    if "covered" in data and not (_is_count(covered) and (not _is_count(count) or covered <= count)):
        problems.append(f"{where}.covered: must be a whole number in [0, count], got {covered!r}")
    for m in (COVERAGE, RDS, MEDIAN_ERROR, SIDE):
        why = m.problem(data[m.name]) if m.name in data else None
        if why:
            problems.append(f"{where}.{m.name}: {why}")
    coverage = data.get(COVERAGE.name)
    counts_sound = _is_count(count) and _is_count(covered) and 0 < count and covered <= count
    if counts_sound and coverage is not None and is_number(coverage) and 0 <= coverage <= 1 \
            and abs(coverage - covered / count) > 1e-9:
        problems.append(f"{where}.coverage: {coverage!r} disagrees with covered / count = "
                        f"{covered} / {count}")
    if "ma" in data:
        problems += _ma_problems(data["ma"], f"{where}.ma")
    return problems


def _protocol_problems(data: dict, where: str) -> list[str]:
    name, details = data.get("protocol"), data.get("protocol_details")
    if not isinstance(name, str) or name not in PROTOCOLS:
        return [f"{where}: protocol must be one of {', '.join(PROTOCOLS)}, got {name!r}"]
    if not (isinstance(details, dict) and details.get("name") == name):
        return [f"{where}: protocol_details must be an object naming protocol {name!r}"]
    try:
        protocol_from_dict(details)
    except ValueError as exc:
        return [f"{where}: {exc}"]
    return []


def _dataset_problems(dataset, where: str) -> list[str]:
    if not isinstance(dataset, dict) or not isinstance(dataset.get("fingerprint"), str) \
            or not FINGERPRINT.match(dataset["fingerprint"]):
        return [f"{where}: dataset.fingerprint must be 'sha256:' and 64 hex digits"]
    problems = []
    for key in DATASET_COUNTS:
        if key not in dataset:
            problems.append(f"{where}: missing 'dataset.{key}'")
        elif not _is_count(dataset[key]):
            problems.append(f"{where}: dataset.{key}: must be a whole number >= 0, got {dataset[key]!r}")
    tolerance = dataset.get("inconsistency_tolerance_px")
    if not (is_number(tolerance) and tolerance >= 0):
        problems.append(f"{where}: dataset.inconsistency_tolerance_px: must be a number >= 0, got {tolerance!r}")
    return problems


def _key_problem(attr: str, name: str, seen: dict, unit: str = "px") -> str | None:
    """Why ``name`` cannot key a group of ``attr`` (its keys read back as numbers, so "700" and
    "700.0" would be one group); records the number in ``seen``."""
    if attr == "by_place":
        return None
    number = _positive_number(name) if attr == "by_map_size" else _height(name)
    if number is None:
        what = "a positive number of metres" if unit == "m" else "a positive number"
        return (f"key {name!r} is not a map size ({what})" if attr == "by_map_size"
                else f"key {name!r} is not a UAV height (a whole number of metres)")
    if number in seen:
        return f"key {name!r} is the group of key {seen[number]!r} again"
    seen[number] = name
    return None


def _group_problems(data: dict, where: str) -> list[str]:
    problems = []
    for attr, _ in GROUPS:
        rows = data.get(attr)
        if not isinstance(rows, dict):
            problems.append(f"{where}: missing {attr!r}" if rows is None
                            else f"{where}: {attr}: expected an object of group -> summary")
            continue
        seen: dict = {}
        for name, summary in rows.items():
            why = _key_problem(attr, name, seen, data.get("map_size_unit", "px"))
            if why:
                problems.append(f"{where}: {attr}: {why}")
            problems += _summary_problems(summary, f"{where}: {attr}.{name}")
    return problems


def result_problems(data, where: str) -> list[str]:
    """Every problem of a parsed result file, each naming ``where`` and the field; empty when
    :func:`read_result` can read it."""
    if not isinstance(data, dict):
        return [f"{where}: expected a result object"]
    if data.get("format") != RESULT_FORMAT:
        return [f"{where}: not a ul14tools result file: format must be {RESULT_FORMAT!r}, "
                f"got {data.get('format')!r}"]
    problems = _protocol_problems(data, where) + _dataset_problems(data.get("dataset"), where)
    thresholds = data.get("thresholds_m")
    if not (isinstance(thresholds, list) and all(is_number(t) and t > 0 for t in thresholds)):
        problems.append(f"{where}: thresholds_m must be a list of numbers > 0, got {thresholds!r}")
    unit = data.get("map_size_unit", "px")
    if unit not in MAP_SIZE_UNITS:
        problems.append(f"{where}: map_size_unit must be one of {', '.join(map(repr, MAP_SIZE_UNITS))} "
                        f"(absent: 'px'), got {unit!r}")
    if "overall" not in data:
        problems.append(f"{where}: missing 'overall'")
    else:
        problems += _summary_problems(data["overall"], f"{where}: overall")
    return problems + _group_problems(data, where)


def _height(key: str) -> int | None:
    """``key`` as a UAV height: a whole number of metres written as one ("80"), else None."""
    return int(key) if re.fullmatch(r"0|[1-9][0-9]*", key) else None


#: How each group's keys read back: numbers as numbers, as :func:`summarize` keys them.
GROUP_KEYS = {"by_map_size": lambda k: number_key(float(k)), "by_place": str, "by_height": _height}


def _summary_from(data: dict) -> Summary:
    median = data[MEDIAN_ERROR.name]
    return Summary(count=data["count"], covered=data["covered"], rds_fraction=float(data[RDS.name]),
                   ma_fraction={float(k): float(v) for k, v in data["ma"].items()},
                   median_error_m=float("inf") if median is None else float(median),
                   side_m=float(data[SIDE.name]))


def read_result(source, where: str | None = None) -> Report:
    """A :class:`Report` from a result file written by ``ul14 score --json`` (a path), or from
    its parsed dict (``where`` names it in refusals); the inverse of :func:`to_dict` (without
    the per-pair table, which the file does not hold). A file that is not sound is refused
    with every problem, each naming the file and the field (:class:`ResultError`)."""
    if not isinstance(source, dict):
        where = where or str(source)
        try:
            with open(source, encoding="utf-8") as f:
                source = parse_json(f.read())
        except (OSError, ValueError) as exc:
            raise ResultError([f"{where}: unreadable result file: {exc}"]) from None
    where = where or "result"
    problems = result_problems(source, where)
    if problems:
        raise ResultError(problems)
    dataset = source["dataset"]
    return Report(
        protocol=get_protocol(source["protocol"]), fingerprint=dataset["fingerprint"],
        pairs=dataset["pairs"], queries=dataset["queries"],
        thresholds=tuple(float(k) for k in source["thresholds_m"]),
        overall=_summary_from(source["overall"]),
        **{attr: {GROUP_KEYS[attr](k): _summary_from(v) for k, v in source[attr].items()}
           for attr, _ in GROUPS},
        tolerance_px=float(dataset["inconsistency_tolerance_px"]),
        inconsistent_count=dataset["inconsistent_views"],
        map_size_unit=source.get("map_size_unit", "px"))
