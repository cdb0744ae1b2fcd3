"""Reporting: the JSON result, Markdown tables, CSV rows and MA-versus-threshold plots."""
from __future__ import annotations

import csv
import io
import json

import numpy as np

from .. import __version__
from .evaluate import PairResults
from .protocol import protocol_from_dict
from .summary import Report, Summary, threshold_key

RESULT_FORMAT = "ul14tools-result/1"
GROUPS = (("by_map_size", "map size"), ("by_place", "place"), ("by_height", "UAV height (m)"))
SHOWN_INCONSISTENT = 10


def to_dict(report: Report, submission: str | None = None) -> dict:
    """The result JSON (schema in ``docs/formats.md``); rds and ma are fractions in [0, 1]."""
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
        "overall": report.overall.as_dict(),
        **{attr: {k: s.as_dict() for k, s in getattr(report, attr).items()}
           for attr, _ in GROUPS},
    }


def to_json(report: Report, submission: str | None = None) -> str:
    return json.dumps(to_dict(report, submission), indent=2, allow_nan=False) + "\n"


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def _table(title: str, label: str, rows: dict[str, Summary], thresholds) -> list[str]:
    keys = [float(k) for k in thresholds]
    head = [label, "pairs", "coverage %", "side (m)", "RDS"] + [f"MA@{threshold_key(k)}" for k in keys] \
        + ["median error (m)"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]
    for name, s in rows.items():
        median = f"{s.median_error_m:.2f}" if np.isfinite(s.median_error_m) else "inf"
        cells = [name, str(s.count), _pct(s.coverage), f"{s.side_m:.1f}", _pct(s.rds)] \
            + [_pct(s.ma[k]) for k in keys] + [median]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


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
    lines += _table("Overall", "", {"all": report.overall}, report.thresholds)
    for attr, label in GROUPS:
        lines += _table(f"By {label}", label, getattr(report, attr), report.thresholds)
    return "\n".join(lines)


def to_csv(report: Report) -> str:
    """One row per group; rds and ma as fractions."""
    keys = [float(k) for k in report.thresholds]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["protocol", "fingerprint", "group_by", "group", "count", "covered", "rds"]
                    + [f"ma@{threshold_key(k)}" for k in keys] + ["median_error_m", "side_m"])
    rows = [("overall", "all", report.overall)]
    for attr, _ in GROUPS:
        rows += [(attr[3:], name, s) for name, s in getattr(report, attr).items()]
    for group_by, name, s in rows:
        writer.writerow([report.protocol.name, report.fingerprint, group_by, name, s.count,
                         s.covered, repr(s.rds)] + [repr(s.ma[k]) for k in keys]
                        + [repr(s.median_error_m), repr(s.side_m)])
    return out.getvalue()


def plot_png(results: PairResults, report: Report) -> bytes:
    """MA-versus-threshold curves, one per map size and one overall, as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = max(max(report.thresholds), 1.0)
    ks = np.linspace(0.0, top, 401)
    err = results.error_m
    hits = results.protocol.hits
    sizes = results.truth.map_size
    fig, ax = plt.subplots(figsize=(9.5, 5), dpi=100)
    cmap = plt.get_cmap("viridis")
    names = list(report.by_map_size)
    for i, name in enumerate(names):
        e = np.sort(err[sizes == float(name)])
        ax.plot(ks, [hits(e, k).mean() * 100 for k in ks], color=cmap(i / max(len(names) - 1, 1)),
                lw=1.2, label=f"map size {name}")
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


def _summary_from(data, where: str) -> Summary:
    try:
        median = data["median_error_m"]
        return Summary(count=int(data["count"]), covered=int(data["covered"]), rds=float(data["rds"]),
                       ma={float(k): float(v) for k, v in data["ma"].items()},
                       median_error_m=float("inf") if median is None else float(median),
                       side_m=float(data["side_m"]))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{where}: not a summary of a result file ({exc!r})") from None


def read_result(source) -> Report:
    """A :class:`Report` from a result file written by ``ul14 score --json`` (a path), or from
    its parsed dict; the inverse of :func:`to_dict` (without the per-pair table, which the file
    does not hold)."""
    where = "result"
    if not isinstance(source, dict):
        where = str(source)
        try:
            with open(source, encoding="utf-8") as f:
                source = json.load(f)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{where}: unreadable result file: {exc}") from None
    if not isinstance(source, dict) or source.get("format") != RESULT_FORMAT:
        raise ValueError(f"{where}: not a ul14tools result file (format {RESULT_FORMAT})")
    try:
        try:
            protocol = protocol_from_dict(source["protocol_details"])
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        dataset = source["dataset"]
        return Report(
            protocol=protocol, fingerprint=dataset["fingerprint"], pairs=int(dataset["pairs"]),
            queries=int(dataset["queries"]),
            thresholds=tuple(float(k) for k in source["thresholds_m"]),
            overall=_summary_from(source["overall"], f"{where}: overall"),
            **{attr: {k: _summary_from(v, f"{where}: {attr}.{k}") for k, v in source[attr].items()}
               for attr, _ in GROUPS},
            tolerance_px=float(dataset["inconsistency_tolerance_px"]),
            inconsistent_count=int(dataset["inconsistent_views"]))
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{where}: incomplete result file (missing {exc})") from None
