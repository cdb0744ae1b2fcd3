"""Roads: the campus grid, curved roads, their markings, crossings and car lanes."""
from __future__ import annotations

import math

import cv2
import numpy as np

from .common import CURB, METRES_PER_PX, PATH, ROAD, px
from .geometry import dashes, rect, resample, unit_vectors
from .raster import fill, polyline
from .site import Z_ROADS, Road, Site

CURB_WIDTH = px(0.35)
MARKED_WIDTH = px(5.5)   # narrower roads have no markings and no car lanes


def make_roads(rng: np.random.Generator, size: int, angle: float) -> list[Road]:
    """The campus grid (two families of straight roads, some cut short) and, on a large enough
    site, one or two curved roads."""
    along, across = unit_vectors(angle)
    offsets = [_grid_line_offsets(rng, size, normal) for normal in (across, along)]
    roads = _grid_roads(rng, size, along, across, offsets)
    if size * METRES_PER_PX >= 110:
        roads += _curved_roads(rng, size)
    return roads


def _grid_line_offsets(rng, size: int, normal: np.ndarray) -> list[float]:
    """Offsets from the centre, along `normal`, of one family of parallel grid roads."""
    half_extent = size / 2.0 * (abs(normal[0]) + abs(normal[1]))
    first = rng.uniform(-0.45, 0.45) * min(2 * half_extent, px(100))
    offsets = [first]
    q = first
    while True:
        q += px(rng.uniform(85, 150))
        if q > half_extent + px(5):
            break
        offsets.append(q)
    q = first
    while True:
        q -= px(rng.uniform(85, 150))
        if q < -half_extent - px(5):
            break
        offsets.append(q)
    kept = [offsets[0]] + [p for p in offsets[1:] if rng.random() > 0.12]
    return sorted(kept)


def _grid_roads(rng, size: int, along, across, offsets) -> list[Road]:
    centre = np.array([size / 2.0, size / 2.0])
    roads = []
    for axis, (direction, normal) in enumerate(((along, across), (across, along))):
        reach = size / 2.0 * (abs(direction[0]) + abs(direction[1])) + px(20)
        ends = [-reach] + offsets[1 - axis] + [reach]   # where the crossing roads are
        main = int(rng.integers(len(offsets[axis])))
        for k, offset in enumerate(offsets[axis]):
            if k == main and axis == 0:
                width = px(rng.uniform(9.5, 12.0))
            else:
                width = px(rng.uniform(6.0, 8.0))
            sidewalk = px(rng.uniform(1.8, 3.0)) if rng.random() < 0.8 else 0.0
            if k != main and len(ends) > 3 and rng.random() < 0.35:
                # a road from one crossing to another, not through the whole campus
                i = int(rng.integers(0, len(ends) - 2))
                j = int(rng.integers(i + 2, len(ends)))
                if j - i == len(ends) - 1:
                    j -= 1
                start, end = ends[i], ends[j]
            else:
                start, end = -reach, reach
            pts = np.array([centre + offset * normal + start * direction,
                            centre + offset * normal + end * direction])
            roads.append(Road(pts, width, sidewalk, direction, normal, offset, start, end,
                              k == main and axis == 0))
    return roads


def _curved_roads(rng, size: int) -> list[Road]:
    roads = []
    for _ in range(int(rng.integers(1, 3))):
        width = px(rng.uniform(6.0, 7.5))
        sidewalk = px(rng.uniform(1.8, 2.6)) if rng.random() < 0.6 else 0.0
        if rng.random() < 0.5:
            pts = _ring_road(rng, size)
            if pts is None:
                continue
        else:
            pts = _wavy_road(rng, size)
        roads.append(Road(pts, width, sidewalk))
    return roads


def _ring_road(rng, size: int) -> np.ndarray | None:
    """An arc of a circle around a point near a corner: its longest run inside the world."""
    corner = np.array([rng.choice([0, size]), rng.choice([0, size])], np.float64)
    centre = corner + rng.uniform(-0.15, 0.15, 2) * size
    radius = rng.uniform(0.4, 0.8) * size
    t = np.linspace(0, 2 * math.pi, 720)
    pts = np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])
    inside = np.all((pts > -0.08 * size) & (pts < 1.08 * size), axis=1)
    if inside.sum() < 20:
        return None
    idx = np.flatnonzero(inside)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    return pts[max(runs, key=len)]


def _wavy_road(rng, size: int) -> np.ndarray:
    """A sine wave across the world at any angle."""
    direction, normal = unit_vectors(rng.uniform(0, math.pi))
    middle = np.array([size / 2.0, size / 2.0]) + rng.uniform(-0.3, 0.3, 2) * size
    half_length = size * 0.8
    t = np.linspace(-half_length, half_length, 400)[:, None]
    amplitude = px(rng.uniform(10, 30))
    wavelength = px(rng.uniform(120, 260))
    return middle + t * direction + amplitude * np.sin(
        2 * math.pi * t / wavelength + rng.uniform(0, 6.3)) * normal


def cut_roads(roads: list[Road], poly: np.ndarray, margin: float) -> list[Road]:
    """Roads with the stretches that come within `margin` of polygon `poly` removed."""
    out = []
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    for r in roads:
        q, _t = resample(r.pts, px(1.0))
        reach = r.width / 2 + r.sidewalk + margin
        blocked = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), True) > -reach
                            for x, y in q])
        if not blocked.any():
            out.append(r)
            continue
        idx = np.flatnonzero(~blocked)
        if len(idx) == 0:
            continue
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if len(run) < 20:                 # samples are 1 m apart
                continue
            pts = q[run[[0, -1]]] if r.direction is not None else q[run]
            if r.direction is not None:
                ta, tb = (pts - r.origin) @ r.direction
                out.append(Road(pts, r.width, r.sidewalk, r.direction, r.normal, r.offset,
                                float(min(ta, tb)), float(max(ta, tb)), r.main))
            else:
                out.append(Road(pts, r.width, r.sidewalk, main=r.main))
    return out


def finish_roads(site: Site) -> None:
    """Claim the ground of the final roads, draw them, paint them and give them car lanes."""
    roads = site.roads
    for r in roads:
        site.occupied.mark_line(r.pts, r.width + 2 * r.sidewalk + px(1.0))

    def draw_roads(ground):
        for r in roads:
            if r.sidewalk > 0:
                polyline(ground, r.pts, PATH, r.width + 2 * r.sidewalk)
        for r in roads:
            polyline(ground, r.pts, CURB, r.width + 2 * CURB_WIDTH)
        for r in roads:
            polyline(ground, r.pts, ROAD, r.width)
    site.add_ground(Z_ROADS, draw_roads)
    for r in roads:
        _paint_road(site.paint_white, site.paint_yellow, r, site.rng,
                    site.colours["yellow_centre"])
        if r.width >= MARKED_WIDTH:
            for s in (-1, 1):
                site.lanes.append((r.pts, s * r.width / 4))
    _paint_intersections(site)


def _paint_road(paint_white, paint_yellow, road: Road, rng, centre_yellow: bool) -> None:
    if road.width < MARKED_WIDTH:
        return
    centre_paint = paint_yellow if centre_yellow else paint_white
    lw = max(1.0, px(0.15))
    if road.width > px(9):
        off = px(0.12)
        if road.direction is not None:
            for s in (-1, 1):   # a double centre line
                polyline(centre_paint, road.pts + s * off * road.normal, 230, lw, aa=True)
            for s in (-1, 1):   # lane edge lines
                polyline(paint_white, road.pts + s * (road.width / 2 - px(0.5)) * road.normal,
                         220, lw, aa=True)
        else:
            polyline(centre_paint, road.pts, 230, lw * 2, aa=True)
    else:
        for run in dashes(road.pts, px(3.0), px(5.0), rng.uniform(0, px(8))):
            polyline(centre_paint, run, 230, lw, aa=True)


def _paint_intersections(site: Site) -> None:
    """Clear the paint inside intersections of grid roads; zebra crossings at some."""
    along, across = site.grid_axes()
    straight = site.straight_roads()
    n_first_family = len([r for r in straight if abs(r.direction @ along) > 0.5])
    for ra in straight[:n_first_family]:
        for rb in straight[n_first_family:]:
            crossing = site.centre + ra.offset * ra.normal + rb.offset * rb.normal
            if not (ra.start <= rb.offset <= ra.end and rb.start <= ra.offset <= rb.end):
                continue
            if not (-px(10) < crossing[0] < site.size + px(10)
                    and -px(10) < crossing[1] < site.size + px(10)):
                continue
            box = rect(crossing, rb.width / 2 + rb.sidewalk, ra.width / 2 + ra.sidewalk,
                       site.angle)
            fill(site.paint_white, [box], 0)
            fill(site.paint_yellow, [box], 0)
            if site.rng.random() < 0.6:
                _paint_zebras(site.paint_white, crossing, ra, rb, along, across)


def _paint_zebras(paint_white, crossing, ra: Road, rb: Road, along, across) -> None:
    for road, other, dvec in ((ra, rb, along), (rb, ra, across)):
        for s in (-1, 1):
            zebra_centre = crossing + s * dvec * (other.width / 2 + other.sidewalk + px(2.0))
            stripe_step = np.array([-dvec[1], dvec[0]])
            n_stripes = int(road.width / px(1.0))
            for k in range(n_stripes):
                off = (k - (n_stripes - 1) / 2) * px(1.0)
                angle = math.atan2(dvec[1], dvec[0])
                fill(paint_white, [rect(zebra_centre + off * stripe_step, px(1.5), px(0.25),
                                        angle)], 225, aa=True)
