"""The data set commands: ``fixture``, ``manifest``, ``synth``, ``build`` and ``validate``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..bounds import SEED, WORKERS
from ..constants import UL14_MAP_SIZES_M, UL14_TRAIN_WINDOW_M
from .common import (EXIT_INPUT, Command, add_no_progress, field_default, int_list, mark_split, param_default,
                     ranged)

QUERY_FOLDERS = "the folder holding the query folders"


def fill_fixture(p) -> None:
    from ..fixtures import IMAGE_SIZE, QUERIES, UL14_MAP_SIZES, FixtureSpec, make_test_split

    p.description = "Write a fake UL14 test split (noise images, exact labels)."
    p.add_argument("dest", type=Path, help="folder to create (must not exist)")
    p.add_argument("--seed", type=ranged(SEED), default=param_default(make_test_split, "seed"),
                   help="seed of the images and the UAV positions")
    p.add_argument("--queries", type=ranged(QUERIES), default=field_default(FixtureSpec, "queries_per_group"),
                   help=f"queries per place and height, {QUERIES.phrase()}")
    n = len(UL14_MAP_SIZES)
    p.add_argument("--views", type=int, default=len(field_default(FixtureSpec, "map_sizes")),
                   choices=range(1, n + 1), metavar=f"1..{n}",
                   help=f"map sizes per query, from {UL14_MAP_SIZES[0]} upwards")
    p.add_argument("--image-size", type=ranged(IMAGE_SIZE), default=field_default(FixtureSpec, "image_size"),
                   help=f"satellite image side in pixels, {IMAGE_SIZE.phrase()}")
    p.add_argument("--swap-offsets", action="store_true",
                   help="reproduce the published generator's swapped row/column corner defect "
                        "(default: corners that agree with the labels)")
    p.set_defaults(func=run_fixture)


def run_fixture(args) -> int:
    from ..fixtures import UL14_MAP_SIZES, FixtureSpec, make_test_split

    spec = FixtureSpec(queries_per_group=args.queries, image_size=args.image_size,
                       map_sizes=UL14_MAP_SIZES[: args.views], swap_offsets=args.swap_offsets)
    split = make_test_split(args.dest, seed=args.seed, spec=spec)
    print(f"wrote {args.dest}: {len(split.queries)} queries, {split.n_views} views")
    print(f"fingerprint {split.fingerprint()}")
    return 0


def fill_manifest(p) -> None:
    p.description = "Write DATA/.ul14tools/manifest.json so that scoring skips image headers."
    p.add_argument("data", type=Path, help=QUERY_FOLDERS)
    mark_split(p, "data", "")
    p.set_defaults(func=run_manifest)


def run_manifest(args) -> int:
    from ..layout import read_test_split
    from ..manifest import write_manifest

    split = read_test_split(args.data)
    path = write_manifest(split)
    print(f"wrote {path}: {split.n_views} views, fingerprint {split.fingerprint()}")
    return 0


def fill_synth(p) -> None:
    from ..constants import SYNTH_PLACE_COUNT, SYNTH_QUERIES, SYNTH_WORLD_PX
    from ..synth.tree import FACTORS, REALISM, SynthSpec
    from ..synth.world import METRES_PER_PX

    p.description = ("Write a synthetic world in the raw source layout: orthophotos per imagery "
                     "year with PosInfo.txt, geotagged UAV JPEGs and MCAP flight logs.")
    p.add_argument("src", type=Path, help="folder to create (must not exist)")
    p.add_argument("--seed", type=ranged(SEED), required=True,
                   help="seed of the world: the same seed writes the same bytes")
    p.add_argument("--places", type=ranged(SYNTH_PLACE_COUNT), default=field_default(SynthSpec, "places"),
                   help=f"number of places, {SYNTH_PLACE_COUNT.phrase()}")
    p.add_argument("--queries", type=ranged(SYNTH_QUERIES), default=field_default(SynthSpec, "queries"),
                   help=f"UAV images per place and height, {SYNTH_QUERIES.phrase()}")
    p.add_argument("--world-px", type=ranged(SYNTH_WORLD_PX), default=field_default(SynthSpec, "world_px"),
                   help=f"orthophoto side in pixels at {METRES_PER_PX:g} m, {SYNTH_WORLD_PX.phrase()}")
    realism = p.add_mutually_exclusive_group()
    # default None, not "ul14": argparse lets a value equal to the default pass the exclusion
    realism.add_argument("--realism", choices=tuple(REALISM), default=None,
                         help="how real the imagery looks: ul14 (every factor of --factors) or flat (a "
                              "flat world, plane-to-plane UAV photos: the bytes of versions before the "
                              "presets) (default: ul14)")
    realism.add_argument("--factors", type=_factors, metavar="LIST",
                         help=f"the realism factors one by one, for ablations: a comma-separated "
                              f"subset of {','.join(FACTORS)}; facades needs offnadir or relief "
                              f"(default: those of --realism)")
    p.set_defaults(func=run_synth)


def _factors(text: str) -> tuple[str, ...]:
    from ..synth.tree import parse_factors

    try:
        return parse_factors(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def run_synth(args) -> int:
    from ..synth.tree import REALISM, SynthSpec, write_synth_sources

    factors = args.factors if args.factors is not None else REALISM[args.realism or "ul14"]
    spec = SynthSpec(places=args.places, queries=args.queries, world_px=args.world_px, factors=factors)
    truth = write_synth_sources(args.src, seed=args.seed, spec=spec,
                                progress=lambda place: print(f"  {place}: done", file=sys.stderr))
    realism = f" (realism {spec.realism}: {','.join(factors)})" if factors else ""
    print(f"wrote {args.src}: {len(truth['places'])} places, {len(truth['shots'])} UAV images{realism}")
    return 0


def fill_build(p) -> None:
    from ..builder import BuildOptions, build_split
    from ..builder.options import KINDS, LAYOUTS, TRAIN_FORMATS, UAV_SOURCES

    def option(flag: str, help: str, **kwargs) -> None:
        name = flag[2:].replace("-", "_")
        p.add_argument(flag, default=field_default(BuildOptions, name), help=help, **kwargs)

    p.description = ("Cut a UL14-style split from orthophotos and geotagged UAV images "
                     "(see docs/building.md).")
    p.add_argument("kind", choices=KINDS, help="the split to build")
    p.add_argument("src", type=Path, help="source tree (satellite/<year>/, uav/, flights/; or a public "
                                          "data set's folder, with --layout)")
    p.add_argument("dest", type=Path, help="data set root; the split goes to DEST/<kind>/")
    p.add_argument("--seed", type=int, required=True, help="build seed (per-query seeds derive from it)")
    p.add_argument("--places", help="comma-separated places that go to this split (default: none; "
                                    "name them here or give --all-places)")
    p.add_argument("--all-places", action="store_true",
                   help="put every place in this split (default: only those of --places)")
    p.add_argument("--workers", type=ranged(WORKERS), default=param_default(build_split, "workers"),
                   help="processes")
    p.add_argument("--shard", default="/".join(map(str, param_default(build_split, "shard"))),
                   help="build only shard i of N (e.g. 2/4)")
    option("--map-sizes", "test view sizes in downsampled px (what exact UL14 rebuilds use; "
                          "--map-sizes-m replaces it)", type=int_list, action=_Given)
    p.add_argument("--map-sizes-m", type=_metre_list, metavar="M,M,...|ul14",
                   help="test view sizes in metres, converted for each orthophoto with its ground "
                        "resolution at its centre (docs/building.md); 'ul14' for UL14's "
                        f"{','.join(f'{m:g}' for m in UL14_MAP_SIZES_M)} (default: none, --map-sizes "
                        "applies; giving both is refused)")
    option("--cover-rate", "the UAV lies in this central share of each test view", type=float)
    option("--out-size", "stored test view side (UL14 also used 768)", type=int)
    option("--downsample", "area-downsampling factor of the orthophotos (UL14 cut its views from "
                           "half-resolution ones)", type=int)
    option("--train-window", "train window side in downsampled px (--train-window-m replaces it)",
           type=int, action=_Given)
    p.add_argument("--train-window-m", type=_metres, metavar="M|ul14",
                   help="train window side in metres, converted like --map-sizes-m; 'ul14' for "
                        f"UL14's {UL14_TRAIN_WINDOW_M:g} (default: none, --train-window applies; "
                        "giving both is refused)")
    option("--train-format", "image format of the train windows", choices=TRAIN_FORMATS)
    option("--uav-size", "stored UAV image side", type=int)
    option("--uav-source", "where UAV positions come from: exif (the GPS of SRC/uav/**.JPG), mcap "
                           "(the flight logs), csv (--positions)", choices=UAV_SOURCES)
    p.add_argument("--positions", type=Path,
                   help="CSV image,lat,lon[,altitude][,height][,yaw] for --uav-source csv, image paths "
                        "relative to its folder or absolute (default: none)")
    p.add_argument("--height-source", default=field_default(BuildOptions, "height_source"),
                   metavar="auto|xmp|exif|csv|folder|fixed:H",
                   help="where a photo's height comes from: auto takes the XMP height above take-off "
                        "(DJI RelativeAltitude), else the folder name (uav/<place>/80/), else the CSV, "
                        "else EXIF GPSAltitude (above sea level: refused over 300 m) (default: auto)")
    p.add_argument("--heights", type=int_list,
                   help="bin each height to the nearest of these, e.g. 80,90,100 (default: none, "
                        "measured heights are rounded to 10 m)")
    option("--height-tolerance", "with --heights: the farthest a photo's height may be from its bin, "
                                 "in metres", type=float)
    p.add_argument("--skip-other-heights", action="store_true",
                   help="with --heights: skip (and report) photos farther than --height-tolerance from "
                        "every height (default: refuse the build, naming them)")
    p.add_argument("--north-up", action="store_true",
                   help="turn each UAV photo by its heading (XMP yaw, or the CSV's yaw column) before "
                        "the centre crop, so that north is up as in the satellite views (default: as taken)")
    option("--layout", "how SRC is laid out: ul14 (satellite/<year>/ with PosInfo.txt, uav/, flights/), "
                       "or a public data set as published: uav-visloc, aerialvl, denseuav "
                       "(docs/building.md)", choices=LAYOUTS)
    p.add_argument("--year", type=int, help="test: use this imagery year for every query "
                                            "(default: one drawn per query)")
    p.add_argument("--keep-going", action="store_true",
                   help="exit 0 even if queries are missing or items were skipped (the split is still "
                        "reported incomplete and gets no manifest) (default: exit 1 then)")
    add_no_progress(p)
    p.set_defaults(func=run_build)


def run_build(args) -> int:
    from ..builder import BuildOptions, build_split
    from ..builder.runner import parse_shard

    if bool(args.places) == args.all_places:
        print("ul14 build: name the places of this split with --places A,B, or give --all-places",
              file=sys.stderr)
        return EXIT_INPUT
    given = getattr(args, "given", set())
    for pixels, metres in (("map_sizes", "map_sizes_m"), ("train_window", "train_window_m")):
        if pixels in given and getattr(args, metres) is not None:
            print(f"ul14 build: --{pixels.replace('_', '-')} and --{metres.replace('_', '-')}: give one of "
                  "them (pixels for an exact UL14 rebuild, metres for any ground resolution), not both",
                  file=sys.stderr)
            return EXIT_INPUT
    try:
        shard = parse_shard(args.shard)
        opts = BuildOptions(
            kind=args.kind, places=("*",) if args.all_places else tuple(args.places.split(",")),
            seed=args.seed, map_sizes=args.map_sizes, cover_rate=args.cover_rate,
            out_size=args.out_size, downsample=args.downsample, train_window=args.train_window,
            train_format=args.train_format, uav_size=args.uav_size, uav_source=args.uav_source,
            positions_csv=str(args.positions) if args.positions else None, year=args.year,
            map_sizes_m=args.map_sizes_m, train_window_m=args.train_window_m,
            height_source=args.height_source, heights=tuple(args.heights) if args.heights else None,
            height_tolerance=args.height_tolerance, skip_other_heights=args.skip_other_heights,
            north_up=args.north_up, layout=args.layout)
    except ValueError as exc:
        print(f"ul14 build: {exc}", file=sys.stderr)
        return EXIT_INPUT
    result = build_split(args.src, args.dest, opts, workers=args.workers, shard=shard,
                         show_progress=not args.no_progress)
    for problem in result.problems:
        print(f"ul14 build: {problem}", file=sys.stderr)
    print(result.summary())
    return result.exit_code(keep_going=args.keep_going)


class _Given(argparse.Action):
    """Stores the value and notes that the flag was given (a given value may equal the default)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.given = getattr(namespace, "given", set()) | {self.dest}


def _metre_list(text: str) -> tuple[float, ...]:
    if text.strip().lower() == "ul14":
        return UL14_MAP_SIZES_M
    try:
        values = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres separated by commas, or ul14: {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one value")
    return values


def _metres(text: str) -> float:
    if text.strip().lower() == "ul14":
        return UL14_TRAIN_WINDOW_M
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, or ul14: {text!r}") from None


def fill_validate(p) -> None:
    from ..validate import TOLERANCE, VIEWS, validate_split

    p.description = ("Check structure, images, views per query and that every label lands on "
                     "the UAV's GPS.")
    p.add_argument("data", type=Path, help=QUERY_FOLDERS)
    mark_split(p, "data", "")
    p.add_argument("--views", type=ranged(VIEWS), help="views expected per query, 0 for no check (default: "
                                                      "from build.json, else 12 for test/val)")
    p.add_argument("--tolerance", type=ranged(TOLERANCE), default=param_default(validate_split, "tolerance_px"),
                   help=f"largest label-to-GPS distance in pixels, {TOLERANCE.phrase()}")
    p.set_defaults(func=run_validate)


def run_validate(args) -> int:
    from ..validate import validate_split

    report = validate_split(args.data, views=args.views, tolerance_px=args.tolerance)
    print(report.summary())
    return 0 if report.ok else 1


COMMANDS = (
    Command("fixture", "write a small fake test split with known ground truth", fill_fixture),
    Command("manifest", "record image sizes and fingerprint of a test split", fill_manifest),
    Command("synth", "write a synthetic source tree (campus orthophotos, UAV photos)", fill_synth),
    Command("build", "build a UL14-style train or test split from sources", fill_build),
    Command("validate", "check a built or downloaded split", fill_validate),
)
