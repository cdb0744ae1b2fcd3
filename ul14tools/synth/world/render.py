"""One imagery year of a layout, pass by pass: ground, paint, cars, shadows, tree crowns, roofs,
then the acquisition (mosaic seam, grain, blur, colour balance, tone curve)."""
from __future__ import annotations

import math

import cv2
import numpy as np

from .common import (DECIDUOUS, EVERGREEN, METRES_PER_PX, N_GROUND_CLASSES, ROAD, SHRUB,
                     STREAM_RENDER, px, random_car_colour, seeded_rng)
from .geometry import lerp, rect, resample, unit_vectors
from .layout import Layout
from .look import Look, ground_palette, sun_vectors
from .raster import SUBPIXEL_BITS, SUBPIXEL_ONE, fill, polyline, shadow_hull
from .roofs import draw_building


def render_year(layout: Layout, look: Look, seed: int, year: int) -> np.ndarray:
    """The (size, size, 3) uint8 RGB orthophoto of `layout` in `year`."""
    rng = seeded_rng(seed, STREAM_RENDER, year)
    palette = ground_palette(layout.colours, look)
    lut = np.zeros((256, 1, 3), np.float32)
    lut[:N_GROUND_CLASSES, 0] = palette
    img = cv2.LUT(layout.ground3, lut)                # (size, size, 3) float32 base colours
    _texture_ground(img, layout, look, rng)
    for b in layout.buildings:   # construction sites / cleared ground where a building is missing
        if not b.present(look.index) and b.absent_fill >= 0:
            _ground_patch(img, b.polys(px(2.5)), palette[b.absent_fill], layout)
    _paint(img, layout, look)
    toward, shadow_len = sun_vectors(look)
    car_shadow = -toward * px(1.4) * shadow_len
    _parked_cars(img, layout, rng, car_shadow, palette[ROAD])
    _moving_cars(img, layout, rng, car_shadow, palette[ROAD])
    _shade(img, _shadow_map(layout, look), look)
    _tree_crowns(img, layout, look, palette, toward)
    for b in layout.buildings:
        if not b.present(look.index):
            continue
        colour = b.colour
        if b.repaint is not None and look.index >= b.repaint[0]:
            colour = b.repaint[1]
        draw_building(img, b, look, (layout.noise_low, layout.noise_mid, layout.noise_fine),
                      colour)
    _seam_and_grain(img, look, rng)
    np.clip(img, 0, 255, out=img)
    out = img.astype(np.uint8)
    del img
    return _camera_colour(out, look)


def _texture_ground(img, layout: Layout, look: Look, rng) -> None:
    """The static multiplicative texture plus this year's mowing, then vegetation patches that
    are locally drier or greener than the season."""
    if layout.mowing is not None and look.mow_amp > 0:
        factor = layout.mowing * np.float32(look.mow_amp * (1 if rng.random() < 0.5 else -1))
        factor += layout.texture
    else:
        factor = layout.texture
    img *= factor[..., None]
    del factor
    dv = (np.array([152, 140, 96]) - np.array([82, 118, 50])) * 0.22 * rng.uniform(0.6, 1.4)
    for ch in range(3):
        img[..., ch] += layout.vegetation * np.float32(dv[ch])


def _ground_patch(img: np.ndarray, polys: list, colour, layout: Layout) -> None:
    """Bare ground of `colour` over the union of polys, textured like the rest."""
    size = layout.size
    allp = np.vstack(polys)
    x0, y0 = np.floor(allp.min(0)).astype(int) - 2
    x1, y1 = np.ceil(allp.max(0)).astype(int) + 3
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, size), min(y1, size)
    if x0 >= x1 or y0 >= y1:
        return
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    fill(mask, [p - (x0, y0) for p in polys], 255, aa=True)
    tex = 1 + 0.14 * layout.noise_mid[y0:y1, x0:x1] + 0.1 * layout.noise_fine[y0:y1, x0:x1] \
        + 0.08 * layout.noise_low[y0:y1, x0:x1]
    col = tex[..., None] * np.asarray(colour, np.float32)
    a = (mask.astype(np.float32) / 255.0)[..., None]
    region = img[y0:y1, x0:x1]
    region += a * (col - region)


def _paint(img, layout: Layout, look: Look) -> None:
    """Road and field markings, worn where the mid-frequency noise is low."""
    if not len(layout.paint_pixels):
        return
    flat = img.reshape(-1, 3)
    wear = np.clip(0.75 + 0.35 * layout.noise_mid.ravel()[layout.paint_pixels], 0.2, 1.0)
    a = (layout.paint_alpha * wear * look.paint_fresh).astype(np.float32)[:, None]
    paint = np.where(layout.paint_yellow[:, None], np.array([222, 186, 64], np.float32),
                     np.array([232, 232, 226], np.float32))
    cur = flat[layout.paint_pixels]
    flat[layout.paint_pixels] = cur + a * (paint - cur)


def _parked_cars(img, layout: Layout, rng, shadow_offset, asphalt) -> None:
    """Every lot is filled to its own level this year; some slots always hold the same car."""
    lot_fill = {}
    for centre, angle, colour, lot in layout.car_slots:
        if lot not in lot_fill:
            lot_fill[lot] = rng.uniform(0.1, 0.6)
        if colour is None:
            if rng.random() > lot_fill[lot]:
                continue
            colour = random_car_colour(rng)
            jitter = rng.normal(0, px(0.15), 2)
            angle = angle + rng.normal(0, 0.04)
        else:
            jitter = np.zeros(2)
        _draw_car(img, np.asarray(centre) + jitter, angle, colour, shadow_offset, asphalt)


def _moving_cars(img, layout: Layout, rng, shadow_offset, asphalt) -> None:
    """Cars on the road lanes, about one per 60 m of lane, driving on the right."""
    size = layout.size
    for pts, off in layout.lanes:
        q, _s = resample(pts, px(1.0))
        if len(q) < 3:
            continue
        n_cars = rng.poisson(len(q) * METRES_PER_PX / 60.0)
        for _k in range(n_cars):
            i = int(rng.integers(1, len(q) - 1))
            d = q[i + 1] - q[i - 1]
            d /= max(np.hypot(*d), 1e-9)
            normal = np.array([-d[1], d[0]])
            at = q[i] + off * normal
            if not (0 <= at[0] < size and 0 <= at[1] < size) \
                    or layout.ground[int(at[1]), int(at[0])] != ROAD:
                continue
            heading = math.atan2(d[1], d[0]) + (0 if off > 0 else math.pi)
            _draw_car(img, at, heading, random_car_colour(rng), shadow_offset, asphalt)


def _car_polys(p, angle):
    """Body (chamfered), windscreen, rear window and roof of a car centred at p."""
    u, v = unit_vectors(angle)
    hl, hw = px(2.25), px(0.9)
    ch = px(0.35)
    p = np.asarray(p, np.float64)
    body = np.array([p - hl * u - (hw - ch) * v, p - (hl - ch) * u - hw * v,
                     p + (hl - ch) * u - hw * v, p + hl * u - (hw - ch) * v,
                     p + hl * u + (hw - ch) * v, p + (hl - ch) * u + hw * v,
                     p - (hl - ch) * u + hw * v, p - hl * u + (hw - ch) * v])
    windscreen = rect(p + hl * 0.38 * u, hl * 0.17, hw * 0.82, angle)
    rear = rect(p - hl * 0.55 * u, hl * 0.1, hw * 0.78, angle)
    roof = rect(p - hl * 0.1 * u, hl * 0.3, hw * 0.78, angle)
    return body, windscreen, rear, roof


def _draw_car(img, p, angle, colour, shadow_offset, asphalt) -> None:
    body, windscreen, rear, roof = _car_polys(p, angle)
    fill(img, [shadow_hull(body, shadow_offset)], tuple(float(x) * 0.45 for x in asphalt))
    fill(img, [body], tuple(float(x) for x in colour))
    glass = (38.0, 44.0, 52.0)
    fill(img, [windscreen], glass)
    fill(img, [rear], glass)
    fill(img, [roof], tuple(min(255.0, float(x) * 1.06 + 6) for x in colour))


def _shadow_map(layout: Layout, look: Look) -> np.ndarray:
    """uint8 shadow strength of trees and the buildings present this year, softened."""
    toward, shadow_len = sun_vectors(look)
    shadow_dir = -toward
    shadows = np.zeros((layout.size, layout.size), np.uint8)
    if len(layout.trees):
        _tree_shadows(shadows, layout.trees, look, shadow_dir, shadow_len)
    for b in layout.buildings:
        if not b.present(look.index):
            continue
        off = shadow_dir * px(b.height) * shadow_len
        for p in b.polys():
            fill(shadows, [shadow_hull(p, off)], 255)
    return cv2.GaussianBlur(shadows, (0, 0), 1.1)


def _tree_shadows(shadows, trees, look: Look, shadow_dir, shadow_len) -> None:
    """An ellipse per crown, cast from its crown height, and a trunk line; deciduous trees let
    more light through in winter."""
    if look.bare_trees:
        decid_density = 0.35 + 0.6 * look.season
    else:
        decid_density = 0.55 + 0.45 * look.season
    sin_e = math.sin(math.radians(look.sun_el))
    for kind, val in ((SHRUB, 200), (DECIDUOUS, int(235 * decid_density)), (EVERGREEN, 235)):
        for x, y, radius, h, _k, _d in trees[trees[:, 4] == kind]:
            crown_h = max(h - METRES_PER_PX * radius, 0.5 * h) if kind != SHRUB else h * 0.5
            c2 = np.array([x, y]) + shadow_dir * px(crown_h) * shadow_len
            ax_long = radius / max(sin_e, 0.2)
            ang_deg = math.degrees(math.atan2(shadow_dir[1], shadow_dir[0]))
            cv2.ellipse(shadows,
                        (int(round(c2[0] * SUBPIXEL_ONE)), int(round(c2[1] * SUBPIXEL_ONE))),
                        (int(round(ax_long * SUBPIXEL_ONE * 0.95)),
                         int(round(radius * SUBPIXEL_ONE * 0.95))),
                        ang_deg, 0, 360, val, -1, cv2.LINE_8, SUBPIXEL_BITS)
            if kind != SHRUB:
                polyline(shadows, np.array([[x, y], c2]), val, px(0.35))


def _shade(img, shadows: np.ndarray, look: Look) -> None:
    """Light left in the shade, per channel (the shade is lit by the blue sky)."""
    tint = np.array([1.06, 1.0, 0.9])
    lev = np.arange(256) / 255.0 * (1.0 - look.shadow_depth)
    for ch in range(3):
        img[..., ch] *= cv2.LUT(shadows, (1.0 - lev * tint[ch]).astype(np.float32))


def _tree_crowns(img, layout: Layout, look: Look, palette, toward) -> None:
    """Crowns in the season's colours, Lambert-shaded from their height field."""
    canopy = layout.canopy
    if not len(canopy.pixels):
        return
    s = look.season
    evergreen = lerp([40, 62, 36], [44, 70, 38], s)
    if look.bare_trees:
        deciduous = lerp([112, 100, 84], [62, 96, 42], s)
    else:
        deciduous = lerp([150, 112, 56], [62, 96, 42], s)
    shrub = lerp([70, 80, 50], [56, 88, 40], s)
    base = np.array([[0, 0, 0], evergreen, deciduous, shrub], np.float32)[canopy.kind]
    tone = (0.78 + 0.44 * canopy.tone.astype(np.float32) / 255.0)
    el = math.radians(look.sun_el)
    lx, ly, lz = math.cos(el) * toward[0], math.cos(el) * toward[1], math.sin(el)
    gx, gy = canopy.slope_x, canopy.slope_y
    lum = (-gx * lx - gy * ly + lz) / np.sqrt(1 + gx * gx + gy * gy)
    shade = 0.42 + 0.85 * np.clip(lum, 0, 1)
    shade *= 1 + 0.25 * canopy.texture
    k = (tone * shade).astype(np.float32)[:, None]
    colour = base * k
    a = canopy.alpha.copy()
    if look.season < 0.5:
        a = np.where(canopy.kind == DECIDUOUS,
                     a * (0.55 + 0.45 * look.season * 2) * (1 if not look.bare_trees
                                                            else 0.85), a)
    # a crown under a building shadow: darken with the ground it stands on
    flat = img.reshape(-1, 3)
    cur = flat[canopy.pixels]
    ground = palette[layout.ground.ravel()[canopy.pixels]]
    under = np.clip(cur.sum(1) / np.maximum(ground.sum(1), 1.0), 0.3, 1.2)[:, None]
    under = np.minimum(under / 0.9, 1.0)
    colour *= np.where(under < 0.75, under, 1.0)
    flat[canopy.pixels] = cur + a.astype(np.float32)[:, None] * (colour - cur)


def _seam_and_grain(img, look: Look, rng) -> None:
    """A mosaic seam between two acquisitions, and sensor grain."""
    size = img.shape[0]
    if look.seam is not None:
        seam_x, seam_y, seam_at, gain = look.seam  # gain past the line
        side = (np.arange(size, dtype=np.float32)[None, :] * np.float32(seam_x / size)
                + np.arange(size, dtype=np.float32)[:, None] * np.float32(seam_y / size)) \
            > np.float32(seam_at * (abs(seam_x) + abs(seam_y)))
        img *= np.where(side, np.float32(gain), np.float32(1.0))[..., None]
    # grain: uniform noise of the chosen standard deviation (the blur below makes it Gaussian)
    grain = rng.integers(0, 256, (size, size), dtype=np.uint8).astype(np.float32)
    k = look.grain / 73.9
    grain *= np.float32(k)
    grain += np.float32(0.5 - 127.5 * k)
    img += grain[..., None]


def _camera_colour(out: np.ndarray, look: Look) -> np.ndarray:
    """Blur, then colour matrix (white balance, saturation, haze, brightness) and tone curve."""
    if look.blur > 0.3:
        out = cv2.GaussianBlur(out, (0, 0), look.blur)
    sat = look.saturation
    lum_w = np.array([0.299, 0.587, 0.114])
    saturate = sat * np.eye(3) + (1 - sat) * np.outer(np.ones(3), lum_w)
    balance = np.diag(look.wb * look.brightness * (1 - look.haze)) @ saturate
    off = look.haze * look.haze_col
    out = cv2.transform(out, np.hstack([balance, off[:, None]]).astype(np.float32))
    # tone curve: contrast about mid-grey and gamma, per channel via a table
    x = np.arange(256, dtype=np.float64) / 255.0
    y = np.clip((x - 0.45) * look.contrast + 0.45, 0, 1) ** look.gamma
    return cv2.LUT(out, np.clip(np.round(y * 255.0), 0, 255).astype(np.uint8))
