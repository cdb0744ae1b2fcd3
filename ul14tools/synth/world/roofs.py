"""Roofs seen from above: flat ones with parapets, rooftop units and solar panels; gable and hip
roofs lit face by face, with tiles or standing seams, ridges and gutters."""
from __future__ import annotations

import math

import cv2
import numpy as np

from .common import px
from .geometry import rect, unit_vectors
from .look import Look, sun_vectors
from .raster import fill, polyline, shadow_hull
from .site import Building


def draw_building(img: np.ndarray, b: Building, look: Look, noise_fields, colour) -> None:
    """Blend the roof of `b` in `colour` into img; noise_fields: (low, mid, fine)."""
    size = img.shape[0]
    polys = b.polys()
    allp = np.vstack(polys)
    x0, y0 = np.floor(allp.min(0)).astype(int) - 3
    x1, y1 = np.ceil(allp.max(0)).astype(int) + 4
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, size), min(y1, size)
    if cx0 >= cx1 or cy0 >= cy1:
        return
    origin = np.array([cx0, cy0], np.float64)   # roof pixels are drawn in a local box
    h, w = cy1 - cy0, cx1 - cx0
    mask = np.zeros((h, w), np.uint8)
    fill(mask, [p - origin for p in polys], 255, aa=True)
    roof = np.empty((h, w, 3), np.float32)
    roof[:] = colour
    toward, shadow_len = sun_vectors(look)
    if b.roof == "flat":
        _flat_roof(roof, b, mask, toward, shadow_len, origin)
    else:
        for c, hl, hw, angle in b.parts:
            _pitched_roof(roof, b, np.asarray(c) - origin, hl, hw, angle, look, toward, colour)
        for p in polys:   # gutter
            polyline(roof, p - origin, tuple(float(x) * 0.7 for x in colour), 1, closed=True)
    low, mid, fine = (n[cy0:cy1, cx0:cx1] for n in noise_fields)
    tex = fine * np.float32(0.05) + mid * np.float32(0.035) + low * np.float32(0.03)
    tex += np.float32(1.0)
    roof *= tex[..., None]
    a = (mask.astype(np.float32) * np.float32(1 / 255.0))[..., None]
    region = img[cy0:cy1, cx0:cx1]
    region += a * (roof - region)


def _flat_roof(roof, b: Building, mask, toward, shadow_len, origin) -> None:
    h, w = mask.shape
    hard = (mask > 127).astype(np.uint8)
    pw = max(2, int(round(px(0.45))))
    inner = cv2.erode(hard, np.ones((2 * pw + 1, 2 * pw + 1), np.uint8))
    parapet = (hard > 0) & (inner == 0)
    roof[parapet] *= np.float32(1.12)
    # parapet shadow on the roof, on the side away from the sun
    sh_off = -toward * px(0.6) * shadow_len
    shift = np.float32([[1, 0, sh_off[0]], [0, 1, sh_off[1]]])
    shifted = cv2.warpAffine(parapet.astype(np.uint8), shift, (w, h))
    roof[(shifted > 0) & (inner > 0)] *= np.float32(0.75)
    for c, hl, hw, angle, height_m, unit_colour in b.units:
        p = rect(np.asarray(c) - origin, hl, hw, angle)
        shade = np.zeros((h, w), np.uint8)
        fill(shade, [shadow_hull(p, -toward * px(height_m) * shadow_len)], 1)
        roof[(shade > 0) & (inner > 0)] *= np.float32(0.6)
        fill(roof, [p], tuple(float(x) for x in unit_colour))
        polyline(roof, p, tuple(float(x) * 1.12 for x in unit_colour), 1, closed=True)
    for c, hl, hw, angle in b.panels:
        p = rect(np.asarray(c) - origin, hl, hw, angle)
        shade = np.zeros((h, w), np.uint8)
        fill(shade, [shadow_hull(p, -toward * px(0.5) * shadow_len)], 1)
        roof[(shade > 0) & (inner > 0)] *= np.float32(0.7)
        fill(roof, [p], (32.0, 42.0, 70.0))
        along, across = unit_vectors(angle)
        for k in np.arange(-hl, hl, px(1.0)):   # the cells of the array
            q0 = np.asarray(c) - origin + k * along
            polyline(roof, np.array([q0 - hw * across, q0 + hw * across]), (60.0, 70.0, 95.0), 1)


def roof_faces(c, hl, hw, angle, hip: bool):
    """Faces of a pitched roof: [(polygon, horizontal normal)], the ridge's ends, the axes."""
    u, v = unit_vectors(angle)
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


def _pitched_roof(roof, b: Building, centre, hl, hw, angle, look: Look, toward, colour) -> None:
    """One part of a gable or hip roof; `centre` in the local box."""
    faces, (r1, r2), pu, pv = roof_faces(centre, hl, hw, angle, b.roof == "hip")
    cos_e = math.cos(math.radians(look.sun_el))
    for poly, normal in faces:
        k = 1.0 + 0.32 * cos_e * float(normal @ toward) - 0.05
        fill(roof, [poly], tuple(float(x) * k for x in colour))
    if b.material in (1, 2):
        _roof_material(roof, b.material, faces, centre, hl, hw, pu, pv)
    ridge_colour = tuple(float(x) * 1.15 for x in colour)
    polyline(roof, np.array([r1, r2]), ridge_colour, max(1.0, px(0.3)))
    if b.roof == "hip":
        for end, sgn in ((r2, 1), (r1, -1)):
            for sv in (-1, 1):
                corner = centre + sgn * max(hl, hw) * pu + sv * min(hl, hw) * pv
                polyline(roof, np.array([end, corner]), ridge_colour, 1)


def _roof_material(roof, material: int, faces, centre, hl, hw, pu, pv) -> None:
    """Tile courses (1) or standing seams (2) on the two long faces."""
    h, w = roof.shape[:2]
    lines = np.zeros((h, w), np.uint8)
    long_half, short_half = (hl, hw) if hl >= hw else (hw, hl)
    if material == 1:   # tile courses parallel to the ridge
        for t in np.arange(-short_half, short_half, px(0.5)):
            q = np.array([centre - long_half * pu + t * pv, centre + long_half * pu + t * pv])
            polyline(lines, q, 255, 1)
    else:               # standing seams across the ridge
        for t in np.arange(-long_half, long_half, px(0.8)):
            q = np.array([centre + t * pu - short_half * pv, centre + t * pu + short_half * pv])
            polyline(lines, q, 255, 1)
    long_faces = np.zeros((h, w), np.uint8)
    fill(long_faces, [f[0] for f in faces[:2]], 1)
    sel = (lines > 0) & (long_faces > 0)
    roof[sel] *= np.float32(0.78 if material == 1 else 1.12)
