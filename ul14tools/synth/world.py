"""A synthetic university campus seen from a satellite, one orthophoto per imagery year.

Pure arrays, no file I/O. The layout (roads, buildings, trees, lawns, sports fields, water,
parking) is drawn once from the seed; every imagery year then renders that layout with its own
season, sun (shadow direction and length), colour balance, sharpness and grain, and with the few
things that really change between two acquisitions: some buildings built or demolished, one roof
repainted, cars parked elsewhere. All sizes are chosen in metres and converted with
``METRES_PER_PX``, so a small world simply holds fewer things.

Drawing uses cv2 (polygons, lines, circles, blurs) and numpy; everything random comes from
``numpy.random.default_rng`` generators derived from the seed (no global state), so a seed
always gives the same pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

METRES_PER_PX = 0.13  # ground resolution of the orthophotos

_M = METRES_PER_PX
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_ONE = 1 << _SHIFT
_F32 = np.float32

# ground classes of the class map
(LAWN, MEADOW, DIRT, ROAD, PARKING, PATH, PLAZA, CURB, WATER, BANK, TRACK, PITCH, COURT,
 COURT_EDGE) = range(14)
_N_CLASSES = 14
# tree kinds
_EVERGREEN, _DECIDUOUS, _SHRUB = 1, 2, 3


@dataclass(frozen=True)
class WorldSpec:
    size_px: int = 3000          # the square orthophoto side, pixels
    years: tuple[int, ...] = (2019, 2022)


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------
def _px(metres: float) -> float:
    return metres / _M


def _rng(seed: int, *tags: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) % (1 << 64), *[int(t) % (1 << 32) for t in tags]])


def _ip(p) -> np.ndarray:
    return np.round(np.asarray(p, np.float64).reshape(-1, 2) * _ONE).astype(np.int32)


def _fill(img, polys, val, aa=False) -> None:
    """Fill the union of the polygons (one call per polygon: cv2 fills a list even-odd)."""
    for p in polys:
        cv2.fillPoly(img, [_ip(p)], val, cv2.LINE_AA if aa else cv2.LINE_8, _SHIFT)


def _polyline(img, pts, val, thick, aa=False, closed=False) -> None:
    cv2.polylines(img, [_ip(pts)], closed, val, max(1, int(round(thick))),
                  cv2.LINE_AA if aa else cv2.LINE_8, _SHIFT)


def _circle(img, c, r, val, aa=False) -> None:
    cx, cy = (int(round(v * _ONE)) for v in c)
    cv2.circle(img, (cx, cy), max(1, int(round(r * _ONE))), val, -1,
               cv2.LINE_AA if aa else cv2.LINE_8, _SHIFT)


def _uv(ang: float) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([math.cos(ang), math.sin(ang)]), np.array([-math.sin(ang), math.cos(ang)]))


def _rect(c, hl: float, hw: float, ang: float) -> np.ndarray:
    """Corners (x=col, y=row) of a rectangle: half-length hl along angle ang, half-width hw."""
    u, v = _uv(ang)
    c = np.asarray(c, np.float64)
    return np.array([c - hl * u - hw * v, c + hl * u - hw * v, c + hl * u + hw * v,
                     c - hl * u + hw * v])


def _stadium(c, half_straight: float, r: float, ang: float, n: int = 40) -> np.ndarray:
    u, v = _uv(ang)
    c = np.asarray(c, np.float64)
    t = np.linspace(-math.pi / 2, math.pi / 2, n)[:, None]
    right = c + half_straight * u + r * (np.cos(t) * u + np.sin(t) * v)
    left = c - half_straight * u - r * (np.cos(t) * u + np.sin(t) * v)
    return np.vstack([right, left])


def _lerp(a, b, t):
    return np.asarray(a, np.float64) * (1 - t) + np.asarray(b, np.float64) * t


def _resample(pts: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every `step` px along a polyline and their arc length."""
    pts = np.asarray(pts, np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return pts[:1], np.zeros(1)
    t = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])]), t


def _dashes(pts, dash: float, gap: float, phase: float = 0.0) -> list[np.ndarray]:
    q, s = _resample(pts, 1.0)
    on = ((s + phase) % (dash + gap)) < dash
    runs, start = [], None
    for i, flag in enumerate(on):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start >= 2:
                runs.append(q[start:i])
            start = None
    if start is not None and len(q) - start >= 2:
        runs.append(q[start:])
    return runs


def _noise(rng: np.random.Generator, h: int, w: int, cells, weights) -> np.ndarray:
    """Band-limited multi-octave noise, about unit standard deviation, float32 (h, w).

    Octaves are summed at the resolution of the finest one and upsampled once (bicubic)."""
    b = max(1.0, float(min(cells)))
    hs, ws = int(math.ceil(h / b)) + 1, int(math.ceil(w / b)) + 1
    small = np.zeros((hs, ws), _F32)
    for c, wt in zip(cells, weights):
        k = max(1.0, c / b)
        g = rng.standard_normal((int(math.ceil(hs / k)) + 1, int(math.ceil(ws / k)) + 1),
                                dtype=_F32)
        if k > 1:
            g = cv2.resize(g, (ws, hs), interpolation=cv2.INTER_CUBIC)
        else:
            g = g[:hs, :ws]
        small += g * _F32(wt / max(float(g[::3, ::3].std()), 1e-6))
    if b > 1:
        big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    else:
        big = np.ascontiguousarray(small[:h, :w])
    big *= _F32(1.0 / max(float(big[::7, ::7].std()), 1e-6))
    return big


class _Occ:
    """Coarse occupancy grid used to place things without overlaps."""

    def __init__(self, size: int, f: int = 4):
        self.f = f
        self.n = -(-size // f)
        self.g = np.zeros((self.n, self.n), np.uint8)
        self._dist = None
        self._dist_key = -1

    def free(self, polys, min_inside: float = 0.8) -> bool:
        q = [np.asarray(p, np.float64) / self.f for p in polys]
        allp = np.vstack(q)
        x0, y0 = np.floor(allp.min(0)).astype(int) - 1
        x1, y1 = np.ceil(allp.max(0)).astype(int) + 2
        loc = np.zeros((y1 - y0, x1 - x0), np.uint8)
        _fill(loc, [p - (x0, y0) for p in q], 1)
        total = int(loc.sum())
        gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x1, self.n), min(y1, self.n)
        if total == 0 or gx0 >= gx1 or gy0 >= gy1:
            return False
        sub = loc[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0]
        if int(sub.sum()) < min_inside * total:
            return False
        return not np.any(sub & self.g[gy0:gy1, gx0:gx1])

    def mark(self, polys) -> None:
        _fill(self.g, [np.asarray(p, np.float64) / self.f for p in polys], 1)

    def mark_line(self, pts, thick: float) -> None:
        _polyline(self.g, np.asarray(pts, np.float64) / self.f, 1, thick / self.f + 1)

    def sample(self, rng: np.random.Generator, min_dist_px: float):
        """A random point at least min_dist_px from anything occupied, or None."""
        key = int(self.g.sum())
        if self._dist is None or self._dist_key != key:
            free = (self.g == 0).astype(np.uint8)
            free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = 0
            self._dist = cv2.distanceTransform(free, cv2.DIST_L2, 3).ravel() * self.f
            self._dist_key = key
        cand = np.flatnonzero(self._dist >= min_dist_px)
        if len(cand) == 0:
            return None
        i = int(cand[int(rng.integers(len(cand)))])
        return np.array([(i % self.n + rng.uniform()) * self.f,
                         (i // self.n + rng.uniform()) * self.f])

    def at(self, x: float, y: float) -> bool:
        i, j = int(y // self.f), int(x // self.f)
        if not (0 <= i < self.n and 0 <= j < self.n):
            return True
        return bool(self.g[i, j])


def _circle_poly(c, r, n: int = 12) -> np.ndarray:
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)])


# --------------------------------------------------------------------------------------------
# layout
# --------------------------------------------------------------------------------------------
@dataclass
class _Road:
    pts: np.ndarray          # polyline (x, y) px
    width: float             # px
    sidewalk: float          # px, each side (0: none)
    d: np.ndarray | None = None   # straight roads: direction, normal, offset, extent
    n: np.ndarray | None = None
    pos: float = 0.0
    t0: float = 0.0
    t1: float = 0.0
    main: bool = False


@dataclass
class _Building:
    parts: list                 # [(centre, half_length, half_width, angle)]
    height: float               # metres
    roof: str                   # "flat" | "gable" | "hip"
    colour: np.ndarray
    material: int               # 0 plain, 1 tiles, 2 metal seams
    units: list = field(default_factory=list)    # rooftop boxes (c, hl, hw, ang, h_m, colour)
    panels: list = field(default_factory=list)   # solar arrays (c, hl, hw, ang)
    exists: tuple | None = None                  # ("new"|"gone", k) by year index
    absent_fill: int = -1                        # ground class where absent (-1: unchanged)
    repaint: tuple | None = None                 # (k, colour) from year index k on

    def present(self, k: int) -> bool:
        if self.exists is None:
            return True
        kind, cut = self.exists
        return k >= cut if kind == "new" else k < cut

    def polys(self, grow: float = 0.0) -> list:
        return [_rect(c, hl + grow, hw + grow, a) for c, hl, hw, a in self.parts]


@dataclass
class _Layout:
    size: int
    ang: float
    cls: np.ndarray
    paint_idx: np.ndarray
    paint_a: np.ndarray
    paint_yellow: np.ndarray
    cls3: np.ndarray             # cls in three channels, for cv2.LUT
    tex: np.ndarray              # 1 + static multiplicative texture
    mow: np.ndarray | None       # mowing stripes in [-1, 1] on lawns
    veg: np.ndarray              # vegetation patchiness (signed)
    n_low: np.ndarray
    n_mid: np.ndarray
    n_fine: np.ndarray
    tree_idx: np.ndarray
    tree_gx: np.ndarray
    tree_gy: np.ndarray
    tree_a: np.ndarray
    tree_kind: np.ndarray
    tree_tone: np.ndarray
    tree_tex: np.ndarray
    trees: np.ndarray            # (K, 6): x, y, r_px, height_m, kind, density
    buildings: list
    slots: list                  # (centre, angle, persistent colour or None, lot id)
    lanes: list                  # (p0, p1) lane centre lines for moving cars
    colours: dict


_CAR_COLOURS = np.array([[225, 225, 222], [235, 233, 228], [30, 31, 34], [45, 46, 50],
                         [150, 152, 155], [175, 177, 180], [105, 107, 112], [40, 60, 120],
                         [150, 30, 30], [120, 115, 105], [50, 80, 60], [200, 180, 60]], _F32)
_CAR_P = np.array([12, 10, 12, 8, 14, 12, 10, 6, 6, 4, 3, 3], np.float64)
_CAR_P /= _CAR_P.sum()

_FLAT_ROOFS = np.array([[150, 150, 147], [178, 176, 170], [112, 112, 114], [205, 205, 200],
                        [82, 82, 86], [160, 150, 132], [138, 142, 146], [188, 180, 165]], _F32)
_PITCHED_ROOFS = np.array([[150, 78, 62], [128, 88, 70], [84, 86, 92], [92, 106, 122],
                           [72, 100, 86], [140, 60, 52], [110, 110, 112], [165, 105, 80]], _F32)


def _make_roads(rng, S: int, ang: float) -> list[_Road]:
    u, v = _uv(ang)
    c = np.array([S / 2.0, S / 2.0])
    positions = []
    for d, n in ((u, v), (v, u)):
        R = S / 2.0 * (abs(n[0]) + abs(n[1]))
        first = rng.uniform(-0.45, 0.45) * min(2 * R, _px(100))
        pos = [first]
        q = first
        while True:
            q += _px(rng.uniform(85, 150))
            if q > R + _px(5):
                break
            pos.append(q)
        q = first
        while True:
            q -= _px(rng.uniform(85, 150))
            if q < -R - _px(5):
                break
            pos.append(q)
        keep = [pos[0]] + [p for p in pos[1:] if rng.random() > 0.12]
        positions.append(sorted(keep))
    roads = []
    for axis, (d, n) in enumerate(((u, v), (v, u))):
        L = S / 2.0 * (abs(d[0]) + abs(d[1])) + _px(20)
        ends = [-L] + positions[1 - axis] + [L]
        main = int(rng.integers(len(positions[axis])))
        for k, p in enumerate(positions[axis]):
            if k == main and axis == 0:
                width = _px(rng.uniform(9.5, 12.0))
            else:
                width = _px(rng.uniform(6.0, 8.0))
            sw = _px(rng.uniform(1.8, 3.0)) if rng.random() < 0.8 else 0.0
            if k != main and len(ends) > 3 and rng.random() < 0.35:
                i = int(rng.integers(0, len(ends) - 2))
                j = int(rng.integers(i + 2, len(ends)))
                if j - i == len(ends) - 1:
                    j -= 1
                t0, t1 = ends[i], ends[j]
            else:
                t0, t1 = -L, L
            pts = np.array([c + p * n + t0 * d, c + p * n + t1 * d])
            roads.append(_Road(pts, width, sw, d, n, p, t0, t1, k == main and axis == 0))
    if S * _M >= 110:
        for _ in range(int(rng.integers(1, 3))):
            width = _px(rng.uniform(6.0, 7.5))
            sw = _px(rng.uniform(1.8, 2.6)) if rng.random() < 0.6 else 0.0
            if rng.random() < 0.5:
                corner = np.array([rng.choice([0, S]), rng.choice([0, S])], np.float64)
                centre = corner + rng.uniform(-0.15, 0.15, 2) * S
                rad = rng.uniform(0.4, 0.8) * S
                t = np.linspace(0, 2 * math.pi, 720)
                pts = np.column_stack([centre[0] + rad * np.cos(t), centre[1] + rad * np.sin(t)])
                inside = np.all((pts > -0.08 * S) & (pts < 1.08 * S), axis=1)
                if inside.sum() < 20:
                    continue
                # the longest contiguous run inside the world
                idx = np.flatnonzero(inside)
                breaks = np.flatnonzero(np.diff(idx) > 1)
                runs = np.split(idx, breaks + 1)
                run = max(runs, key=len)
                pts = pts[run]
            else:
                a2 = rng.uniform(0, math.pi)
                d2, n2 = _uv(a2)
                p0 = np.array([S / 2.0, S / 2.0]) + rng.uniform(-0.3, 0.3, 2) * S
                L = S * 0.8
                t = np.linspace(-L, L, 400)[:, None]
                amp = _px(rng.uniform(10, 30))
                lam = _px(rng.uniform(120, 260))
                pts = p0 + t * d2 + amp * np.sin(2 * math.pi * t / lam + rng.uniform(0, 6.3)) * n2
            roads.append(_Road(pts, width, sw))
    return roads


def _cut_roads(roads: list[_Road], poly: np.ndarray, margin: float) -> list[_Road]:
    """Roads with the stretches that come within `margin` of polygon `poly` removed."""
    out = []
    cnt = poly.astype(np.float32).reshape(-1, 1, 2)
    for r in roads:
        q, _t = _resample(r.pts, _px(1.0))
        reach = r.width / 2 + r.sidewalk + margin
        blocked = np.array([cv2.pointPolygonTest(cnt, (float(x), float(y)), True) > -reach
                            for x, y in q])
        if not blocked.any():
            out.append(r)
            continue
        idx = np.flatnonzero(~blocked)
        if len(idx) == 0:
            continue
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        for run in runs:
            if len(run) < 20:                 # samples are 1 m apart
                continue
            pts = q[run[[0, -1]]] if r.d is not None else q[run]
            if r.d is not None:
                base = r.pts[0] - r.t0 * r.d       # the point at t = 0
                ta, tb = (pts - base) @ r.d
                out.append(_Road(pts, r.width, r.sidewalk, r.d, r.n, r.pos, float(min(ta, tb)),
                                 float(max(ta, tb)), r.main))
            else:
                out.append(_Road(pts, r.width, r.sidewalk, main=r.main))
    return out


def _paint_road(paint_w, paint_y, road: _Road, rng, centre_yellow: bool) -> None:
    if road.width < _px(5.5):
        return
    target = paint_y if centre_yellow else paint_w
    lw = max(1.0, _px(0.15))
    if road.width > _px(9):
        off = _px(0.12)
        if road.d is not None:
            for s in (-1, 1):
                _polyline(target, road.pts + s * off * road.n, 230, lw, aa=True)
            # lane edge lines
            for s in (-1, 1):
                _polyline(paint_w, road.pts + s * (road.width / 2 - _px(0.5)) * road.n, 220,
                          lw, aa=True)
        else:
            _polyline(target, road.pts, 230, lw * 2, aa=True)
    else:
        for run in _dashes(road.pts, _px(3.0), _px(5.0), rng.uniform(0, _px(8))):
            _polyline(target, run, 230, lw, aa=True)


def _build_layout(seed: int, S: int, n_years: int = 2) -> _Layout:
    rng = _rng(seed, 1)
    ang = float(rng.uniform(-0.4, 0.4))
    u, v = _uv(ang)
    occ = _Occ(S)
    cls_draw: list = []   # (order, fn) deferred class-map drawing
    paint_w = np.zeros((S, S), np.uint8)
    paint_y = np.zeros((S, S), np.uint8)
    patt_ops: list = []   # deferred pattern drawing
    slots: list = []
    lanes: list = []
    trees: list = []      # x, y, r_px, height_m, kind, density
    hedges: list = []

    colours = {
        "road": _lerp([78, 79, 82], [112, 111, 108], rng.uniform()),
        "parking": None,
        "plaza": [[192, 186, 174], [170, 128, 108], [178, 176, 170], [200, 190, 160]][
            int(rng.integers(4))],
        "path": _lerp([168, 164, 156], [190, 180, 160], rng.uniform()),
        "track": [[168, 72, 58], [150, 62, 55], [70, 105, 150]][int(rng.choice(3, p=[.6, .3, .1]))],
        "court": [[60, 105, 150], [70, 125, 92], [150, 80, 62], [60, 120, 80]][
            int(rng.integers(4))],
        "court_edge": [[70, 125, 92], [150, 80, 62], [90, 140, 100]][int(rng.integers(3))],
        "turf": bool(rng.random() < 0.5),
        "water": _lerp([38, 62, 70], [52, 76, 60], rng.uniform()),
        "yellow_centre": bool(rng.random() < 0.5),
    }
    colours["parking"] = np.asarray(colours["road"]) * rng.uniform(1.0, 1.12)

    # ---- roads ---------------------------------------------------------------------------
    roads = _make_roads(rng, S, ang)
    # ---- running track with pitch -------------------------------------------------------
    if S * _M >= 190:
        main_occ = _Occ(S)
        for r in roads:
            if r.main:
                main_occ.mark_line(r.pts, r.width + 2 * r.sidewalk + _px(1.0))
        for _ in range(40):
            sc = rng.uniform(0.6, 1.0)
            r_in = _px(36.5 * sc)
            hs = _px(42.2 * sc)
            lanes_n = int(rng.integers(4, 9))
            r_out = r_in + lanes_n * _px(1.22)
            a_ = ang + (math.pi / 2 if rng.random() < 0.5 else 0.0)
            cen = rng.uniform(0.12, 0.88, 2) * S
            outer = _stadium(cen, hs, r_out + _px(3), a_)
            if not main_occ.free([outer], 0.97):
                continue
            roads = _cut_roads(roads, _stadium(cen, hs, r_out + _px(4), a_), _px(4))
            occ.mark([_stadium(cen, hs, r_out + _px(5), a_)])
            turf = colours["turf"]

            def draw_track(cls, cen=cen, hs=hs, r_in=r_in, r_out=r_out, a_=a_):
                _fill(cls, [_stadium(cen, hs, r_out + _px(2.5), a_)], PLAZA)
                _fill(cls, [_stadium(cen, hs, r_out, a_)], TRACK)
                _fill(cls, [_stadium(cen, hs, r_in, a_)], PITCH)
            cls_draw.append((6, draw_track))
            lw = max(1.0, _px(0.06))
            for k in range(lanes_n + 1):
                _polyline(paint_w, _stadium(cen, hs, r_in + k * _px(1.22), a_, 80), 200, lw,
                          aa=True, closed=True)
            # start / finish line
            pu, pv = _uv(a_)
            _polyline(paint_w, np.array([cen + hs * 0.3 * pu + r_in * pv,
                                         cen + hs * 0.3 * pu + r_out * pv]), 230, _px(0.3))
            # football pitch markings
            phl, phw = hs + 0.6 * r_in, 0.75 * r_in
            pitch = _rect(cen, phl, phw, a_)
            pl = max(1.0, _px(0.12))
            _polyline(paint_w, pitch, 220, pl, aa=True, closed=True)
            _polyline(paint_w, np.array([cen - phw * pv, cen + phw * pv]), 220, pl, aa=True)
            circ = _circle_poly(cen, _px(9.15 * sc), 48)
            _polyline(paint_w, circ, 220, pl, aa=True, closed=True)
            for s in (-1, 1):
                box = _rect(cen + s * (phl - _px(8.25 * sc)) * pu, _px(8.25 * sc),
                            min(_px(20.15 * sc), phw * 0.7), a_)
                _polyline(paint_w, box, 220, pl, aa=True, closed=True)
                box = _rect(cen + s * (phl - _px(2.75 * sc)) * pu, _px(2.75 * sc),
                            min(_px(9.16 * sc), phw * 0.35), a_)
                _polyline(paint_w, box, 220, pl, aa=True, closed=True)
            patt_ops.append(("stripes", pitch, a_, _px(rng.uniform(4.0, 6.5)),
                             0.05 if not turf else 0.035))
            break

    for r in roads:
        occ.mark_line(r.pts, r.width + 2 * r.sidewalk + _px(1.0))
    curb = _px(0.35)

    def draw_roads(cls):
        for r in roads:
            if r.sidewalk > 0:
                _polyline(cls, r.pts, PATH, r.width + 2 * r.sidewalk)
        for r in roads:
            _polyline(cls, r.pts, CURB, r.width + 2 * curb)
        for r in roads:
            _polyline(cls, r.pts, ROAD, r.width)
    cls_draw.append((2, draw_roads))
    for r in roads:
        _paint_road(paint_w, paint_y, r, rng, colours["yellow_centre"])
        if r.width >= _px(5.5):
            for s in (-1, 1):
                lanes.append((r.pts, s * r.width / 4))
    straight = [r for r in roads if r.d is not None]
    # clear paint inside intersections, add zebra crossings
    half = len([r for r in straight if abs(r.d @ u) > 0.5])
    for ra in straight[:half]:
        for rb in straight[half:]:
            P = np.array([S / 2.0, S / 2.0]) + ra.pos * ra.n + rb.pos * rb.n
            if not (ra.t0 <= rb.pos <= ra.t1 and rb.t0 <= ra.pos <= rb.t1):
                continue
            if not (-_px(10) < P[0] < S + _px(10) and -_px(10) < P[1] < S + _px(10)):
                continue
            box = _rect(P, rb.width / 2 + rb.sidewalk, ra.width / 2 + ra.sidewalk, ang)
            _fill(paint_w, [box], 0)
            _fill(paint_y, [box], 0)
            if rng.random() < 0.6:
                for road, other, dvec in ((ra, rb, u), (rb, ra, v)):
                    for s in (-1, 1):
                        cz = P + s * dvec * (other.width / 2 + other.sidewalk + _px(2.0))
                        across = np.array([-dvec[1], dvec[0]])
                        n_st = int(road.width / _px(1.0))
                        for k in range(n_st):
                            off = (k - (n_st - 1) / 2) * _px(1.0)
                            a_ = math.atan2(dvec[1], dvec[0])
                            _fill(paint_w, [_rect(cz + off * across, _px(1.5), _px(0.25), a_)],
                                  225, aa=True)

    # ---- pond -----------------------------------------------------------------------------
    if S * _M >= 45:
        for _ in range(40):
            R = _px(rng.uniform(8, 20)) * min(1.0, S * _M / 150)
            cen = occ.sample(rng, R * 2.0)
            if cen is None:
                break
            t = np.linspace(0, 2 * math.pi, 96, endpoint=False)
            rad = np.ones_like(t)
            for k in range(2, 6):
                rad += rng.uniform(0, 0.22) / (k - 1) * np.cos(k * t + rng.uniform(0, 6.3))
            el, ea = rng.uniform(1.0, 1.7), rng.uniform(0, math.pi)
            x, y = R * rad * np.cos(t) * el, R * rad * np.sin(t)
            pts = np.column_stack([cen[0] + x * math.cos(ea) - y * math.sin(ea),
                                   cen[1] + x * math.sin(ea) + y * math.cos(ea)])
            grow = (pts - cen) * (1 + _px(2.0) / R)
            if not occ.free([cen + grow * 1.08], 0.95):
                continue
            occ.mark([cen + grow * 1.08])
            bank = cen + grow

            def draw_pond(cls, pts=pts, bank=bank):
                _fill(cls, [bank], BANK)
                _fill(cls, [pts], WATER)
            cls_draw.append((8, draw_pond))
            patt_ops.append(("water", pts))
            # trees around the shore
            for _k in range(int(rng.integers(3, 10))):
                j = int(rng.integers(len(bank)))
                p = cen + (bank[j] - cen) * rng.uniform(1.12, 1.35)
                trees.append([p[0], p[1], _px(rng.uniform(2.5, 4.5)), rng.uniform(7, 14),
                              _DECIDUOUS if rng.random() < 0.7 else _EVERGREEN, 1.0])
            break

    # ---- parking lots -----------------------------------------------------------------------
    lot_id = 0
    wide = [r for r in straight if r.width >= _px(5.5)]
    n_lots = int(round(S * S * _M * _M / 25000.0)) + (1 if S * _M > 70 else 0)
    for _ in range(n_lots * 25):
        if lot_id >= n_lots or not wide:
            break
        r = wide[int(rng.integers(len(wide)))]
        n_bays = int(rng.integers(1, 4))
        n_sl = int(rng.integers(6, 22))
        sw_, sl_, ai = _px(2.5), _px(5.0), _px(6.5)
        Lh = (n_sl * sw_ + ai) / 2
        Dh = n_bays * (2 * sl_ + ai) / 2
        lo, hi = max(r.t0, -S) + Lh, min(r.t1, S) - Lh
        if lo >= hi:
            continue
        t = rng.uniform(lo, hi)
        side = 1 if rng.random() < 0.5 else -1
        gap = _px(1.6)
        off = r.width / 2 + r.sidewalk + gap + Dh
        a_ = math.atan2(r.d[1], r.d[0])
        base0 = r.pts[0] - r.t0 * r.d
        cen = base0 + t * r.d + side * off * r.n
        lot = _rect(cen, Lh, Dh, a_)
        if not occ.free([lot], 0.85):
            continue
        occ.mark([_rect(cen, Lh + _px(1.5), Dh + _px(1.5), a_)])
        end = 1 if rng.random() < 0.5 else -1
        inner, outer = r.width / 2 - _px(0.3), r.width / 2 + r.sidewalk + gap + _px(0.3)
        dw_c = base0 + (t + end * (Lh - ai / 2)) * r.d + side * (inner + outer) / 2 * r.n
        drive = _rect(dw_c, ai / 2, (outer - inner) / 2, a_)

        def draw_lot(cls, lot=lot, drive=drive):
            _fill(cls, [drive], ROAD)
            _fill(cls, [lot], PARKING)
        cls_draw.append((4, draw_lot))
        lw = max(1.0, _px(0.12))
        yellow_lines = rng.random() < 0.2
        target = paint_y if yellow_lines else paint_w
        # slot rows: along the normal, nearest row first
        nn = -side * r.n  # from the far side towards the road
        start_t = -Lh + (ai if end == -1 else 0.0)
        for b in range(n_bays):
            base = Dh - b * (2 * sl_ + ai)  # distance from centre (towards far side)
            for row_off, facing in ((base - sl_ / 2, 1), (base - 1.5 * sl_ - ai, -1)):
                row_c = cen - nn * row_off
                for k in range(n_sl + 1):
                    p = row_c + (start_t + k * sw_) * r.d
                    _polyline(target, np.array([p - nn * sl_ / 2, p + nn * sl_ / 2]), 220, lw,
                              aa=True)
                for k in range(n_sl):
                    p = row_c + (start_t + (k + 0.5) * sw_) * r.d
                    angle = math.atan2(nn[1], nn[0]) + (0 if rng.random() < 0.7 else math.pi)
                    angle += (facing - 1) * math.pi / 2
                    col = None
                    if rng.random() < 0.45:
                        col = _CAR_COLOURS[rng.choice(len(_CAR_COLOURS), p=_CAR_P)]
                    slots.append((p, angle, col, lot_id))
                    patt_ops.append(("stain", p, angle))
        # hedge or tree row along the far side
        far = cen - nn * (Dh + _px(1.2))
        if rng.random() < 0.5:
            hedges.append(np.array([far - Lh * r.d, far + Lh * r.d]))
        elif rng.random() < 0.7:
            nt = int(2 * Lh / _px(8)) + 1
            for k in range(nt):
                p = far - nn * _px(1.5) + (-Lh + k * 2 * Lh / max(nt - 1, 1)) * r.d
                trees.append([p[0], p[1], _px(rng.uniform(2.3, 3.3)), rng.uniform(6, 10),
                              _DECIDUOUS, 1.0])
        lot_id += 1

    # ---- sports courts ----------------------------------------------------------------------
    n_courts = int(round(S * S * _M * _M / 60000.0))
    placed_c = 0
    for _ in range(max(n_courts, 0) * 30):
        if placed_c >= n_courts:
            break
        tennis = rng.random() < 0.6
        k_n = int(rng.integers(1, 4))
        chl, chw = (_px(11.9), _px(5.5)) if tennis else (_px(14.0), _px(7.5))
        ohl, ohw = chl + _px(5.5 if tennis else 2.0), chw + _px(3.0 if tennis else 2.0)
        a_ = ang + (math.pi / 2 if rng.random() < 0.5 else 0.0)
        pu, pv = _uv(a_)
        cen = occ.sample(rng, min(ohl, ohw * k_n) + _px(3))
        if cen is None:
            break
        group = _rect(cen, ohl, ohw * k_n, a_)
        if not occ.free([_rect(cen, ohl + _px(3), ohw * k_n + _px(3), a_)], 0.95):
            continue
        occ.mark([_rect(cen, ohl + _px(3), ohw * k_n + _px(3), a_)])
        inner = []
        for k in range(k_n):
            cc = cen + ((k - (k_n - 1) / 2) * 2 * ohw) * pv
            inner.append(cc)
            pl = max(1.0, _px(0.08))
            court = _rect(cc, chl, chw, a_)
            _polyline(paint_w, court, 230, pl, aa=True, closed=True)
            if tennis:
                _polyline(paint_w, _rect(cc, chl, chw * 0.75, a_), 230, pl, aa=True, closed=True)
                _polyline(paint_w, np.array([cc - _px(6.4) * pu - chw * 0.75 * pv,
                                             cc - _px(6.4) * pu + chw * 0.75 * pv]), 230, pl,
                          aa=True)
                _polyline(paint_w, np.array([cc + _px(6.4) * pu - chw * 0.75 * pv,
                                             cc + _px(6.4) * pu + chw * 0.75 * pv]), 230, pl,
                          aa=True)
                _polyline(paint_w, np.array([cc - _px(6.4) * pu, cc + _px(6.4) * pu]), 230, pl,
                          aa=True)
            else:
                _polyline(paint_w, np.array([cc - chw * pv, cc + chw * pv]), 230, pl, aa=True)
                _polyline(paint_w, _circle_poly(cc, _px(1.8), 32), 230, pl, aa=True,
                          closed=True)
                for s in (-1, 1):
                    _polyline(paint_w, _rect(cc + s * (chl - _px(2.9)) * pu, _px(2.9), _px(2.45),
                                             a_), 230, pl, aa=True, closed=True)
                    # three-point line: an arc around the basket, straight to the baseline
                    basket = cc + s * (chl - _px(1.6)) * pu
                    th = np.radians(np.linspace(-78, 78, 40))[:, None]
                    arc = basket + _px(6.75) * (np.cos(th) * (-s * pu) + np.sin(th) * pv)
                    arc = np.vstack([arc[:1] + (s * pu) * ((arc[0] - cc) @ (s * pu) * -1 + chl),
                                     arc,
                                     arc[-1:] + (s * pu) * ((arc[-1] - cc) @ (s * pu) * -1 + chl)])
                    _polyline(paint_w, arc, 230, pl, aa=True)
            if tennis:
                patt_ops.append(("net", cc, chw + _px(0.9), a_))

        def draw_courts(cls, group=group, inner=inner, chl=chl, chw=chw, a_=a_, tennis=tennis):
            _fill(cls, [group], COURT_EDGE if tennis else COURT)
            if tennis:
                for cc in inner:
                    _fill(cls, [_rect(cc, chl, chw, a_)], COURT)
        cls_draw.append((7, draw_courts))
        if rng.random() < 0.6:
            ring = _rect(cen, ohl + _px(1.2), ohw * k_n + _px(1.2), a_)
            hedges.append(np.vstack([ring, ring[:1]]))
        placed_c += 1

    # ---- buildings --------------------------------------------------------------------------
    buildings: list[_Building] = []
    plazas: list = []
    n_target = int(S * S * _M * _M / 4500.0) + 1
    for _ in range(n_target * 12 + 40):
        if len(buildings) >= n_target:
            break
        a_ = ang + (math.pi / 2 if rng.random() < 0.5 else 0.0)
        if rng.random() < 0.12:
            a_ = rng.uniform(0, math.pi)
        pu, pv = _uv(a_)
        hl = _px(rng.uniform(10, 40))
        hw = _px(rng.uniform(6.5, 14))
        if hw > hl:
            hl, hw = hw, hl
        clear = _px(rng.uniform(3.5, 7.0))
        cen = occ.sample(rng, hw + clear)
        if cen is None:
            break
        shape = rng.random()
        wings = 2 if shape < 0.12 else (1 if shape < 0.45 else 0)
        hall = 0.45 <= shape < 0.55
        ext = _px(rng.uniform(8, 26))
        whw0 = _px(rng.uniform(5.5, 10))
        sv = 1 if rng.random() < 0.5 else -1
        su_list = [-1, 1] if wings == 2 else [1 if rng.random() < 0.5 else -1]
        plaza = _px(rng.uniform(3.0, 7.0)) if rng.random() < 0.45 else 0.0
        grow = max(clear, plaza + _px(1.5))
        parts = None
        for shrink in (1.0, 0.8, 0.62, 0.48):
            hl_s = max(hl * shrink, hw)
            for a_try in (a_, a_ + math.pi / 2):
                pu, pv = _uv(a_try)
                cand = [(cen, hl_s, hw, a_try)]
                if hall:
                    cand = [(cen, hl_s * 1.1, max(hw * 1.6, _px(14)), a_try)]
                elif wings and hl_s > _px(14):
                    whw = min(whw0, hl_s * 0.45)
                    for su in su_list:
                        wc = cen + su * (hl_s - whw) * pu + sv * (ext / 2) * pv
                        cand.append((wc, hw + ext / 2, whw, a_try + math.pi / 2))
                b_polys = [_rect(c, hl_ + grow, hw_ + grow, aa) for c, hl_, hw_, aa in cand]
                if occ.free(b_polys, 0.6):
                    parts = cand
                    break
            if parts is not None:
                break
        if parts is None:
            continue
        occ.mark([_rect(c, hl_ + _px(1.5), hw_ + _px(1.5), aa) for c, hl_, hw_, aa in parts])
        if plaza > 0:
            occ.mark([_rect(c, hl_ + plaza, hw_ + plaza, aa) for c, hl_, hw_, aa in parts])
            plazas.append([_rect(c, hl_ + plaza, hw_ + plaza, aa) for c, hl_, hw_, aa in parts])
        pr = rng.random()
        small = max(p[1] * p[2] for p in parts) < _px(14) * _px(9)
        roof = "flat" if pr < (0.45 if small else 0.7) else ("gable" if pr < 0.88 else "hip")
        if roof == "flat":
            colour = _FLAT_ROOFS[int(rng.integers(len(_FLAT_ROOFS)))].copy()
            material = 0
        else:
            colour = _PITCHED_ROOFS[int(rng.integers(len(_PITCHED_ROOFS)))].copy()
            material = 1 if rng.random() < 0.6 else 2
        colour *= rng.uniform(0.9, 1.1, 3).astype(_F32) * rng.uniform(0.9, 1.1)
        b = _Building(parts=parts, height=float(rng.uniform(7, 22) if roof == "flat"
                                                else rng.uniform(5, 12)),
                      roof=roof, colour=colour, material=material)
        if roof == "flat":
            for c, hl_, hw_, aa in parts:
                for _k in range(int(rng.integers(0, 6))):
                    uh, uw = _px(rng.uniform(0.8, 3.0)), _px(rng.uniform(0.6, 2.0))
                    if uh >= hl_ * 0.6 or uw >= hw_ * 0.6:
                        continue
                    qu, qv = _uv(aa)
                    p = c + rng.uniform(-1, 1) * (hl_ - uh - _px(1)) * qu \
                        + rng.uniform(-1, 1) * (hw_ - uw - _px(1)) * qv
                    ucol = _lerp(colour, [205, 205, 205] if rng.random() < 0.6 else [70, 70, 72],
                                 0.6).astype(_F32)
                    b.units.append((p, uh, uw, aa, rng.uniform(0.8, 2.2), ucol))
                if rng.random() < 0.2 and hl_ > _px(10):
                    qu, qv = _uv(aa)
                    n_rows = int(rng.integers(2, 6))
                    for k in range(n_rows):
                        off = (k - (n_rows - 1) / 2) * _px(2.6)
                        if abs(off) + _px(1.1) > hw_ - _px(1.5):
                            continue
                        b.panels.append((c + off * qv, hl_ * rng.uniform(0.4, 0.75), _px(1.0),
                                         aa))
        buildings.append(b)
        # shrubs / foundation planting
        if rng.random() < 0.5:
            c, hl_, hw_, aa = parts[0]
            qu, qv = _uv(aa)
            s = 1 if rng.random() < 0.5 else -1
            for k in range(int(rng.integers(3, 9))):
                p = c + rng.uniform(-0.9, 0.9) * hl_ * qu \
                    + s * (hw_ + _px(rng.uniform(1.6, 2.6))) * qv
                trees.append([p[0], p[1], _px(rng.uniform(0.7, 1.4)), rng.uniform(1.0, 2.0),
                              _SHRUB, 1.0])

    # buildings that change between years
    if len(buildings) >= 2:
        n_var = max(1, int(round(len(buildings) * rng.uniform(0.08, 0.16))))
        for i in rng.choice(len(buildings), size=min(n_var, len(buildings) - 1), replace=False):
            b = buildings[int(i)]
            b.exists = ("new" if rng.random() < 0.6 else "gone",
                        int(rng.integers(1, max(n_years, 2))))
            b.absent_fill = DIRT if rng.random() < (0.7 if b.exists[0] == "new" else 0.45) \
                else -1
        if rng.random() < 0.7:
            i = int(rng.integers(len(buildings)))
            b = buildings[i]
            pal = _FLAT_ROOFS if b.roof == "flat" else _PITCHED_ROOFS
            b.repaint = (int(rng.integers(1, max(n_years, 2))),
                         pal[int(rng.integers(len(pal)))].copy())

    # ---- footpaths -----------------------------------------------------------------------------
    paths = []
    hard = _Occ(S)
    hard.g[:] = occ.g
    bocc = _Occ(S)
    for b in buildings:
        bocc.mark(b.polys(_px(0.5)))
    road_occ = _Occ(S)
    for r in roads:
        road_occ.mark_line(r.pts, r.width + 2 * r.sidewalk)
    for b in buildings:
        c, hl_, hw_, aa = b.parts[0]
        if rng.random() > 0.75:
            continue
        qu, qv = _uv(aa)
        s = 1 if rng.random() < 0.5 else -1
        dirv = s * qv
        start = c + (hw_ + _px(1.0)) * dirv + rng.uniform(-0.5, 0.5) * hl_ * qu
        # walk outwards until a road / sidewalk
        step = _px(1.0)
        p = start.copy()
        ok = False
        for _k in range(int(_px(45) / step)):
            p = p + step * dirv
            if road_occ.at(*p):
                ok = True
                break
            if not (0 <= p[0] < S and 0 <= p[1] < S):
                break
        if ok and np.hypot(*(p - start)) > _px(3):
            paths.append((np.array([start, p]), _px(rng.uniform(1.8, 3.0))))
    n_free = int(S * S * _M * _M / 12000.0)
    for _ in range(n_free * 10):
        if n_free <= 0:
            break
        p0 = rng.uniform(0, S, 2)
        p2 = rng.uniform(0, S, 2)
        if np.hypot(*(p2 - p0)) < _px(25) or np.hypot(*(p2 - p0)) > _px(150):
            continue
        mid = (p0 + p2) / 2 + rng.uniform(-0.3, 0.3, 2) * np.hypot(*(p2 - p0))
        t = np.linspace(0, 1, 40)[:, None]
        pts = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * mid + t ** 2 * p2
        q, _ = _resample(pts, _px(1.0))
        inner = [p for p in q if 0 <= p[0] < S and 0 <= p[1] < S]
        if len(inner) < 10:
            continue
        if any(hard.at(*p) and not road_occ.at(*p) for p in q):
            continue
        paths.append((pts, _px(rng.uniform(1.8, 2.8))))
        n_free -= 1
    for pts, w in paths:
        occ.mark_line(pts, w + _px(1.0))

    def draw_paths(cls):
        for pts, w in paths:
            _polyline(cls, pts, PATH, w)
    cls_draw.append((1, draw_paths))

    def draw_plazas(cls):
        for ps in plazas:
            _fill(cls, ps, PLAZA)
    cls_draw.append((1.5, draw_plazas))

    # ---- trees ----------------------------------------------------------------------------------
    for r in straight:
        for s in (-1, 1):
            if rng.random() > 0.6:
                continue
            spacing = _px(rng.uniform(7, 12))
            rad = _px(rng.uniform(2.2, 3.6))
            kind = _DECIDUOUS if rng.random() < 0.8 else _EVERGREEN
            off = r.width / 2 + r.sidewalk + _px(0.8) + rad * 0.5
            base = np.array([S / 2.0, S / 2.0]) + r.pos * r.n + s * off * r.n
            lo, hi = max(r.t0, -S), min(r.t1, S)
            for t in np.arange(lo + rng.uniform(0, spacing), hi, spacing):
                p = base + t * r.d + rng.normal(0, _px(0.3), 2)
                trees.append([p[0], p[1], rad * rng.uniform(0.85, 1.15), rng.uniform(7, 12),
                              kind, 1.0])
    n_clusters = int(S * S * _M * _M / 3500.0) + 1
    for _ in range(n_clusters):
        cen = occ.sample(rng, _px(4.0))
        if cen is None:
            break
        sig = _px(rng.uniform(5, 18))
        kind_p = rng.uniform(0.2, 0.95)
        rmean = rng.uniform(2.5, 5.0)
        for _k in range(int(rng.integers(4, 40))):
            p = cen + rng.normal(0, sig, 2)
            trees.append([p[0], p[1], _px(rmean * rng.uniform(0.7, 1.3)), rng.uniform(6, 16),
                          _DECIDUOUS if rng.random() < kind_p else _EVERGREEN, 1.0])
    for _ in range(int(S * S * _M * _M / 2500.0)):
        p = rng.uniform(0, S, 2)
        trees.append([p[0], p[1], _px(rng.uniform(2.0, 5.0)), rng.uniform(5, 14),
                      _DECIDUOUS if rng.random() < 0.6 else _EVERGREEN, 1.0])
    for pts, w in paths:
        if rng.random() < 0.4:
            spacing = _px(rng.uniform(7, 11))
            q, _ = _resample(pts, spacing)
            rad = _px(rng.uniform(2.2, 3.8))
            side = 1 if rng.random() < 0.5 else -1
            for i in range(1, len(q) - 1):
                d = q[i + 1] - q[i - 1]
                d /= max(np.hypot(*d), 1e-9)
                for s_ in ((-1, 1) if rng.random() < 0.5 else (side,)):
                    p = q[i] + s_ * (w / 2 + rad * 0.7 + _px(1.0)) * np.array([-d[1], d[0]])
                    trees.append([p[0], p[1], rad * rng.uniform(0.85, 1.15), rng.uniform(6, 11),
                                  _DECIDUOUS, 1.0])
    for h in hedges:
        q, _ = _resample(h, _px(0.55))
        w = _px(rng.uniform(0.55, 0.8))
        for p in q:
            trees.append([p[0], p[1], w * rng.uniform(0.9, 1.15), 1.4, _SHRUB, 1.0])
    # keep trees off roads, buildings, water, parking and courts
    kept = []
    for t in trees:
        x, y, r_, _h, k, _dens = t
        if not (-r_ < x < S + r_ and -r_ < y < S + r_):
            continue
        if k == _SHRUB:
            if not road_occ.at(x, y) and not bocc.at(x, y):
                kept.append(t)
            continue
        if not occ.free([_circle_poly((x, y), max(r_ * 0.5, _px(0.8)), 8)], 0.0):
            continue
        kept.append(t)
    tree_arr = np.array(kept, np.float64).reshape(-1, 6)

    # ---- class map ------------------------------------------------------------------------------
    cls = np.full((S, S), LAWN, np.uint8)
    for _order, fn in sorted(cls_draw, key=lambda o: o[0]):
        fn(cls)

    # ---- noise fields (shared by all years) -----------------------------------------------------
    nrng = _rng(seed, 2)
    n_low = _noise(nrng, S, S, (512, 256, 128, 64), (1.0, 0.8, 0.55, 0.35))
    n_mid = _noise(nrng, S, S, (32, 16, 8), (1.0, 0.8, 0.6))
    n_fine = _noise(nrng, S, S, (8, 4, 2), (0.6, 0.8, 1.0))
    # rough grass where the low-frequency field is high
    meadow = (cls == LAWN) & (n_low > 0.9)
    cls[meadow] = MEADOW

    # ---- static multiplicative pattern: paving joints, pitch stripes, water depth, oil ---------
    pattern = np.zeros((S, S), _F32)
    tile = _px(rng.uniform(0.6, 1.2))
    _n, _lab, stats, _cent = cv2.connectedComponentsWithStats((cls == PLAZA).astype(np.uint8),
                                                                connectivity=8)
    ca, sa = math.cos(ang), math.sin(ang)
    for x0, y0, bw, bh, _area in stats[1:]:
        yy = np.arange(y0, y0 + bh, dtype=_F32)[:, None]
        xx = np.arange(x0, x0 + bw, dtype=_F32)[None, :]
        uu = (xx * ca + yy * sa) / tile
        vv = (-xx * sa + yy * ca) / tile
        joint = (np.abs(uu - np.round(uu)) < 0.6 / tile) | (np.abs(vv - np.round(vv)) < 0.6 / tile)
        joint &= cls[y0:y0 + bh, x0:x0 + bw] == PLAZA
        pattern[y0:y0 + bh, x0:x0 + bw][joint] = -0.07
    xx = np.arange(S, dtype=_F32)[None, :]
    yy = np.arange(S, dtype=_F32)[:, None]
    for op in patt_ops:
        if op[0] == "stripes":
            _, poly, a_, period, amp = op
            x0, y0 = np.floor(poly.min(0)).astype(int)
            x1, y1 = np.ceil(poly.max(0)).astype(int) + 1
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, S), min(y1, S)
            if x0 >= x1 or y0 >= y1:
                continue
            m = np.zeros((y1 - y0, x1 - x0), np.uint8)
            _fill(m, [poly - (x0, y0)], 1)
            uu = xx[:, x0:x1] * math.cos(a_) + yy[y0:y1] * math.sin(a_)
            st = np.where((np.floor(uu / period) % 2) == 0, amp, -amp).astype(_F32)
            sub = pattern[y0:y1, x0:x1]
            sub[m > 0] += st[m > 0]
        elif op[0] == "water":
            poly = op[1]
            x0, y0 = np.floor(poly.min(0)).astype(int) - 2
            x1, y1 = np.ceil(poly.max(0)).astype(int) + 3
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, S), min(y1, S)
            if x0 >= x1 or y0 >= y1:
                continue
            m = np.zeros((y1 - y0, x1 - x0), np.uint8)
            _fill(m, [poly - (x0, y0)], 1)
            dist = cv2.distanceTransform(m, cv2.DIST_L2, 5)
            depth = np.clip(dist / max(float(dist.max()), 1.0), 0, 1) ** 0.6
            sub = pattern[y0:y1, x0:x1]
            sub -= (0.35 * depth * (m > 0)).astype(_F32)
            # a light rim where the water is shallow
            sub += (0.12 * np.exp(-dist / _px(0.8)) * (m > 0)).astype(_F32)
        elif op[0] == "stain":
            p, a_ = op[1], op[2]
            _fill_add(pattern, _rect(p, _px(1.3), _px(0.45), a_), -0.09 * rng.uniform(0.3, 1.0))
        elif op[0] == "net":
            cc, half, a_ = op[1], op[2], op[3]
            pu, pv = _uv(a_)
            _polyline(pattern, np.array([cc - half * pv, cc + half * pv]), -0.45,
                      max(1.0, _px(0.12)))
    del yy, xx
    # ---- static texture fields: multiplicative texture, mowing stripes, vegetation patches ----
    amp_mid, amp_fine, veg_w, mow_w = _static_luts(colours)
    tex = _lut1(amp_mid, cls)
    tex *= n_mid
    f = _lut1(amp_fine, cls)
    f *= n_fine
    tex += f
    del f
    tex += n_low * _F32(0.07)
    tex += pattern
    del pattern
    np.clip(tex, -0.7, 0.7, out=tex)
    tex += _F32(1.0)
    mow = None
    mow_mask = _lut1(mow_w, cls)
    if mow_mask.any():
        # lawn mowing stripes, along or across the campus grid depending on the parcel
        period = _px(rng.uniform(2.0, 3.2))
        stripes = [_stripes(S, a_, period, rng.uniform(0, 2 * math.pi))
                   for a_ in (ang, ang + math.pi / 2)]
        mow = np.where(n_low[::-1] > 0.0, stripes[0], stripes[1])
        del stripes
        mow *= mow_mask
    del mow_mask
    veg = _lut1(veg_w, cls)
    veg *= n_low * _F32(0.6) + n_mid * _F32(0.25)

    # ---- tree canopy: per-tree domes, height field gradients, soft alpha ----------------------
    kind_map = np.zeros((S, S), np.uint8)
    tone_map = np.zeros((S, S), np.uint8)
    rad_map = np.zeros((S, S), np.uint8)     # radius * 4
    cx_map = np.zeros((S, S), np.int16)      # centre * 4
    cy_map = np.zeros((S, S), np.int16)
    trng = _rng(seed, 3)
    tones = trng.integers(20, 236, len(tree_arr))
    for i in np.argsort(tree_arr[:, 3], kind="stable"):
        x, y, r_, _h, k, _d = tree_arr[i]
        c = (x, y)
        _circle(kind_map, c, r_, int(k))
        _circle(tone_map, c, r_, int(tones[i]))
        _circle(rad_map, c, r_, int(round(min(r_ * 4, 255))))
        _circle(cx_map, c, r_, int(round(min(max(x * 4, -32000), 32000))))
        _circle(cy_map, c, r_, int(round(min(max(y * 4, -32000), 32000))))
    # each canopy pixel belongs to the tallest crown drawn over it: a dome around that centre
    py_, px_ = np.nonzero(kind_map)
    cidx = py_.astype(np.int64) * S + px_
    Hf = np.zeros((S, S), _F32)
    if len(cidx):
        d2 = (px_.astype(_F32) - cx_map.ravel()[cidx] * _F32(0.25)) ** 2 \
            + (py_.astype(_F32) - cy_map.ravel()[cidx] * _F32(0.25)) ** 2
        rr = rad_map.ravel()[cidx] * _F32(0.25)
        kk = kind_map.ravel()[cidx]
        flat = np.where(kk == _SHRUB, _F32(0.45), _F32(0.6))   # paraboloid crowns
        Hf.ravel()[cidx] = np.maximum(rr - d2 / np.maximum(rr, 1), 0) * flat + 0.1 * rr + 0.5
        del py_, px_, d2, rr, kk, flat
    del rad_map, cx_map, cy_map
    mask = kind_map > 0
    clump = _noise(trng, S, S, (12, 6, 3), (1.0, 0.9, 0.6)) if mask.any() else None
    if clump is not None:
        Hf.ravel()[cidx] += clump.ravel()[cidx] * _F32(_px(0.45))
    alpha = cv2.GaussianBlur(mask.view(np.uint8) * np.uint8(255), (0, 0), 0.9)
    tree_idx = np.flatnonzero(alpha > 5)
    if len(tree_idx):
        Hf = cv2.GaussianBlur(Hf, (0, 0), 1.3)     # no cliff at the crown edge
        gxm = cv2.Sobel(Hf, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8.0)
        gym = cv2.Sobel(Hf, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8.0)
        tree_gx, tree_gy = gxm.ravel()[tree_idx], gym.ravel()[tree_idx]
        del gxm, gym
        # kind at the soft rim: the nearest canopy pixel's kind (dilate)
        kd = cv2.dilate(kind_map, np.ones((3, 3), np.uint8))
        td = cv2.dilate(tone_map, np.ones((3, 3), np.uint8))
        tree_kind = np.where(mask.ravel()[tree_idx], kind_map.ravel()[tree_idx],
                             kd.ravel()[tree_idx])
        tree_tone = np.where(mask.ravel()[tree_idx], tone_map.ravel()[tree_idx],
                             td.ravel()[tree_idx])
        tree_a = alpha.ravel()[tree_idx].astype(_F32) * _F32(1 / 255.0)
        tree_tex = clump.ravel()[tree_idx] * 0.6 + n_fine.ravel()[tree_idx] * 0.4
    else:
        tree_gx = tree_gy = tree_a = tree_tex = np.zeros(0, _F32)
        tree_kind = tree_tone = np.zeros(0, np.uint8)
    del Hf, kind_map, tone_map, alpha, mask, clump

    # ---- paint as sparse arrays -----------------------------------------------------------------
    pw, py = paint_w.ravel(), paint_y.ravel()
    both = np.maximum(pw, py)
    paint_idx = np.flatnonzero(both)
    paint_a = both[paint_idx].astype(_F32) / 255.0
    paint_yellow = py[paint_idx] > pw[paint_idx]
    # paint never shows on water or grass
    ok = np.isin(cls.ravel()[paint_idx], (ROAD, PARKING, TRACK, PITCH, COURT, COURT_EDGE, PLAZA,
                                          PATH, CURB))
    paint_idx, paint_a, paint_yellow = paint_idx[ok], paint_a[ok], paint_yellow[ok]

    return _Layout(size=S, ang=ang, cls=cls, paint_idx=paint_idx, paint_a=paint_a,
                   paint_yellow=paint_yellow, cls3=cv2.merge([cls, cls, cls]), tex=tex,
                   mow=mow, veg=veg, n_low=n_low, n_mid=n_mid,
                   n_fine=n_fine, tree_idx=tree_idx, tree_gx=tree_gx, tree_gy=tree_gy,
                   tree_a=tree_a, tree_kind=tree_kind, tree_tone=tree_tone, tree_tex=tree_tex,
                   trees=tree_arr, buildings=buildings, slots=slots,
                   lanes=lanes, colours=colours)


def _fill_add(arr: np.ndarray, poly: np.ndarray, val: float) -> None:
    """arr += val inside poly (local, clipped)."""
    S0, S1 = arr.shape
    x0, y0 = np.floor(poly.min(0)).astype(int)
    x1, y1 = np.ceil(poly.max(0)).astype(int) + 1
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, S1), min(y1, S0)
    if cx0 >= cx1 or cy0 >= cy1:
        return
    m = np.zeros((cy1 - cy0, cx1 - cx0), np.uint8)
    _fill(m, [poly - (cx0, cy0)], 255, aa=True)
    arr[cy0:cy1, cx0:cx1] += m.astype(_F32) * _F32(val / 255.0)


# --------------------------------------------------------------------------------------------
# one imagery year
# --------------------------------------------------------------------------------------------
@dataclass
class _Look:
    index: int
    season: float        # 0 dry / winter .. 1 lush summer
    sun_az: float        # degrees clockwise from north
    sun_el: float        # degrees above the horizon
    wb: np.ndarray       # per-channel gains
    brightness: float
    contrast: float
    gamma: float
    saturation: float
    haze: float
    haze_col: np.ndarray
    blur: float
    grain: float
    shadow_depth: float  # fraction of light left in shadow
    paint_fresh: float
    mow_amp: float
    seam: tuple | None   # (a, b, c, gain): gain where a*x + b*y > c
    bare_trees: bool


def _make_looks(seed: int, years) -> dict[int, _Look]:
    order = {y: i for i, y in enumerate(sorted(years))}
    flip = int(_rng(seed, 4).integers(2))
    looks = {}
    for y in years:
        r = _rng(seed, 5, y)
        i = order[y]
        green = (i + flip) % 2 == 0
        season = r.uniform(0.72, 1.0) if green else r.uniform(0.0, 0.35)
        el = r.uniform(50, 68) if green else r.uniform(27, 42)
        az = r.uniform(125, 152) if green else r.uniform(160, 210)
        wb = np.array([r.uniform(0.9, 1.1), r.uniform(0.95, 1.05), r.uniform(0.88, 1.12)])
        wb /= wb.mean()
        seam = None
        if r.random() < 0.6:
            t = r.uniform(0, math.pi)
            seam = (math.cos(t), math.sin(t), r.uniform(0.3, 0.7), r.uniform(0.95, 1.05))
        looks[y] = _Look(
            index=i, season=float(season), sun_az=float(az), sun_el=float(el), wb=wb,
            brightness=float(r.uniform(0.88, 1.12)), contrast=float(r.uniform(0.85, 1.15)),
            gamma=float(r.uniform(0.85, 1.15)), saturation=float(r.uniform(0.75, 1.15)),
            haze=float(r.uniform(0.0, 0.12)),
            haze_col=np.array([r.uniform(150, 190), r.uniform(165, 200), r.uniform(185, 225)]),
            blur=float(r.uniform(0.5, 1.2)), grain=float(r.uniform(2.0, 5.0)),
            shadow_depth=float(r.uniform(0.38, 0.55)), paint_fresh=float(r.uniform(0.55, 1.0)),
            mow_amp=float(r.uniform(0.0, 0.06)) * (1.0 if green else 0.4), seam=seam,
            bare_trees=bool(r.random() < 0.5))
    return looks


def _palette(L: _Layout, look: _Look):
    s = look.season
    c = L.colours
    P = np.zeros((_N_CLASSES, 3), np.float64)
    P[LAWN] = _lerp([150, 140, 100], [92, 114, 60], s)
    P[MEADOW] = _lerp([160, 146, 108], [106, 118, 68], s)
    P[DIRT] = [146, 126, 100]
    P[ROAD] = c["road"]
    P[PARKING] = c["parking"]
    P[PATH] = c["path"]
    P[PLAZA] = c["plaza"]
    P[CURB] = [198, 196, 190]
    P[WATER] = _lerp(c["water"], np.asarray(c["water"]) * [0.9, 1.1, 0.8], s)
    P[BANK] = _lerp([128, 116, 92], [96, 104, 70], s)
    P[TRACK] = c["track"]
    P[PITCH] = [58, 118, 62] if c["turf"] else _lerp([140, 134, 84], [72, 128, 48], s)
    P[COURT] = c["court"]
    P[COURT_EDGE] = c["court_edge"]
    return P.astype(_F32)


def _static_luts(colours: dict):
    """Per-class texture amplitudes (mid, fine), vegetation and mowing weights."""
    amp_mid = np.zeros(_N_CLASSES)
    amp_fine = np.zeros(_N_CLASSES)
    for k, (m, f) in {LAWN: (0.06, 0.10), MEADOW: (0.10, 0.15), DIRT: (0.12, 0.08),
                      ROAD: (0.05, 0.07), PARKING: (0.05, 0.07), PATH: (0.05, 0.05),
                      PLAZA: (0.05, 0.05), CURB: (0.03, 0.04), WATER: (0.04, 0.015),
                      BANK: (0.15, 0.12), TRACK: (0.03, 0.05), PITCH: (0.05, 0.03),
                      COURT: (0.02, 0.03), COURT_EDGE: (0.02, 0.03)}.items():
        amp_mid[k], amp_fine[k] = m, f
    veg = np.zeros(_N_CLASSES)
    veg[[LAWN, MEADOW]] = 1.0
    veg[PITCH] = 0.0 if colours["turf"] else 0.35
    veg[BANK] = 0.5
    mow = np.zeros(_N_CLASSES)
    mow[LAWN] = 1.0
    return amp_mid, amp_fine, veg, mow


def _sun_vectors(look: _Look):
    az = math.radians(look.sun_az)
    toward = np.array([math.sin(az), -math.cos(az)])     # (dx, dy) towards the sun
    shadow_len = 1.0 / math.tan(math.radians(look.sun_el))  # metres of shadow per metre height
    return toward, shadow_len


def _shadow_hull(poly: np.ndarray, off: np.ndarray) -> np.ndarray:
    pts = np.vstack([poly, poly + off]).astype(np.float32)
    return cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)


def _roof_faces(c, hl, hw, ang, hip: bool):
    """Faces of a pitched roof: [(polygon, horizontal normal)]."""
    u, v = _uv(ang)
    c = np.asarray(c, np.float64)
    if hw > hl:
        u, v, hl, hw = v, -u, hw, hl
    rl = max(hl - hw, 0.0) if hip else hl
    r1, r2 = c - rl * u, c + rl * u
    a, b = c - hl * u, c + hl * u
    faces = [(np.array([a + hw * v, b + hw * v, r2, r1]), v),
             (np.array([a - hw * v, b - hw * v, r2, r1]), -v)]
    if hip:
        faces.append((np.array([b - hw * v, b + hw * v, r2]), u))
        faces.append((np.array([a - hw * v, a + hw * v, r1]), -u))
    return faces, (r1, r2), u, v


def _draw_building(img: np.ndarray, b: _Building, look: _Look, L: _Layout, colour) -> None:
    S = L.size
    polys = b.polys()
    allp = np.vstack(polys)
    x0, y0 = np.floor(allp.min(0)).astype(int) - 3
    x1, y1 = np.ceil(allp.max(0)).astype(int) + 4
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, S), min(y1, S)
    if cx0 >= cx1 or cy0 >= cy1:
        return
    off = np.array([cx0, cy0], np.float64)
    h, w = cy1 - cy0, cx1 - cx0
    mask = np.zeros((h, w), np.uint8)
    _fill(mask, [p - off for p in polys], 255, aa=True)
    col = np.empty((h, w, 3), _F32)
    col[:] = colour
    toward, slen = _sun_vectors(look)
    cos_e = math.cos(math.radians(look.sun_el))
    if b.roof == "flat":
        hard = (mask > 127).astype(np.uint8)
        pw = max(2, int(round(_px(0.45))))
        er = cv2.erode(hard, np.ones((2 * pw + 1, 2 * pw + 1), np.uint8))
        border = (hard > 0) & (er == 0)
        col[border] *= _F32(1.12)
        # parapet shadow on the roof, on the side away from the sun
        sh_off = -toward * _px(0.6) * slen
        M = np.float32([[1, 0, sh_off[0]], [0, 1, sh_off[1]]])
        shifted = cv2.warpAffine(border.astype(np.uint8), M, (w, h))
        col[(shifted > 0) & (er > 0)] *= _F32(0.75)
        for c, hl, hw, a_, hm, ucol in b.units:
            p = _rect(np.asarray(c) - off, hl, hw, a_)
            tmp = np.zeros((h, w), np.uint8)
            _fill(tmp, [_shadow_hull(p, -toward * _px(hm) * slen)], 1)
            col[(tmp > 0) & (er > 0)] *= _F32(0.6)
            _fill(col, [p], tuple(float(x) for x in ucol))
            _polyline(col, p, tuple(float(x) * 1.12 for x in ucol), 1, closed=True)
        for c, hl, hw, a_ in b.panels:
            p = _rect(np.asarray(c) - off, hl, hw, a_)
            tmp = np.zeros((h, w), np.uint8)
            _fill(tmp, [_shadow_hull(p, -toward * _px(0.5) * slen)], 1)
            col[(tmp > 0) & (er > 0)] *= _F32(0.7)
            _fill(col, [p], (32.0, 42.0, 70.0))
            qu, _qv = _uv(a_)
            for k in np.arange(-hl, hl, _px(1.0)):
                q0 = np.asarray(c) - off + k * qu
                _polyline(col, np.array([q0 - hw * _uv(a_)[1], q0 + hw * _uv(a_)[1]]),
                          (60.0, 70.0, 95.0), 1)
    else:
        for c, hl, hw, a_ in b.parts:
            faces, (r1, r2), pu, pv = _roof_faces(np.asarray(c) - off, hl, hw, a_,
                                                  b.roof == "hip")
            for poly, nrm in faces:
                k = 1.0 + 0.32 * cos_e * float(nrm @ toward) - 0.05
                _fill(col, [poly], tuple(float(x) * k for x in colour))
            if b.material in (1, 2):
                lines = np.zeros((h, w), np.uint8)
                hl_, hw_ = (hl, hw) if hl >= hw else (hw, hl)
                if b.material == 1:   # tile courses parallel to the ridge
                    for t in np.arange(-hw_, hw_, _px(0.5)):
                        q = np.array([np.asarray(c) - off - hl_ * pu + t * pv,
                                      np.asarray(c) - off + hl_ * pu + t * pv])
                        _polyline(lines, q, 255, 1)
                else:                 # standing seams across the ridge
                    for t in np.arange(-hl_, hl_, _px(0.8)):
                        q = np.array([np.asarray(c) - off + t * pu - hw_ * pv,
                                      np.asarray(c) - off + t * pu + hw_ * pv])
                        _polyline(lines, q, 255, 1)
                fm = np.zeros((h, w), np.uint8)
                _fill(fm, [f[0] for f in faces[:2]], 1)
                sel = (lines > 0) & (fm > 0)
                col[sel] *= _F32(0.78 if b.material == 1 else 1.12)
            ridge_col = tuple(float(x) * 1.15 for x in colour)
            _polyline(col, np.array([r1, r2]), ridge_col, max(1.0, _px(0.3)))
            if b.roof == "hip":
                for end, sgn in ((r2, 1), (r1, -1)):
                    for sv in (-1, 1):
                        corner = (np.asarray(c) - off + sgn * max(hl, hw) * pu
                                  + sv * min(hl, hw) * pv)
                        _polyline(col, np.array([end, corner]), ridge_col, 1)
        # gutter
        for p in polys:
            _polyline(col, p - off, tuple(float(x) * 0.7 for x in colour), 1, closed=True)
    tex = L.n_fine[cy0:cy1, cx0:cx1] * _F32(0.05) + L.n_mid[cy0:cy1, cx0:cx1] * _F32(0.035) \
        + L.n_low[cy0:cy1, cx0:cx1] * _F32(0.03)
    tex += _F32(1.0)
    col *= tex[..., None]
    a = (mask.astype(_F32) * _F32(1 / 255.0))[..., None]
    region = img[cy0:cy1, cx0:cx1]
    region += a * (col - region)


def _car_polys(p, ang):
    u, v = _uv(ang)
    hl, hw = _px(2.25), _px(0.9)
    ch = _px(0.35)
    p = np.asarray(p, np.float64)
    body = np.array([p - hl * u - (hw - ch) * v, p - (hl - ch) * u - hw * v,
                     p + (hl - ch) * u - hw * v, p + hl * u - (hw - ch) * v,
                     p + hl * u + (hw - ch) * v, p + (hl - ch) * u + hw * v,
                     p - (hl - ch) * u + hw * v, p - hl * u + (hw - ch) * v])
    wind = _rect(p + hl * 0.38 * u, hl * 0.17, hw * 0.82, ang)
    rear = _rect(p - hl * 0.55 * u, hl * 0.1, hw * 0.78, ang)
    roof = _rect(p - hl * 0.1 * u, hl * 0.3, hw * 0.78, ang)
    return body, wind, rear, roof


def _render_year(L: _Layout, look: _Look, seed: int, year: int) -> np.ndarray:
    S = L.size
    yr = _rng(seed, 6, year)
    cls = L.cls
    P = _palette(L, look)
    lut3 = np.zeros((256, 1, 3), _F32)
    lut3[:_N_CLASSES, 0] = P
    img = cv2.LUT(L.cls3, lut3)                       # (S, S, 3) float32 base colours
    # ---- ground texture: the static multiplicative field plus this year's mowing ----------
    if L.mow is not None and look.mow_amp > 0:
        fac = L.mow * _F32(look.mow_amp * (1 if yr.random() < 0.5 else -1))
        fac += L.tex
    else:
        fac = L.tex
    img *= fac[..., None]
    del fac
    # vegetation patches: locally drier or greener than the season
    dv = (np.array([152, 140, 96]) - np.array([82, 118, 50])) * 0.22 * yr.uniform(0.6, 1.4)
    for ch in range(3):
        img[..., ch] += L.veg * _F32(dv[ch])
    # construction sites / cleared ground where a building is missing this year
    for b in L.buildings:
        if not b.present(look.index) and b.absent_fill >= 0:
            _ground_patch(img, b.polys(_px(2.5)), P[b.absent_fill], L)
    # ---- paint -----------------------------------------------------------------------------
    flat = img.reshape(-1, 3)
    if len(L.paint_idx):
        wear = np.clip(0.75 + 0.35 * L.n_mid.ravel()[L.paint_idx], 0.2, 1.0)
        a = (L.paint_a * wear * look.paint_fresh).astype(_F32)[:, None]
        pc = np.where(L.paint_yellow[:, None], np.array([222, 186, 64], _F32),
                      np.array([232, 232, 226], _F32))
        cur = flat[L.paint_idx]
        flat[L.paint_idx] = cur + a * (pc - cur)
    # ---- cars --------------------------------------------------------------------------------
    toward, slen = _sun_vectors(look)
    shadow_dir = -toward
    lot_fill = {}
    for p, ang, col, lot in L.slots:
        if lot not in lot_fill:
            lot_fill[lot] = yr.uniform(0.1, 0.6)
        if col is None:
            if yr.random() > lot_fill[lot]:
                continue
            col = _CAR_COLOURS[yr.choice(len(_CAR_COLOURS), p=_CAR_P)]
            jit = yr.normal(0, _px(0.15), 2)
            ang = ang + yr.normal(0, 0.04)
        else:
            jit = np.zeros(2)
        _draw_car(img, np.asarray(p) + jit, ang, col, shadow_dir * _px(1.4) * slen, P[ROAD])
    for pts, off in L.lanes:
        q, _s = _resample(pts, _px(1.0))
        if len(q) < 3:
            continue
        n_cars = yr.poisson(len(q) * _M / 60.0)
        for _k in range(n_cars):
            i = int(yr.integers(1, len(q) - 1))
            d = q[i + 1] - q[i - 1]
            d /= max(np.hypot(*d), 1e-9)
            nrm = np.array([-d[1], d[0]])
            pos = q[i] + off * nrm
            if not (0 <= pos[0] < S and 0 <= pos[1] < S) or L.cls[int(pos[1]), int(pos[0])] != ROAD:
                continue
            heading = math.atan2(d[1], d[0]) + (0 if off > 0 else math.pi)
            col = _CAR_COLOURS[yr.choice(len(_CAR_COLOURS), p=_CAR_P)]
            _draw_car(img, pos, heading, col, shadow_dir * _px(1.4) * slen, P[ROAD])
    # ---- shadows of buildings and trees ------------------------------------------------------
    sh = np.zeros((S, S), np.uint8)
    trees = L.trees
    if len(trees):
        if look.bare_trees:
            decid_density = 0.35 + 0.6 * look.season
        else:
            decid_density = 0.55 + 0.45 * look.season
        sin_e = math.sin(math.radians(look.sun_el))
        for kind, val in ((_SHRUB, 200), (_DECIDUOUS, int(235 * decid_density)),
                          (_EVERGREEN, 235)):
            sel = trees[trees[:, 4] == kind]
            for x, y, r_, h, _k, _d in sel:
                crown_h = max(h - _M * r_, 0.5 * h) if kind != _SHRUB else h * 0.5
                c2 = np.array([x, y]) + shadow_dir * _px(crown_h) * slen
                ax_long = r_ / max(sin_e, 0.2)
                ang_deg = math.degrees(math.atan2(shadow_dir[1], shadow_dir[0]))
                cv2.ellipse(sh, (int(round(c2[0] * _ONE)), int(round(c2[1] * _ONE))),
                            (int(round(ax_long * _ONE * 0.95)), int(round(r_ * _ONE * 0.95))),
                            ang_deg, 0, 360, val, -1, cv2.LINE_8, _SHIFT)
                if kind != _SHRUB:
                    _polyline(sh, np.array([[x, y], c2]), val, _px(0.35))
    for b in L.buildings:
        if not b.present(look.index):
            continue
        off = shadow_dir * _px(b.height) * slen
        for p in b.polys():
            _fill(sh, [_shadow_hull(p, off)], 255)
    sh = cv2.GaussianBlur(sh, (0, 0), 1.1)
    # light left in the shade, per channel (the shade is lit by the blue sky)
    tint = np.array([1.06, 1.0, 0.9])
    lev = np.arange(256) / 255.0 * (1.0 - look.shadow_depth)
    for ch in range(3):
        img[..., ch] *= cv2.LUT(sh, (1.0 - lev * tint[ch]).astype(_F32))
    del sh
    # ---- tree crowns ---------------------------------------------------------------------------
    if len(L.tree_idx):
        s = look.season
        ev = _lerp([40, 62, 36], [44, 70, 38], s)
        if look.bare_trees:
            dec = _lerp([112, 100, 84], [62, 96, 42], s)
        else:
            dec = _lerp([150, 112, 56], [62, 96, 42], s)
        shrub = _lerp([70, 80, 50], [56, 88, 40], s)
        base = np.array([[0, 0, 0], ev, dec, shrub], _F32)[L.tree_kind]
        tone = (0.78 + 0.44 * L.tree_tone.astype(_F32) / 255.0)
        # Lambert shading of the crown height field
        el = math.radians(look.sun_el)
        lx, ly, lz = math.cos(el) * toward[0], math.cos(el) * toward[1], math.sin(el)
        gx, gy = L.tree_gx, L.tree_gy
        lum = (-gx * lx - gy * ly + lz) / np.sqrt(1 + gx * gx + gy * gy)
        shade = 0.42 + 0.85 * np.clip(lum, 0, 1)
        shade *= 1 + 0.25 * L.tree_tex
        k = (tone * shade).astype(_F32)[:, None]
        colr = base * k
        a = L.tree_a.copy()
        if look.season < 0.5:
            a = np.where(L.tree_kind == _DECIDUOUS,
                         a * (0.55 + 0.45 * look.season * 2) * (1 if not look.bare_trees
                                                                else 0.85), a)
        # a crown under a building shadow: darken with the ground it stands on
        cur = flat[L.tree_idx]
        grd = P[cls.ravel()[L.tree_idx]]
        under = np.clip(cur.sum(1) / np.maximum(grd.sum(1), 1.0), 0.3, 1.2)[:, None]
        under = np.minimum(under / 0.9, 1.0)
        colr *= np.where(under < 0.75, under, 1.0)
        flat[L.tree_idx] = cur + a.astype(_F32)[:, None] * (colr - cur)
    # ---- roofs -------------------------------------------------------------------------------
    for b in L.buildings:
        if not b.present(look.index):
            continue
        colour = b.colour
        if b.repaint is not None and look.index >= b.repaint[0]:
            colour = b.repaint[1]
        _draw_building(img, b, look, L, colour)
    # ---- acquisition: seam, haze, colour balance, sharpness, grain -------------------------
    if look.seam is not None:
        a_, b_, c_, g = look.seam
        side = (np.arange(S, dtype=_F32)[None, :] * _F32(a_ / S)
                + np.arange(S, dtype=_F32)[:, None] * _F32(b_ / S)) > _F32(c_ * (abs(a_) + abs(b_)))
        img *= np.where(side, _F32(g), _F32(1.0))[..., None]
    # grain: uniform noise of the chosen standard deviation (the blur below makes it Gaussian)
    g = yr.integers(0, 256, (S, S), dtype=np.uint8).astype(_F32)
    k = look.grain / 73.9
    g *= _F32(k)
    g += _F32(0.5 - 127.5 * k)
    img += g[..., None]
    del g
    np.clip(img, 0, 255, out=img)
    out = img.astype(np.uint8)
    del img
    if look.blur > 0.3:
        out = cv2.GaussianBlur(out, (0, 0), look.blur)
    # colour matrix: white balance, saturation, haze, brightness
    sat = look.saturation
    lum_w = np.array([0.299, 0.587, 0.114])
    Msat = sat * np.eye(3) + (1 - sat) * np.outer(np.ones(3), lum_w)
    Mc = np.diag(look.wb * look.brightness * (1 - look.haze)) @ Msat
    off = look.haze * look.haze_col
    M = np.hstack([Mc, off[:, None]]).astype(np.float32)
    out = cv2.transform(out, M)
    # tone curve: contrast about mid-grey and gamma, per channel via a table
    x = np.arange(256, dtype=np.float64) / 255.0
    y = np.clip((x - 0.45) * look.contrast + 0.45, 0, 1) ** look.gamma
    lut = np.clip(np.round(y * 255.0), 0, 255).astype(np.uint8)
    return cv2.LUT(out, lut)


def _ground_patch(img: np.ndarray, polys: list, colour, L: _Layout) -> None:
    """Bare ground of `colour` over the union of polys, textured like the rest."""
    S = L.size
    allp = np.vstack(polys)
    x0, y0 = np.floor(allp.min(0)).astype(int) - 2
    x1, y1 = np.ceil(allp.max(0)).astype(int) + 3
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, S), min(y1, S)
    if x0 >= x1 or y0 >= y1:
        return
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    _fill(mask, [p - (x0, y0) for p in polys], 255, aa=True)
    tex = 1 + 0.14 * L.n_mid[y0:y1, x0:x1] + 0.1 * L.n_fine[y0:y1, x0:x1] \
        + 0.08 * L.n_low[y0:y1, x0:x1]
    col = tex[..., None] * np.asarray(colour, _F32)
    a = (mask.astype(_F32) / 255.0)[..., None]
    region = img[y0:y1, x0:x1]
    region += a * (col - region)


def _stripes(S: int, ang: float, period: float, phase: float) -> np.ndarray:
    """Soft square-wave stripes clip(3 sin(2 pi u / period + phase)) with u = x cos + y sin,
    as an (S, S) float32 field: a 1-D profile spread by cv2.warpAffine."""
    ca, sa = math.cos(ang), math.sin(ang)
    corners = np.array([0.0, ca * (S - 1), sa * (S - 1), ca * (S - 1) + sa * (S - 1)])
    u0, u1 = corners.min(), corners.max()
    n = int(math.ceil(u1 - u0)) + 3
    u = np.arange(n, dtype=np.float64) + u0
    row = np.clip(3.0 * np.sin(2 * math.pi * u / period + phase), -1, 1).astype(_F32)[None, :]
    M = np.float32([[ca, sa, -u0], [0, 0, 0]])
    return cv2.warpAffine(row, M, (S, S), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def _lut1(table: np.ndarray, cls: np.ndarray) -> np.ndarray:
    """table[cls] as float32 through cv2.LUT (much faster than numpy fancy indexing)."""
    lut = np.zeros(256, _F32)
    lut[:len(table)] = table
    return cv2.LUT(cls, lut)


def _draw_car(img, p, ang, col, shadow_off, asphalt) -> None:
    body, wind, rear, roof = _car_polys(p, ang)
    dark = tuple(float(x) * 0.45 for x in asphalt)
    _fill(img, [_shadow_hull(body, shadow_off)], dark)
    c = tuple(float(x) for x in col)
    _fill(img, [body], c)
    glass = (38.0, 44.0, 52.0)
    _fill(img, [wind], glass)
    _fill(img, [rear], glass)
    _fill(img, [roof], tuple(min(255.0, float(x) * 1.06 + 6) for x in col))


def render_world(seed: int, spec: WorldSpec = WorldSpec()) -> dict[int, np.ndarray]:
    """{year: HxWx3 uint8 RGB orthophoto}; same layout in every year, deterministic for a seed."""
    S = int(spec.size_px)
    if S < 64:
        raise ValueError(f"size_px must be at least 64, got {spec.size_px}")
    years = tuple(int(y) for y in spec.years)
    if not years or len(set(years)) != len(years):
        raise ValueError(f"years must be distinct and non-empty, got {spec.years}")
    layout = _build_layout(seed, S, len(years))
    looks = _make_looks(seed, years)
    return {y: _render_year(layout, looks[y], seed, y) for y in years}
