"""An experiment's results: ``results.json`` (every cell) and ``summary.md`` (per variant mean and
standard deviation over seeds, each variant against the baseline, the paper's figures beside)."""
from __future__ import annotations

import json
import re
import statistics
from pathlib import Path

from .. import atomic
from ..layout import read_test_split
from ..scoring.api import score
from ..scoring.compare import compare_runs
from ..scoring.protocol import DEFAULT_THRESHOLDS_M
from ..scoring.report import read_result, to_dict
from ..scoring.summary import threshold_key
from ..scoring.truth import GroundTruth
from .plan import Plan

RESULTS = "results.json"
SUMMARY = "summary.md"
MA_SHOWN = ("3", "5", "10", "20", "50")
_UNIT_WORDS = {"px": "pixels (px)", "m": "metres (m)"}


def _cell_result(out: Path, record: dict) -> dict:
    folder = out / "cells" / record["name"]
    entry = {k: record.get(k) for k in ("name", "variant", "model", "options", "seed", "done")}
    entry["commands"] = [s["command"] for s in record.get("steps", [])]
    entry["seconds"] = record.get("seconds")
    if record.get("done"):
        report = read_result(folder / "score.json")  # a damaged file: a ValueError naming it
        result = to_dict(report)
        entry["overall"] = {"rds": result["overall"]["rds"], "ma": result["overall"]["ma"]}
        entry["by_map_size"] = {k: {"rds": v["rds"], "ma": v["ma"]} for k, v in result["by_map_size"].items()}
        entry["map_size_unit"] = report.map_size_unit  # the keys of by_map_size: px, or m on a metre split
        authors = to_dict(read_result(folder / "score-authors.json"))
        entry["overall_authors_decode"] = {"rds": authors["overall"]["rds"], "ma": authors["overall"]["ma"]}
        checkpoint = folder / "run" / "last.pt"
        entry["checkpoint"] = str(checkpoint) if checkpoint.is_file() else None  # may be pruned
        entry["predictions"] = str(folder / "predictions.csv")
    return entry


def _map_size_unit(cells: list[dict]) -> str:
    """The unit of the finished cells' map sizes (``by_map_size`` keys): ``px`` (also with no
    cell finished) or ``m``; cells of one plan score one test split, so one unit."""
    units = sorted({c.get("map_size_unit", "px") for c in cells if c.get("done")})
    if len(units) > 1:
        raise ValueError(f"the cells' map sizes are in different units ({', '.join(units)}): "
                         "their by_map_size cannot be summarised together")
    return units[0] if units else "px"


def _mean_sd(values: list[float]) -> dict:
    return {"mean": statistics.fmean(values), "sd": statistics.stdev(values) if len(values) > 1 else None,
            "n": len(values)}


def _variant_stats(plan: Plan, cells: list[dict]) -> dict:
    stats = {}
    for v in plan.variants:
        done = [c for c in cells if c["variant"] == v.name and c.get("done")]
        if not done:
            stats[v.name] = {"seeds": [], "rds": None, "ma": {}}
            continue
        keys = list(done[0]["overall"]["ma"])
        stats[v.name] = {"seeds": [c["seed"] for c in done],
                         "rds": _mean_sd([c["overall"]["rds"] for c in done]),
                         "rds_authors_decode": _mean_sd([c["overall_authors_decode"]["rds"] for c in done]),
                         "ma": {k: _mean_sd([c["overall"]["ma"][k] for c in done]) for k in keys},
                         "seconds": _mean_sd([c["seconds"] for c in done])}
    return stats


def _comparisons(plan: Plan, cells: list[dict], test: Path) -> list[dict]:
    """Each variant against the baseline on the pooled predictions of the seeds both finished."""
    by = {(c["variant"], c["seed"]): c for c in cells if c.get("done")}
    truth = None
    out = []
    for v in plan.variants:
        if v.name == plan.baseline:
            continue
        seeds = [s for s in plan.seeds if (v.name, s) in by and (plan.baseline, s) in by]
        if not seeds:
            out.append({"variant": v.name, "seeds": [], "overall": None})
            continue
        truth = truth or GroundTruth.from_split(read_test_split(test))
        mine = [score(truth, by[(v.name, s)]["predictions"])[0] for s in seeds]
        base = [score(truth, by[(plan.baseline, s)]["predictions"])[0] for s in seeds]
        found, _ = compare_runs(mine, base, DEFAULT_THRESHOLDS_M, resamples=plan.resamples, seed=0)
        out.append({"variant": v.name, "seeds": seeds, "overall": found[("overall", "all")].as_dict(),
                    "by_map_size": {str(g): c.as_dict() for (kind, g), c in found.items() if kind == "by_map_size"}})
    return out


def _cell(text: str) -> str:
    """A name as a Markdown table cell shows it: a '|' would end the cell, a backtick open
    code."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("`", "\\`")


def _code(text: str) -> str:
    """A name as inline code, whatever backticks it holds: fenced by a longer run of them."""
    fence = "`" * (max(map(len, re.findall("`+", text)), default=0) + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _fmt(stat: dict | None) -> str:
    if not stat:
        return "-"
    sd = f" ± {100 * stat['sd']:.2f}" if stat["sd"] is not None else ""
    return f"{100 * stat['mean']:.2f}{sd}"


def _reported(v, key: str) -> str:
    value = v.reported.get("rds") if key == "rds" else v.reported.get("ma", {}).get(key)
    return f"{value:.2f}" if isinstance(value, (int, float)) else "-"


def to_markdown(plan: Plan, summary: dict, machine: str) -> str:
    stats, comps = summary["variants"], summary["comparisons"]
    lines = [f"## Experiment {_code(plan.name)}", "", plan.description, "",
             f"- plan: `{plan.path.name}` ({plan.digest[:19]}...), seeds {', '.join(map(str, plan.seeds))}, "
             f"budget: " + ", ".join(f"{k} {v}" for k, v in plan.budget.items()),
             f"- machine: {machine}",
             f"- map sizes (`by_map_size` in {RESULTS}) in {_UNIT_WORDS.get(summary.get('map_size_unit', 'px'), 'px')}",
             "- RDS x 100 and MA@K in %, mean ± standard deviation over seeds; the paper's figure "
             f"(\"reported\", {plan.reported_source or 'no source given'}) was measured on UL14 at "
             "the paper's settings, not on this plan's data", "",
             "| variant | model | seeds | RDS | " + " | ".join(f"MA@{k}" for k in MA_SHOWN)
             + " | RDS, authors' decoding | s per cell | RDS reported |",
             "|---|---|---|---|" + "---|" * len(MA_SHOWN) + "---|---|---|"]
    for v in plan.variants:
        s = stats[v.name]
        ma = [_fmt(s["ma"].get(k)) for k in MA_SHOWN]
        secs = f"{s['seconds']['mean']:.0f}" if s.get("seconds") else "-"
        lines.append(f"| {_cell(v.name)} | {v.model} | {len(s['seeds'])} | {_fmt(s['rds'])} | "
                     + " | ".join(ma) + f" | {_fmt(s.get('rds_authors_decode'))} | {secs} | "
                     f"{_reported(v, 'rds')} |")
    base = next(v for v in plan.variants if v.name == plan.baseline)
    lines += ["", f"### Against {_code(plan.baseline)} (paired over queries, seeds pooled)", "",
              "| variant | seeds | delta RDS | 95 % CI | p | better % | delta reported |",
              "|---|---|---|---|---|---|---|"]
    for c in comps:
        v = next(x for x in plan.variants if x.name == c["variant"])
        rep = v.reported.get("rds"), base.reported.get("rds")
        rep_delta = f"{rep[0] - rep[1]:+.2f}" if all(isinstance(x, (int, float)) for x in rep) else "-"
        if not c["overall"]:
            lines.append(f"| {_cell(v.name)} | 0 | - | - | - | - | {rep_delta} |")
            continue
        o = c["overall"]
        lo, hi = o["ci95"]["rds"]
        lines.append(f"| {_cell(v.name)} | {len(c['seeds'])} | {100 * o['delta']['rds']:+.2f} | "
                     f"[{100 * lo:+.2f}, {100 * hi:+.2f}] | {o['p_value']['rds']:.4f} | "
                     f"{100 * o['better_share']:.1f} | {rep_delta} |")
    missing = summary["missing"]
    if missing:
        lines += ["", f"Unfinished cells: {', '.join(map(_cell, missing))} (rerun the same command to resume)."]
    return "\n".join(lines) + "\n"


def _machine() -> str:
    import os
    import platform

    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model or platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, " \
           f"Python {platform.python_version()}"


def write_summary(plan: Plan, out: Path, records: list[dict], data: dict) -> dict:
    cells = [_cell_result(out, r) for r in records]
    missing = [c["name"] for c in cells if not c.get("done")]
    unit = _map_size_unit(cells)  # before any scoring: cells in two units are refused first
    summary = {"variants": _variant_stats(plan, cells),
               "comparisons": _comparisons(plan, cells, Path(data["test"])),
               "missing": missing, "thresholds_m": [threshold_key(k) for k in DEFAULT_THRESHOLDS_M],
               "map_size_unit": unit}
    results = {"format": "ul14tools-experiment/1", "plan": plan.as_dict(), "data": data,
               "cells": cells, "summary": summary}
    atomic.write_text(out / RESULTS, json.dumps(results, indent=2, allow_nan=False) + "\n")
    atomic.write_text(out / SUMMARY, to_markdown(plan, summary, _machine()))
    return results
