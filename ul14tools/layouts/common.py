"""What the layout readers share: a UAV item from a photo and a position read elsewhere."""
from __future__ import annotations

import math
from pathlib import Path

from ..builder.heights import HeightRule, Skip, Unusable, bin_height
from ..builder.sources import Discovery, SourceProblem, UavItem, _assign_indices, place_of
from ..sources.exif import GpsFix, check_8bit, read_exif

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def unused(found: Discovery, place: str | None, path: Path, why: str) -> None:
    """A file of the data set that no query is built from: reported, never passed over."""
    found.skipped.append(SourceProblem(place, f"{path}: {why}; not used"))


def number(text: str | None, what: str) -> float:
    """``text`` as a finite number; ValueError saying which field is not one."""
    try:
        value = float((text or "").strip())
    except ValueError:
        raise ValueError(f"{what} {text!r} is not a number") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"{what} {text!r} is not a number")
    return value


def check_position(lat: float, lon: float) -> None:
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"position ({lat:g}, {lon:g}) is not a latitude and longitude in degrees")


def photo_item(found: Discovery, path: Path, gps: GpsFix, place: str | None, rule: HeightRule,
               height: tuple[float, str, bool] | None, heading: tuple[float, str] | None,
               position_from: Path | None, position_part: str | None,
               taken: str | None = None) -> UavItem | None:
    """The UAV item of photo ``path`` at ``gps``, ``height`` (value, where from, measured: a
    reading binned like any other, else a nominal height such as DenseUAV's H80), or None with
    the problem reported (unusable, or skipped off every --heights bin)."""
    where = place_of(place if place in found.places else None, gps, found.orthos)
    try:
        if not path.is_file():
            raise Unusable(f"{path}: no such photo")
        check_8bit(path)
        if taken is None and path.suffix.lower() in (".jpg", ".jpeg"):
            taken = read_exif(path, need_gps=False)[1]
        fixed = rule.fixed()
        if fixed is not None:
            value, source, measured = fixed, rule.source, False
        elif height is None:
            raise Unusable(f"{path}: no UAV height in this layout; pass --height-source fixed:H "
                            "(the flight height H in metres)")
        else:
            value, source, measured = height
        binned = bin_height(value, source, str(path), rule, measured)
        if heading is None and rule.need_heading:
            raise Unusable(f"{path}: no heading in this layout; --north-up rotates each photo by "
                            "it: build without --north-up")
    except Skip as exc:
        found.skipped.append(SourceProblem(where, str(exc)))
        return None
    except (Unusable, OSError, ValueError) as exc:
        found.unusable.append(SourceProblem(where, str(exc)))
        return None
    return UavItem(str(path), place, binned, -1, gps, image_path=path,
                   height_m=value if measured else None, height_from=source,
                   heading_deg=None if heading is None else heading[0] % 360.0,
                   heading_from=None if heading is None else heading[1], taken=taken,
                   position_from=position_from, position_part=position_part)


def add_items(found: Discovery, items: list[UavItem], src: Path, opts=None) -> None:
    """Number each (place, height) group as the UL14 reader does (capture time, then path);
    with the build's ``opts``, an item any of whose views could reach a gap of a mosaic is
    skipped first (:func:`off_gaps`)."""
    if opts is not None:
        items = off_gaps(found, items, opts)
    found.items += _assign_indices(items, src, found)


def reach_px(opts, ortho) -> float:
    """How far from the UAV, in source pixels of ``ortho``, a view of the build ``opts`` can
    reach: a test view's centre is drawn within cover_rate / 2 of its side from the UAV (plus
    the rounding of its box), a train window is centred on it."""
    if opts.kind == "test":
        half = max((opts.cover_rate / 2 + 0.5) * s + 1 for s in opts.map_sizes_px(ortho))
    else:
        half = opts.train_window_px(ortho) / 2 + 1
    return half * opts.downsample


def off_gaps(found: Discovery, items: list[UavItem], opts) -> list[UavItem]:
    """``items`` less those any of whose views could reach a gap (no tile) of a mosaic they lie
    on: reported as skipped, each naming the mosaic and where the gap is; the views are never
    drawn on pixels with no imagery. The reach is that of every box the plan could draw (not
    the one it draws), so whether an item is kept does not depend on its name or seed. Only
    the orthophotos the plan (:func:`ul14tools.builder.plan.plan_all`) could draw on are
    checked, with its filters: none for an item off every orthophoto or of a place the build
    does not cover (the plan skips or drops it), and for a test split with ``opts.year`` only
    that year's (an item with none of that year is left to the plan to report)."""
    kept = []
    for item in items:
        hits = [o for o in found.orthos if o.contains(item.gps.lat, item.gps.lon)]
        if not hits:
            kept.append(item)
            continue
        place = place_of(item.place_hint, item.gps, hits)
        mine = [o for o in hits if o.place == place]
        if not opts.covers(place) or (
                opts.year is not None and all(o.year != opts.year for o in mine)):
            kept.append(item)
            continue
        if opts.kind == "test" and opts.year is not None:
            mine = [o for o in mine if o.year == opts.year]
        gap = None
        for ortho in (o for o in mine if hasattr(o, "gap_in")):
            r, c = ortho.latlon_to_source_px(item.gps.lat, item.gps.lon)
            reach = reach_px(opts, ortho)
            at = ortho.gap_in(math.floor(r - reach), math.ceil(r + reach), math.floor(c - reach),
                              math.ceil(c + reach))
            if at is not None:
                gap = (ortho, at)
                break
        if gap is None:
            kept.append(item)
            continue
        ortho, (lat, lon) = gap
        found.skipped.append(SourceProblem(place, (
            f"{item.origin}: a view around it could reach a gap between the tiles of {place}'s mosaic "
            f"({len(ortho.tiles)} tiles from {ortho.path}; no imagery at ({lat:.7f}, {lon:.7f})); "
            "skipped (give a tile covering the gap, or smaller views)")))
    return kept
