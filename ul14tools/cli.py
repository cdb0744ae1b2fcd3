"""The ``ul14`` command: a thin layer over the library, one subcommand per job."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .errors import ProblemsError

EXIT_INPUT = 2  # bad input: nothing was written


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
                    plot_path=args.plot, out=sys.stdout)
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


def _cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), seed=args.seed, stream=sys.stdout)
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
    p.set_defaults(func=_cmd_score)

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
                       description="Write DATA/manifest.json so that scoring skips image headers.")
    p.add_argument("data", type=Path, help="the folder holding the query folders")
    p.set_defaults(func=_cmd_manifest)

    p = sub.add_parser("demo", help="run the end-to-end demo",
                       description="Generate a fixture test split, predict with the trivial "
                                   "baselines, score them and write the tables.")
    p.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ProblemsError as exc:
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (FileExistsError, FileNotFoundError, NotADirectoryError) as exc:
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
