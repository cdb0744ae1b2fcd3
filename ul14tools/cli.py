"""The ``ul14`` command: a thin layer over the library, one subcommand per job."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .errors import ProblemsError

EXIT_INPUT = 2  # bad input: nothing was written
EXIT_INTERRUPTED = 130  # the shell's code for a command ended by Ctrl-C


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"thresholds must be numbers separated by commas: {text!r}")
    if not values or any(not (v > 0 and v != float("inf")) for v in values):
        raise argparse.ArgumentTypeError(f"thresholds must be positive and finite: {text!r}")
    return tuple(sorted(set(values)))


def _cmd_score(args) -> int:
    from .scoring import api

    api.score_files(args.data, args.pred, protocol=args.protocol, thresholds=args.thresholds,
                    allow_missing=args.allow_missing, json_path=args.json, csv_path=args.csv,
                    plot_path=args.plot, out=sys.stdout, overwrite=args.overwrite,
                    pairs_path=args.pairs)
    return 0


def _cmd_compare(args) -> int:
    from .scoring import api

    api.compare_files(args.data, args.pred, names=args.names.split(",") if args.names else None,
                      baseline=args.baseline, protocol=args.protocol, thresholds=args.thresholds,
                      resamples=args.resamples, seed=args.seed, json_path=args.json,
                      csv_path=args.csv, plot_path=args.plot, out=sys.stdout,
                      overwrite=args.overwrite)
    return 0


def _cmd_fixture(args) -> int:
    from .fixtures import FixtureSpec, UL14_MAP_SIZES, make_test_split

    spec = FixtureSpec(queries_per_group=args.queries, image_size=args.image_size,
                       map_sizes=UL14_MAP_SIZES[: args.views], swap_offsets=args.swap_offsets)
    split = make_test_split(args.dest, seed=args.seed, spec=spec)
    print(f"wrote {len(split.queries)} queries, {split.n_views} views to {args.dest}")
    print(f"fingerprint {split.fingerprint()}")
    return 0


def _cmd_manifest(args) -> int:
    from .layout import read_test_split
    from .manifest import write_manifest

    split = read_test_split(args.data)
    path = write_manifest(split)
    print(f"wrote {path}: {split.n_views} views, fingerprint {split.fingerprint()}")
    return 0


def _int_list(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas: {text!r}")
    if not values:
        raise argparse.ArgumentTypeError("expected at least one value")
    return values


def _cmd_build(args) -> int:
    from .builder import BuildOptions, build_split
    from .builder.runner import parse_shard
    from .builder.options import UL14_MAP_SIZES

    if bool(args.places) == args.all_places:
        print("ul14 build: name the places of this split with --places A,B, or give --all-places",
              file=sys.stderr)
        return EXIT_INPUT
    try:
        shard = parse_shard(args.shard)
        opts = BuildOptions(
            kind=args.kind, places=("*",) if args.all_places else tuple(args.places.split(",")),
            seed=args.seed, map_sizes=args.map_sizes or UL14_MAP_SIZES, cover_rate=args.cover_rate,
            out_size=args.out_size, downsample=args.downsample, train_window=args.train_window,
            train_format=args.train_format, uav_size=args.uav_size, uav_source=args.uav_source,
            positions_csv=str(args.positions) if args.positions else None, year=args.year)
    except ValueError as exc:
        print(f"ul14 build: {exc}", file=sys.stderr)
        return EXIT_INPUT
    result = build_split(args.src, args.dest, opts, workers=args.workers, shard=shard,
                         show_progress=not args.no_progress)
    for problem in result.problems:
        print(f"ul14 build: {problem}", file=sys.stderr)
    print(result.summary())
    return result.exit_code(keep_going=args.keep_going)


def _cmd_validate(args) -> int:
    from .validate import validate_split

    report = validate_split(args.data, views=args.views, tolerance_px=args.tolerance)
    print(report.summary())
    return 0 if report.ok else 1


def _cmd_synth(args) -> int:
    from .synth.tree import SynthSpec, write_synth_sources

    spec = SynthSpec(places=args.places, queries=args.queries, world_px=args.world_px)
    truth = write_synth_sources(args.src, seed=args.seed, spec=spec,
                                progress=lambda place: print(f"  wrote {place}", file=sys.stderr))
    print(f"wrote {len(truth['places'])} places, {len(truth['shots'])} UAV images to {args.src}")
    return 0


def _cmd_predict(args) -> int:
    if (args.method is None) == (args.checkpoint is None):
        print("ul14 predict: give either --method or --checkpoint", file=sys.stderr)
        return EXIT_INPUT
    if args.decode is not None and args.checkpoint is None:
        print("ul14 predict: --decode applies to --checkpoint only", file=sys.stderr)
        return EXIT_INPUT
    if args.checkpoint is not None:
        from .models.infer import decoded_outputs, predict_checkpoint

        decode = args.decode or "ours"
        predict_checkpoint(args.checkpoint, args.data, args.out, heatmaps=args.heatmaps,
                           overwrite=args.overwrite, show_progress=not args.no_progress, decode=decode)
        for name, path in decoded_outputs(args.out, decode).items():
            print(f"wrote {path} ({name} decoding)")
        return 0
    from .baselines.predict import predict_split

    result = predict_split(args.data, args.method, args.out, workers=args.workers, seed=args.seed,
                           fov_deg=args.fov, show_progress=not args.no_progress,
                           overwrite=args.overwrite)
    print(f"wrote {result.pairs} predictions to {result.path} in {result.seconds:.1f} s"
          + (f"; {result.fallbacks} fell back to NCC ({100 * result.fallback_share:.1f} %)"
             if args.method == "sift" else ""))
    return 0


def _cmd_overlay(args) -> int:
    from .leaderboard.overlay import render_overlay

    path = render_overlay(args.data, args.pred, args.out, views=args.views, protocol=args.protocol,
                          overwrite=args.overwrite, heatmaps=args.heatmaps)
    print(f"wrote {path}")
    return 0


def _cmd_leaderboard_add(args) -> int:
    from .leaderboard.board import add_entry

    path = add_entry(args.board, args.result, args.method, url=args.url, paper=args.paper,
                     notes=args.notes, new_dataset=args.new_dataset, example=args.example,
                     pairs=args.pairs, pipeline_check=args.pipeline_check)
    print(f"added {path}")
    return 0


def _cmd_leaderboard_render(args) -> int:
    from .leaderboard.render import render

    readme, index = render(args.board, args.out, overwrite=args.overwrite)
    print(f"wrote {readme} and {index}")
    return 0


def _cmd_export_mcap(args) -> int:
    from .export import export_mcap

    path = export_mcap(args.data, args.pred, args.out, protocol=args.protocol,
                       allow_missing=args.allow_missing, overwrite=args.overwrite,
                       method=args.method, max_side=args.max_side)
    print(f"wrote {path}")
    return 0


def _augment_list(text: str) -> tuple[str, ...]:
    from .models import AUGMENTATIONS  # the package's __init__ imports no torch

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in AUGMENTATIONS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown augmentation {bad[0]!r}; choose from {', '.join(AUGMENTATIONS)}")
    return names


def _cmd_train(args) -> int:
    from .models.train import TrainConfig, train

    options = {}
    if args.no_pyramid:
        options["pyramid"] = False
    if args.branches:
        options["branches"] = tuple(args.branches.split(","))
    if args.equal_fusion:
        options["fusion"] = "equal"
    if args.no_upsample:
        options["upsample"] = False
    if args.backbone:
        options["backbone"] = args.backbone
    if args.xcorr_scale is not None:
        options["xcorr_scale"] = args.xcorr_scale
    cfg = TrainConfig(model=args.model, data=str(args.data), out=str(args.out),
                      val=str(args.val) if args.val else None, epochs=args.epochs, batch_size=args.batch_size,
                      lr=args.lr, milestones=tuple(args.milestones), weight_decay=args.weight_decay,
                      drop_path=args.drop_path, center_r=args.center_r, negative_weight=args.negative_weight,
                      hanning=not args.balance_loss, sat_size=args.sat_size, uav_size=args.uav_size,
                      augment=args.augment, uav_input=args.uav_input,
                      pretrained=str(args.pretrained) if args.pretrained else None, model_options=options,
                      seed=args.seed, workers=args.workers, max_steps=args.max_steps)
    result = train(cfg, resume=args.resume, overwrite=args.overwrite, show_progress=not args.no_progress)
    print(f"trained {result['epochs']} epoch(s), {result['step']} steps; checkpoint {result['checkpoint']}")
    return 0


def _cmd_models_summary(args) -> int:
    try:
        from .models.summary import summarize_model, to_markdown
    except ImportError as exc:
        print(f"ul14 models: the models extra is not installed ({exc}); pip install 'ul14tools[models]'",
              file=sys.stderr)
        return EXIT_INPUT
    import json

    def progress(message: str) -> None:  # the counts take about a minute: say what is running
        print(f"ul14 models summary: {message} ...", file=sys.stderr, flush=True)

    rows = [summarize_model(name, progress=progress) for name in args.model]
    print(json.dumps(rows, indent=2) if args.json else to_markdown(rows), end="" if not args.json else "\n")
    return 0


def _cmd_experiment_run(args) -> int:
    from .experiment.plan import load_plan
    from .experiment.runner import run_plan

    plan = load_plan(args.plan)
    results = run_plan(plan, args.out, jobs=args.jobs)
    missing = results["summary"]["missing"]
    print(f"wrote {Path(args.out) / 'results.json'} and {Path(args.out) / 'summary.md'}: "
          f"{len(results['cells']) - len(missing)} of {len(results['cells'])} cells finished")
    return 1 if missing else 0


def _cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), seed=args.seed, stream=sys.stdout, models=args.models)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ul14", description="Build, score and compare UL14-style UAV localisation.")
    parser.add_argument("--version", action="version", version=f"ul14tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("score", help="score predictions on a test split",
                       description="Score a predictions file against a UL14 test or val split.")
    p.add_argument("--data", required=True, type=Path,
                   help="the folder holding the query folders, e.g. UL14/test")
    p.add_argument("--pred", required=True, type=Path,
                   help="predictions: .csv or .jsonl (query,satellite,row,col or "
                        "query,satellite,lat,lon) or the authors' GPS_pred_gt.json")
    p.add_argument("--protocol", default="ul14", choices=("ul14", "geodesic"),
                   help="ul14: the authors' newest script (default); geodesic: pixel centres "
                        "and WGS84 geodesic distance")
    p.add_argument("--thresholds", type=_thresholds, default=(3, 5, 10, 20, 30, 40, 50),
                   help="MA thresholds in metres, comma separated (default 3,5,10,20,30,40,50)")
    p.add_argument("--allow-missing", action="store_true",
                   help="score missing pairs as failures (RDS 0, infinite error) instead of refusing")
    p.add_argument("--json", type=Path, help="write the result JSON here")
    p.add_argument("--csv", type=Path, help="write the tables as CSV here")
    p.add_argument("--plot", type=Path, help="write MA-versus-threshold curves (PNG) here")
    p.add_argument("--pairs", type=Path, help="write the per-pair table (query, satellite, map_size, "
                                              "place, height, error_m, rds) as CSV here")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    p.set_defaults(func=_cmd_score)

    p = sub.add_parser("compare", help="paired comparison of methods with confidence intervals",
                       description="Compare prediction files on the same pairs: differences of RDS "
                                   "and MA@K against a baseline, overall and per map size, place "
                                   "and height, with a query-level bootstrap CI and sign-flip p-value.")
    p.add_argument("--data", required=True, type=Path,
                   help="the folder holding the query folders, e.g. UL14/test")
    p.add_argument("pred", nargs="+", type=Path,
                   help="two or more prediction files (any format score reads), each covering every pair")
    p.add_argument("--names", help="comma-separated method names, one per file (default: file stems)")
    p.add_argument("--baseline", help="the name every other method is compared with (default: the first)")
    p.add_argument("--protocol", default="ul14", choices=("ul14", "geodesic"),
                   help="scoring protocol (default ul14)")
    p.add_argument("--thresholds", type=_thresholds, default=(3, 5, 10, 20, 30, 40, 50),
                   help="MA thresholds in metres, comma separated (default 3,5,10,20,30,40,50)")
    p.add_argument("--resamples", type=int, default=10_000,
                   help="bootstrap resamples and sign-flip draws (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the resampling (default 0)")
    p.add_argument("--json", type=Path, help="write the comparison JSON here")
    p.add_argument("--csv", type=Path, help="write one row per method, group and metric here")
    p.add_argument("--plot", type=Path, help="write a forest plot of delta RDS per map size (PNG) here")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("fixture", help="write a small fake test split with known ground truth",
                       description="Write a fake UL14 test split (noise images, exact labels).")
    p.add_argument("dest", type=Path, help="folder to create (must not exist)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--queries", type=int, default=2, help="queries per place and height")
    p.add_argument("--views", type=int, default=12, choices=range(1, 13), metavar="1..12",
                   help="map sizes per query, from 700 upwards (default 12)")
    p.add_argument("--image-size", type=int, default=64, help="satellite image side in pixels")
    p.add_argument("--swap-offsets", action="store_true",
                   help="reproduce the published generator's swapped row/column corner defect")
    p.set_defaults(func=_cmd_fixture)

    p = sub.add_parser("manifest", help="record image sizes and fingerprint of a test split",
                       description="Write DATA/.ul14tools/manifest.json so that scoring skips image headers.")
    p.add_argument("data", type=Path, help="the folder holding the query folders")
    p.set_defaults(func=_cmd_manifest)

    p = sub.add_parser("synth", help="write a synthetic source tree (campus orthophotos, UAV photos)",
                       description="Write a synthetic world in the raw source layout: orthophotos "
                                   "per imagery year with PosInfo.txt, geotagged UAV JPEGs and "
                                   "MCAP flight logs.")
    p.add_argument("src", type=Path, help="folder to create (must not exist)")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--places", type=int, default=2, help="number of places (1..6, default 2)")
    p.add_argument("--queries", type=int, default=3, help="UAV images per place and height (default 3)")
    p.add_argument("--world-px", type=int, default=3000,
                   help="orthophoto side in pixels at 0.13 m (default 3000)")
    p.set_defaults(func=_cmd_synth)

    p = sub.add_parser("build", help="build a UL14-style train or test split from sources",
                       description="Cut a UL14-style split from orthophotos and geotagged UAV "
                                   "images (see docs/building.md).")
    p.add_argument("kind", choices=("train", "test"))
    p.add_argument("src", type=Path, help="source tree (satellite/<year>/, uav/, flights/)")
    p.add_argument("dest", type=Path, help="data set root; the split goes to DEST/<kind>/")
    p.add_argument("--seed", type=int, required=True, help="build seed (per-query seeds derive from it)")
    p.add_argument("--places", help="comma-separated places that go to this split")
    p.add_argument("--all-places", action="store_true", help="put every place in this split")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--shard", default="1/1", help="build only shard i of N (e.g. 2/4)")
    p.add_argument("--map-sizes", type=_int_list,
                   help="test view sizes in downsampled px (default 700,800,...,1800)")
    p.add_argument("--cover-rate", type=float, default=0.9,
                   help="the UAV lies in this central share of each test view (default 0.9)")
    p.add_argument("--out-size", type=int, default=400, help="stored test view side (400; 768 also used)")
    p.add_argument("--downsample", type=int, default=2,
                   help="area-downsampling factor of the orthophotos (UL14: 2)")
    p.add_argument("--train-window", type=int, default=1280, help="train window side (default 1280)")
    p.add_argument("--train-format", choices=("tif", "jpg"), default="tif")
    p.add_argument("--uav-size", type=int, default=512, help="stored UAV image side (default 512)")
    p.add_argument("--uav-source", choices=("exif", "mcap", "csv"), default="exif",
                   help="where UAV positions come from (default: EXIF GPS of SRC/uav/**.JPG)")
    p.add_argument("--positions", type=Path, help="CSV image,lat,lon[,altitude] for --uav-source csv")
    p.add_argument("--year", type=int, help="test: use this imagery year for every query "
                                            "(default: one drawn per query)")
    p.add_argument("--keep-going", action="store_true", help="exit 0 even if queries are missing or items were skipped (the split is still "
                        "reported incomplete and gets no manifest)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("validate", help="check a built or downloaded split",
                       description="Check structure, images, views per query and that every "
                                   "label lands on the UAV's GPS.")
    p.add_argument("data", type=Path, help="the folder holding the query folders")
    p.add_argument("--views", type=int, help="views expected per query (0: do not check; "
                                             "default from build.json, else 12 for test/val)")
    p.add_argument("--tolerance", type=float, default=1.5,
                   help="largest label-to-GPS distance in pixels (default 1.5)")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("predict", help="predict a split with a method or a trained model",
                       description="Run a training-free method or a trained checkpoint over a "
                                   "test split and write a submission CSV (query,satellite,row,col).")
    p.add_argument("--method", choices=("center", "random", "ncc", "sift"), help="a training-free method")
    p.add_argument("--checkpoint", type=Path, help="a trained model's checkpoint (ul14 train)")
    p.add_argument("--heatmaps", type=Path, help="with --checkpoint: write each heatmap as a PNG here")
    p.add_argument("--decode", choices=("ours", "authors", "both"),
                   help="with --checkpoint: heatmap to position: ours (argmax cell of the map before "
                        "upsampling), authors (sigmoid, Hanning filter of Center-R, resize to the input, "
                        "integer argmax), or both (OUT ours and OUT-stem-authors.csv beside it); default ours")
    p.add_argument("--data", required=True, type=Path, help="the folder holding the query folders")
    p.add_argument("--out", required=True, type=Path, help="predictions CSV to write")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random method")
    p.add_argument("--fov", type=float, default=60.0,
                   help="UAV camera field of view in degrees, for the footprint scale (default 60)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_predict)

    p = sub.add_parser("overlay", help="draw true and predicted positions on a few views",
                       description="Write a picture of a few views: the UAV photo beside each "
                                   "satellite view, the true (red) and predicted (blue) UAV "
                                   "positions, a legend and each view's metre error; with "
                                   "--heatmaps, the model's heatmap blended over the view.")
    p.add_argument("--data", required=True, type=Path, help="the folder holding the query folders")
    p.add_argument("--pred", required=True, type=Path,
                   help="predictions, in any format 'ul14 score' reads")
    p.add_argument("--out", required=True, type=Path,
                   help="the picture to write: .png or .jpg (the format follows the suffix)")
    p.add_argument("--views", type=int, default=4,
                   help="how many views, spread over the queries and from the smallest map size "
                        "to the largest (default 4)")
    p.add_argument("--protocol", default="ul14", choices=("ul14", "geodesic"),
                   help="the protocol of the metre errors shown (default ul14)")
    p.add_argument("--heatmaps", type=Path, metavar="DIR",
                   help="the folder 'ul14 predict --checkpoint ... --heatmaps DIR' wrote: each shown "
                        "view's heatmap, normalised per view, is blended under the marks "
                        "(default: none, the plain satellite view)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    p.set_defaults(func=_cmd_overlay)

    p = sub.add_parser("leaderboard", help="add results to the leaderboard and render it",
                       description="Keep validated results per data set and render them.")
    lsub = p.add_subparsers(dest="leaderboard_command", required=True, metavar="ACTION")
    q = lsub.add_parser("add", help="add a result JSON (from ul14 score --json)",
                        description="Validate a result and add it as an entry.")
    q.add_argument("result", type=Path, help="the result JSON of 'ul14 score --json'")
    q.add_argument("--method", required=True, help="the method's name as the board shows it")
    q.add_argument("--board", type=Path, default=Path("leaderboard"), help="board folder (default leaderboard)")
    q.add_argument("--url", help="the method's code or project page; linked when it is an "
                                 "http(s) URL, else shown as text (default: none)")
    q.add_argument("--paper", help="the method's paper: an http(s) URL (linked) or a citation "
                                   "(shown as text) (default: none)")
    q.add_argument("--notes", help="a line about the run: settings, training, hardware (default: none)")
    q.add_argument("--example", type=Path,
                   help="an example image to show, e.g. from 'ul14 overlay' (default: none)")
    q.add_argument("--pairs", type=Path, metavar="CSV",
                   help="the per-pair CSV of the same scoring ('ul14 score --pairs'), checked "
                        "against the result; gives the entry page its error CDF and histogram "
                        "(default: none, the page says they are not available)")
    q.add_argument("--pipeline-check", action="store_true",
                   help="mark the entry as a pipeline check (e.g. a model trained a few epochs): "
                        "shown apart, labelled, never ranked (default: a result, ranked)")
    q.add_argument("--new-dataset", metavar="NAME",
                   help="open a section for a data set the board does not hold yet "
                        "(default: refuse such a result once the board holds a data set)")
    q.set_defaults(func=_cmd_leaderboard_add)
    q = lsub.add_parser("render", help="write README.md and index.html",
                        description="Render the board as Markdown, a static index.html and "
                                    "a page per entry (pages/), figures in assets/.")
    q.add_argument("--board", type=Path, default=Path("leaderboard"), help="board folder (default leaderboard)")
    q.add_argument("--out", type=Path, help="output folder (default: the board folder)")
    q.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    q.set_defaults(func=_cmd_leaderboard_render)

    p = sub.add_parser("export", help="export predictions for replay",
                       description="Export a localisation run.")
    esub = p.add_subparsers(dest="export_command", required=True, metavar="FORMAT")
    q = esub.add_parser("mcap", help="a localisation run as an MCAP replay for Foxglove",
                        description="Write the UAV frames, the satellite views with true and predicted "
                                    "points, the true and predicted positions and the per-view errors "
                                    "(foxglove schemas, JSON) to an MCAP file; open it in Foxglove with "
                                    "docs/foxglove-layout.json.")
    q.add_argument("--pred", required=True, type=Path)
    q.add_argument("--data", required=True, type=Path)
    q.add_argument("--out", required=True, type=Path)
    q.add_argument("--allow-missing", action="store_true",
                   help="export a submission that lacks some pairs (default: refuse, as score does)")
    q.add_argument("--method", help="method name in the replay's metadata (default: the predictions "
                                    "file's stem)")
    q.add_argument("--protocol", default="ul14", choices=("ul14", "geodesic"),
                   help="scoring protocol of the errors shown (default ul14)")
    q.add_argument("--max-side", type=int, help="shrink images to at most N pixels a side, re-encoded "
                                                "as JPEG (default: the original files)")
    q.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (default: refuse)")
    q.set_defaults(func=_cmd_export_mcap)

    p = sub.add_parser("train", help="train FPI or WAMF-FPI (extra 'models')",
                       description="Train a reference model with the paper's schedule; runs on the "
                                   "CPU, a GPU, or several under torchrun.")
    p.add_argument("--model", required=True, choices=("fpi", "wamf-fpi"))
    p.add_argument("--data", required=True, type=Path, help="a train split")
    p.add_argument("--val", type=Path, help="a test-style split scored (RDS) after every epoch")
    p.add_argument("--out", required=True, type=Path, help="folder for last.pt and history.json")
    p.add_argument("--epochs", type=int, default=24)
    p.add_argument("--batch-size", type=int, default=16, help="in total over all processes")
    p.add_argument("--lr", type=float, default=4e-4, help="backbone lr; 1.5 x after the backbone")
    p.add_argument("--milestones", type=_int_list, default=(10, 14, 16),
                   help="epochs after which the lr is divided by 5 (default 10,14,16)")
    p.add_argument("--weight-decay", type=float, default=5e-4, help="AdamW weight decay (default 5e-4, the authors')")
    p.add_argument("--drop-path", type=float,
                   help="stochastic depth rate of the backbones (default the authors': 0.2 for PCPVT-S, 0.1 for "
                        "DeiT-S; 0 for any other backbone)")
    p.add_argument("--xcorr-scale", type=float,
                   help="scale of the cross-correlation (default the authors': 0.01 for wamf-fpi, 0.001 for fpi)")
    p.add_argument("--uav-input", choices=("square", "squash"), default="square",
                   help="UAV photo to model input: its centre square (the paper's text) or the whole frame "
                        "resized to a square (the authors' loaders); the same on our builds, which store a "
                        "square (default square)")
    p.add_argument("--pretrained", type=Path, help="local backbone weights (nothing is downloaded); for fpi also "
                                                   "a distilled DeiT-S (its distillation token and heads are dropped)")
    p.add_argument("--backbone", help="another timm backbone: for wamf-fpi one with feature levels at "
                                      "strides 4, 8, 16 (e.g. resnet18); for fpi a ViT")
    p.add_argument("--sat-size", type=int, default=400)
    p.add_argument("--uav-size", type=int, default=128)
    p.add_argument("--center-r", type=int, help="side of the positive square (default 33 at 400 px)")
    p.add_argument("--negative-weight", type=float, default=15.0, help="NG (default 15)")
    p.add_argument("--balance-loss", action="store_true", help="balance loss instead of Hanning loss")
    p.add_argument("--augment", type=_augment_list, default=(),
                   help="not in the paper: uav-rotation (UAV photo turned by a random angle), dihedral "
                        "(both images flipped / quarter-turned together); comma-separated")
    p.add_argument("--no-pyramid", action="store_true", help="ablation: no feature pyramid")
    p.add_argument("--branches", help="ablation: a subset of A1,A2,A3")
    p.add_argument("--equal-fusion", action="store_true", help="ablation: fixed equal fusion weights")
    p.add_argument("--no-upsample", action="store_true", help="ablation: loss on the 101 x 101 map")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh in a run folder that holds checkpoints, replacing them")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0, help="data-loading processes")
    p.add_argument("--max-steps", type=int, help="stop after this many optimiser steps")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("models", help="the reference models (extra 'models')",
                       description="Inspect the FPI and WAMF-FPI reference models.")
    msub = p.add_subparsers(dest="models_command", required=True, metavar="ACTION")
    q = msub.add_parser("summary", help="parameters, GMACs and output shape beside Table 2",
                        description="Parameters and multiply-accumulates at 400 / 128 input, ours and as "
                                    "counted in the paper (docs/models.md), and the output shape; "
                                    "progress on stderr.")
    q.add_argument("--model", action="append", choices=("fpi", "wamf-fpi"),
                   help="model(s) to summarise (default both)")
    q.add_argument("--json", action="store_true", help="JSON instead of a Markdown table")
    q.set_defaults(func=_cmd_models_summary)

    p = sub.add_parser("experiment", help="run an experiment plan (extra 'models')",
                       description="Run the comparisons of a plan (variants x seeds, one budget).")
    xsub = p.add_subparsers(dest="experiment_command", required=True, metavar="ACTION")
    q = xsub.add_parser("run", help="run or resume a plan (see docs/experiments.md)",
                        description="Train, predict and score every cell (variant x seed) of a "
                                    "plan; finished cells are kept, an interrupted one resumes.")
    q.add_argument("plan", type=Path, help="the plan, a TOML file (e.g. experiments/smoke.toml)")
    q.add_argument("--out", required=True, type=Path, help="the run folder (one per plan)")
    q.add_argument("--jobs", type=int, default=1, help="cells run side by side (default 1)")
    q.set_defaults(func=_cmd_experiment_run)

    p = sub.add_parser("demo", help="run the end-to-end demo",
                       description="Synthetic world -> test split -> trivial predictors -> "
                                   "scores, tables and plots.")
    p.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--models", action=argparse.BooleanOptionalAction, default=None,
                   help="also train and score FPI and WAMF-FPI briefly (default: when the models "
                        "extra is installed)")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "models_command", None) == "summary" and not args.model:
        args.model = ["fpi", "wamf-fpi"]
    try:
        return args.func(args)
    except ProblemsError as exc:
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (OSError, ValueError) as exc:  # a path that cannot be read or written, a bad value
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:  # Ctrl-C: every writer renames complete files only; say so briefly
        print(f"ul14 {args.command}: interrupted; nothing half-written was left (rerun to resume "
              "where the command can)", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
