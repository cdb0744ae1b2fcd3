"""The ground as rasters shared by every year: the class map, noise fields and the static
texture (paving joints, pitch stripes, water depth, oil stains, net shadows, mowing stripes)."""
from __future__ import annotations

import math

import cv2
import numpy as np

from .common import (BANK, COURT, COURT_EDGE, CURB, DIRT, LAWN, MEADOW, N_GROUND_CLASSES,
                     PARKING, PATH, PITCH, PLAZA, ROAD, STREAM_NOISE, TRACK, WATER, px,
                     seeded_rng)
from .geometry import rect, unit_vectors
from .raster import fill, fill_add, lookup, noise, polyline, stripes
from .site import NetShadow, OilStain, PitchStripes, Site, WaterDepth


def draw_ground_map(site: Site) -> np.ndarray:
    """The (size, size) uint8 ground class of every pixel: lawn under the site's layers."""
    ground = np.full((site.size, site.size), LAWN, np.uint8)
    for _z, draw in sorted(site.ground_layers, key=lambda layer: layer[0]):
        draw(ground)
    return ground


def noise_fields(seed: int, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Low, mid and fine frequency noise, float32 (size, size) each."""
    rng = seeded_rng(seed, STREAM_NOISE)
    low = noise(rng, size, size, (512, 256, 128, 64), (1.0, 0.8, 0.55, 0.35))
    mid = noise(rng, size, size, (32, 16, 8), (1.0, 0.8, 0.6))
    fine = noise(rng, size, size, (8, 4, 2), (0.6, 0.8, 1.0))
    return low, mid, fine


def texture_fields(site: Site, ground: np.ndarray, noise_low, noise_mid, noise_fine):
    """(1 + static multiplicative texture, mowing stripes in [-1, 1] on lawns or None,
    signed vegetation patchiness)."""
    pattern = _static_pattern(site, ground)
    amp_mid, amp_fine, veg_weight, mow_weight = _class_weights(site.colours)
    texture = lookup(amp_mid, ground)
    texture *= noise_mid
    fine = lookup(amp_fine, ground)
    fine *= noise_fine
    texture += fine
    del fine
    texture += noise_low * np.float32(0.07)
    texture += pattern
    del pattern
    np.clip(texture, -0.7, 0.7, out=texture)
    texture += np.float32(1.0)
    mowing = _mowing_stripes(site, lookup(mow_weight, ground), noise_low)
    vegetation = lookup(veg_weight, ground)
    vegetation *= noise_low * np.float32(0.6) + noise_mid * np.float32(0.25)
    return texture, mowing, vegetation


def _mowing_stripes(site: Site, weight: np.ndarray, noise_low) -> np.ndarray | None:
    """Lawn mowing stripes, along or across the campus grid depending on the parcel."""
    if not weight.any():
        return None
    rng = site.rng
    period = px(rng.uniform(2.0, 3.2))
    both = [stripes(site.size, angle, period, rng.uniform(0, 2 * math.pi))
            for angle in (site.angle, site.angle + math.pi / 2)]
    mowing = np.where(noise_low[::-1] > 0.0, both[0], both[1])
    del both
    mowing *= weight
    return mowing


def _class_weights(colours: dict):
    """Per-class texture amplitudes (mid, fine), vegetation and mowing weights."""
    amp_mid = np.zeros(N_GROUND_CLASSES)
    amp_fine = np.zeros(N_GROUND_CLASSES)
    for k, (m, f) in {LAWN: (0.06, 0.10), MEADOW: (0.10, 0.15), DIRT: (0.12, 0.08),
                      ROAD: (0.05, 0.07), PARKING: (0.05, 0.07), PATH: (0.05, 0.05),
                      PLAZA: (0.05, 0.05), CURB: (0.03, 0.04), WATER: (0.04, 0.015),
                      BANK: (0.15, 0.12), TRACK: (0.03, 0.05), PITCH: (0.05, 0.03),
                      COURT: (0.02, 0.03), COURT_EDGE: (0.02, 0.03)}.items():
        amp_mid[k], amp_fine[k] = m, f
    veg = np.zeros(N_GROUND_CLASSES)
    veg[[LAWN, MEADOW]] = 1.0
    veg[PITCH] = 0.0 if colours["turf"] else 0.35
    veg[BANK] = 0.5
    mow = np.zeros(N_GROUND_CLASSES)
    mow[LAWN] = 1.0
    return amp_mid, amp_fine, veg, mow


def _static_pattern(site: Site, ground: np.ndarray) -> np.ndarray:
    """Signed multiplicative marks of the ground, float32 (size, size)."""
    size, rng = site.size, site.rng
    pattern = np.zeros((size, size), np.float32)
    _paving_joints(pattern, ground, site.angle, px(rng.uniform(0.6, 1.2)))
    xx = np.arange(size, dtype=np.float32)[None, :]
    yy = np.arange(size, dtype=np.float32)[:, None]
    for mark in site.patterns:
        if isinstance(mark, PitchStripes):
            _pitch_stripes(pattern, mark, xx, yy)
        elif isinstance(mark, WaterDepth):
            _water_depth(pattern, mark.poly)
        elif isinstance(mark, OilStain):
            fill_add(pattern, rect(mark.centre, px(1.3), px(0.45), mark.angle),
                     -0.09 * rng.uniform(0.3, 1.0))
        elif isinstance(mark, NetShadow):
            _along, across = unit_vectors(mark.angle)
            polyline(pattern, np.array([mark.centre - mark.half_length * across,
                                        mark.centre + mark.half_length * across]), -0.45,
                     max(1.0, px(0.12)))
    return pattern


def _paving_joints(pattern, ground, angle: float, tile: float) -> None:
    """A grid of joints, aligned with the campus, over every plaza."""
    _n, _labels, stats, _centroids = cv2.connectedComponentsWithStats(
        (ground == PLAZA).astype(np.uint8), connectivity=8)
    ca, sa = math.cos(angle), math.sin(angle)
    for x0, y0, bw, bh, _area in stats[1:]:
        yy = np.arange(y0, y0 + bh, dtype=np.float32)[:, None]
        xx = np.arange(x0, x0 + bw, dtype=np.float32)[None, :]
        uu = (xx * ca + yy * sa) / tile
        vv = (-xx * sa + yy * ca) / tile
        joint = (np.abs(uu - np.round(uu)) < 0.6 / tile) | (np.abs(vv - np.round(vv)) < 0.6 / tile)
        joint &= ground[y0:y0 + bh, x0:x0 + bw] == PLAZA
        pattern[y0:y0 + bh, x0:x0 + bw][joint] = -0.07


def _clipped_box(poly, size: int, pad_low: int, pad_high: int):
    x0, y0 = np.floor(poly.min(0)).astype(int) - pad_low
    x1, y1 = np.ceil(poly.max(0)).astype(int) + pad_high
    return max(x0, 0), max(y0, 0), min(x1, size), min(y1, size)


def _pitch_stripes(pattern, mark: PitchStripes, xx, yy) -> None:
    x0, y0, x1, y1 = _clipped_box(mark.poly, pattern.shape[0], 0, 1)
    if x0 >= x1 or y0 >= y1:
        return
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    fill(inside, [mark.poly - (x0, y0)], 1)
    uu = xx[:, x0:x1] * math.cos(mark.angle) + yy[y0:y1] * math.sin(mark.angle)
    st = np.where((np.floor(uu / mark.period) % 2) == 0, mark.amplitude,
                  -mark.amplitude).astype(np.float32)
    sub = pattern[y0:y1, x0:x1]
    sub[inside > 0] += st[inside > 0]


def _water_depth(pattern, poly) -> None:
    """Darker towards the middle of the pond, a light rim where the water is shallow."""
    x0, y0, x1, y1 = _clipped_box(poly, pattern.shape[0], 2, 3)
    if x0 >= x1 or y0 >= y1:
        return
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    fill(inside, [poly - (x0, y0)], 1)
    dist = cv2.distanceTransform(inside, cv2.DIST_L2, 5)
    depth = np.clip(dist / max(float(dist.max()), 1.0), 0, 1) ** 0.6
    sub = pattern[y0:y1, x0:x1]
    sub -= (0.35 * depth * (inside > 0)).astype(np.float32)
    sub += (0.12 * np.exp(-dist / px(0.8)) * (inside > 0)).astype(np.float32)
