#!/usr/bin/env python3
"""Benchmark ``ul14 score`` end to end on a UL14-sized test split, against a naive loop.

What it does (all in one run):

1. writes a fixture test split the size of UL14's test set (2,331 queries x 12 views =
   27,972 satellite views, 400 x 400 JPEGs on disk) with ``ul14tools.fixtures`` (timed
   separately: set-up, not measurement);
2. writes a pixel predictions CSV: labels plus gaussian noise, clipped inside the image;
3. times ``python -m ul14tools.cli score --data DIR --pred preds.csv --json out.json`` as a
   whole process, (a) with the split's ``manifest.json`` and (b) with it moved away, so every
   image header is read;
4. times, also as a whole process, a naive per-pair loop written from the formulas of the
   ``ul14`` protocol in docs/metrics.md (the authors' newest script: "From a pixel to a
   position", "Metre error", "Relative distance score (RDS)", "Metre-level accuracy (MA@K)"):
   per prediction row it re-reads the query's ``labels.json`` and ``GPS_info.json`` and
   decodes the satellite image with ``cv2.imread`` to get its size, the way the authors'
   evaluation script works;
5. checks that the naive RDS and MA values equal the harness's (RDS to 1e-9 relative, MA
   exactly) and exits 1 with a FAILED line otherwise;
6. prints a Markdown table (and writes it to ``--out-md``) with machine information.

Run:  .venv/bin/python benchmarks/bench_score.py [--queries 2331] [--repeats 3] [--out-md F]
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine_info, write_markdown  # benchmarks/common.py

VIEWS_PER_QUERY = 12
HEIGHTS = (80, 90, 100)
THRESHOLDS = (3, 5, 10, 20, 30, 40, 50)
IMAGE_SIZE = 400
NOISE_PX = 15.0  # standard deviation of the prediction noise, in pixels
PRED_SEED = 1
SPLIT_SEED = 0
RDS_REL_TOL = 1e-9
TARGET_SECONDS = 2.0
TARGET_SPEEDUP = 5.0

# --------------------------------------------------------------------------------------------
# The naive loop.  Deliberately independent of ul14tools: plain json/csv/math and cv2.
# --------------------------------------------------------------------------------------------
EARTH_RADIUS_M = 6378137.0
RDS_K = 10.0


def _haversine_m(lat1, lon1, lat2, lon2):
    phi1 = math.radians(lat1)
    phi2 = math.radians(lat2)
    dphi = phi2 - phi1
    dlam = math.radians(lon2 - lon1)
    a = math.sin(dphi / 2) ** 2 + math.cos(phi1) * math.cos(phi2) * math.sin(dlam / 2) ** 2
    a = min(max(a, 0.0), 1.0)
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a))


def naive_score(data_dir, pred_csv) -> dict:
    """Score pixel predictions pair by pair, re-reading every file for every row."""
    import cv2

    n = 0
    rds_sum = 0.0
    hits = [0] * len(THRESHOLDS)
    with open(pred_csv, newline="", encoding="utf-8") as f:
        for rec in csv.DictReader(f):
            query, sat = rec["query"], rec["satellite"]
            row, col = float(rec["row"]), float(rec["col"])
            folder = os.path.join(data_dir, query)
            with open(os.path.join(folder, "labels.json"), encoding="utf-8") as fh:
                labels = json.load(fh)
            with open(os.path.join(folder, "GPS_info.json"), encoding="utf-8") as fh:
                gps = json.load(fh)
            img_path = os.path.join(folder, "Satellite", sat)
            img = cv2.imread(img_path)
            if img is None:
                raise SystemExit(f"naive loop: cannot read image {img_path}")
            h, w = img.shape[:2]
            label_row, label_col = (float(v) for v in labels[sat])
            info = gps["Satellite"][sat]
            tl_n, tl_e = float(info["tl_N"]), float(info["tl_E"])
            br_n, br_e = float(info["br_N"]), float(info["br_E"])
            uav_lat, uav_lon = float(gps["UAV"]["N"]), float(gps["UAV"]["E"])
            lat = tl_n - (tl_n - br_n) * row / h
            lon = tl_e + (br_e - tl_e) * col / w
            err = _haversine_m(uav_lat, uav_lon, lat, lon)
            dr = (row - label_row) / h
            dc = (col - label_col) / w
            rds_sum += math.exp(-RDS_K * math.sqrt((dr * dr + dc * dc) / 2.0))
            for i, k in enumerate(THRESHOLDS):
                if err <= k:
                    hits[i] += 1
            n += 1
    if n == 0:
        raise SystemExit(f"naive loop: {pred_csv} holds no predictions")
    return {"pairs": n, "rds": rds_sum / n,
            "ma": {f"{k:g}": hits[i] / n for i, k in enumerate(THRESHOLDS)}}


# --------------------------------------------------------------------------------------------
# Set-up: fixture split and predictions.
# --------------------------------------------------------------------------------------------
def make_split(dest: Path, n_queries: int):
    """UL14-sized fixture: all DEFAULT_PLACES x 3 heights, trimmed to exactly ``n_queries``."""
    from ul14tools.fixtures import DEFAULT_PLACES, FixtureSpec, make_test_split
    from ul14tools.layout import TestSplit
    from ul14tools.manifest import write_manifest

    groups = len(DEFAULT_PLACES) * len(HEIGHTS)
    per_group = math.ceil(n_queries / groups)
    spec = FixtureSpec(queries_per_group=per_group, places=DEFAULT_PLACES, heights=HEIGHTS,
                       image_size=IMAGE_SIZE, write_manifest=False)
    split = make_test_split(dest, seed=SPLIT_SEED, spec=spec)
    generated = len(split.queries)
    # Trim the surplus one query per group (highest index), so groups differ by at most one.
    surplus = generated - n_queries
    drop = set()
    if surplus > 0:
        by_group: dict = {}
        for q in split.queries:
            by_group.setdefault((q.place, q.uav_height), []).append(q)
        for members in list(by_group.values())[:surplus]:
            drop.add(max(members, key=lambda q: q.index).name)
    for name in sorted(drop):
        shutil.rmtree(dest / name)
    split = TestSplit(split.root, tuple(q for q in split.queries if q.name not in drop))
    write_manifest(split)
    return split, {"per_group": per_group, "groups": groups, "generated": generated,
                   "dropped": len(drop), "places": len(DEFAULT_PLACES)}


def write_predictions(path: Path, split) -> None:
    import numpy as np

    from ul14tools.fixtures import write_predictions_csv

    views = [v for q in split.queries for v in q.views]
    rng = np.random.default_rng(PRED_SEED)
    h = np.array([v.height for v in views], dtype=float)
    w = np.array([v.width for v in views], dtype=float)
    rows = np.array([v.label_row for v in views]) + rng.normal(0.0, NOISE_PX, len(views))
    cols = np.array([v.label_col for v in views]) + rng.normal(0.0, NOISE_PX, len(views))
    write_predictions_csv(path, split, np.clip(rows, 0.0, h - 1), np.clip(cols, 0.0, w - 1))


# --------------------------------------------------------------------------------------------
# Measurement.
# --------------------------------------------------------------------------------------------
def time_process(cmd: list[str], repeats: int, label: str) -> list[float]:
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        elapsed = time.perf_counter() - start
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
            raise SystemExit(f"FAILED: {label} exited {proc.returncode}: {' '.join(cmd)}")
        times.append(elapsed)
        print(f"  {label}: run {i + 1}/{repeats}: {elapsed:.3f} s", flush=True)
    return times


def compare(naive: dict, harness: dict, label: str) -> list[str]:
    """Differences between the naive result and the harness's out.json ("overall")."""
    problems = []
    overall = harness["overall"]
    if harness["dataset"]["pairs"] != naive["pairs"]:
        problems.append(f"{label}: pairs {harness['dataset']['pairs']} != naive {naive['pairs']}")
    r_h, r_n = overall["rds"], naive["rds"]
    if not abs(r_h - r_n) <= RDS_REL_TOL * max(abs(r_h), abs(r_n)):
        problems.append(f"{label}: RDS {r_h!r} != naive {r_n!r} "
                        f"(relative difference {abs(r_h - r_n) / max(abs(r_n), 1e-300):.3g})")
    for key, value in naive["ma"].items():
        got = overall["ma"].get(key)
        if got != value:
            problems.append(f"{label}: MA@{key} {got!r} != naive {value!r}")
    return problems


def _shown_path(path: str) -> str:
    """``path`` relative to the current folder when it lies inside it, else as given."""
    try:
        return Path(path).absolute().relative_to(Path.cwd()).as_posix()
    except ValueError:
        return path


def render(cases, naive_times, setup, info, args, pairs, n_queries, results) -> str:
    naive_best, naive_med = min(naive_times), statistics.median(naive_times)
    cpu = info["cpu_model"] or info["processor"] or "unknown"
    lines = [
        f"Data: fixture test split, {n_queries} queries x {VIEWS_PER_QUERY} views = {pairs} "
        f"pairs, {IMAGE_SIZE} x {IMAGE_SIZE} JPEG satellite images on disk "
        f"({setup['places']} places x {len(HEIGHTS)} heights, queries_per_group = "
        f"{setup['per_group']}: {setup['generated']} generated, {setup['dropped']} dropped). "
        f"Predictions: labels + N(0, {NOISE_PX:g} px) noise, clipped inside the image. "
        f"Each figure is one whole process (interpreter start included), {args.repeats} "
        f"timed runs after one untimed warm-up run, files in the page cache.",
        "",
        "| case | wall s (best) | wall s (median) | pairs/s (best) | speed-up vs naive (best / median) |",
        "|---|---|---|---|---|",
    ]
    for label, times in cases + [("naive per-pair loop (json + cv2.imread per pair)",
                                  naive_times)]:
        best, med = min(times), statistics.median(times)
        lines.append(f"| {label} | {best:.3f} | {med:.3f} | {pairs / best:,.0f} | "
                     f"{naive_best / best:.1f}x / {naive_med / med:.1f}x |")
    lines += [
        "",
        f"Fixture generation (set-up, not measured above): {setup['seconds']:.1f} s "
        f"(then os.sync(): {setup['sync_seconds']:.1f} s).",
        f"Results agree: naive loop vs harness, RDS {results['rds']:.6f} (to 1e-9 relative), "
        "MA@" + ",".join(results["ma"]) + " exactly equal: "
        + ", ".join(f"{100 * v:.2f}" for v in results["ma"].values()) + " %.",
        "",
        f"Machine: {cpu} ({info['machine']}; platform.processor() = "
        f"{info['processor']!r}), os.cpu_count() = {info['cpu_count']}"
        + (f" ({info['usable_cpus']} usable)" if info["usable_cpus"] is not None else "")
        + f", {info['system']}, Python {info['python']}; load average before the timings "
        f"{info['loadavg']}; date {info['date']}.",
        "",
        f"Command: `{' '.join([_shown_path(sys.executable), _shown_path(sys.argv[0])] + args.argv)}`",
    ]
    return "\n".join(lines) + "\n"


def run_benchmark(args) -> int:
    owns_workdir = args.workdir is None
    workdir = Path(tempfile.mkdtemp(prefix="ul14-bench-")) if owns_workdir else Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    data = workdir / "test"
    if data.exists():
        raise SystemExit(f"{data}: already exists; give an empty --workdir (nothing was changed)")
    try:
        return _run(args, workdir, data)
    finally:
        if owns_workdir and not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
        else:
            print(f"kept {workdir}")


def _run(args, workdir: Path, data: Path) -> int:
    print(f"generating {args.queries} queries x {VIEWS_PER_QUERY} views under {data} ...",
          flush=True)
    t0 = time.perf_counter()
    split, setup = make_split(data, args.queries)
    setup["seconds"] = time.perf_counter() - t0
    pairs = split.n_views
    print(f"  {len(split.queries)} queries, {pairs} views in {setup['seconds']:.1f} s", flush=True)
    pred = workdir / "preds.csv"
    write_predictions(pred, split)
    del split
    # Flush the freshly written 2.5 GB so that its write-back does not overlap the timings.
    t0 = time.perf_counter()
    if hasattr(os, "sync"):
        os.sync()
    setup["sync_seconds"] = time.perf_counter() - t0

    try:
        loadavg = " / ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1 / 5 / 15 min)"
    except (AttributeError, OSError):
        loadavg = "n/a"
    results = {}
    cases = []
    score_cmd = [sys.executable, "-m", "ul14tools.cli", "score", "--data", str(data),
                 "--pred", str(pred), "--overwrite", "--json"]
    out_a = workdir / "out-manifest.json"
    # One untimed run first (file-system metadata caches, bytecode), the same for every case.
    time_process(score_cmd + [str(out_a)], 1, "warm-up (not counted)")
    cases.append(("`ul14 score`, manifest.json present",
                  time_process(score_cmd + [str(out_a)], args.repeats, "score (manifest)")))
    results["manifest"] = json.loads(out_a.read_text())

    manifest = data / ".ul14tools" / "manifest.json"  # ul14tools.splitmeta.manifest_path
    away = workdir / "manifest.json.away"
    out_b = workdir / "out-headers.json"
    os.replace(manifest, away)
    try:
        cases.append(("`ul14 score`, no manifest (reads 27,972 image headers)"
                      .replace("27,972", f"{pairs:,}"),
                      time_process(score_cmd + [str(out_b)], args.repeats, "score (headers)")))
    finally:
        os.replace(away, manifest)
    results["headers"] = json.loads(out_b.read_text())

    naive_out = workdir / "out-naive.json"
    naive_cmd = [sys.executable, str(Path(__file__).resolve()), "--naive-only", str(data),
                 str(pred), "--naive-json", str(naive_out)]
    naive_times = time_process(naive_cmd, args.repeats, "naive loop")
    naive = json.loads(naive_out.read_text())

    problems = compare(naive, results["manifest"], "with manifest") \
        + compare(naive, results["headers"], "without manifest")
    if results["manifest"]["dataset"]["fingerprint"] != results["headers"]["dataset"]["fingerprint"]:
        problems.append("fingerprint differs between the manifest and header cases")
    if problems:
        for p in problems:
            print(f"FAILED: {p}")
        return 1

    info = machine_info(loadavg)
    md = render(cases, naive_times, setup, info, args, pairs, args.queries, naive)
    print()
    print(md)
    best_a, med_a = min(cases[0][1]), statistics.median(cases[0][1])
    speedup = statistics.median(naive_times) / med_a
    verdict_t = "met" if med_a < TARGET_SECONDS else "MISSED"
    verdict_s = "met" if speedup >= TARGET_SPEEDUP else "MISSED"
    print(f"target: under {TARGET_SECONDS:g} s with manifest (median {med_a:.3f} s, best "
          f"{best_a:.3f} s): {verdict_t}; at least {TARGET_SPEEDUP:g}x faster than naive "
          f"(median {speedup:.1f}x): {verdict_s}")
    write_markdown(args.out_md, md)
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workdir", type=Path, default=None,
                        help="where to write the split, predictions and outputs (default: a "
                             "fresh temporary folder, removed at the end unless --keep; a "
                             "folder given here is kept)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary work folder")
    parser.add_argument("--queries", type=int, default=2331,
                        help="queries in the split (default 2331, UL14's test set)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per case (default 3)")
    parser.add_argument("--out-md", type=Path, default=None,
                        help="also write the Markdown result block here")
    parser.add_argument("--naive-only", nargs=2, metavar=("DATA", "PRED"), help=argparse.SUPPRESS)
    parser.add_argument("--naive-json", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.argv = argv
    if args.naive_only:
        result = naive_score(*args.naive_only)
        text = json.dumps(result, indent=2) + "\n"
        if args.naive_json is not None:
            args.naive_json.write_text(text, encoding="utf-8")
        else:
            sys.stdout.write(text)
        return 0
    if args.queries < 1 or args.repeats < 1:
        parser.error("--queries and --repeats must be at least 1")
    return run_benchmark(args)


if __name__ == "__main__":
    sys.exit(main())
