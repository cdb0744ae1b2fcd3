"""Shapes as arrays of (x=col, y=row) pixel coordinates: rectangles, stadiums, circles, lines."""
from __future__ import annotations

import math

import numpy as np


def unit_vectors(angle: float) -> tuple[np.ndarray, np.ndarray]:
    """The unit vector along `angle` and the one a quarter turn from it."""
    return (np.array([math.cos(angle), math.sin(angle)]),
            np.array([-math.sin(angle), math.cos(angle)]))


def rect(centre, half_length: float, half_width: float, angle: float) -> np.ndarray:
    """Corners of a rectangle: half_length along `angle`, half_width across it."""
    along, across = unit_vectors(angle)
    centre = np.asarray(centre, np.float64)
    return np.array([centre - half_length * along - half_width * across,
                     centre + half_length * along - half_width * across,
                     centre + half_length * along + half_width * across,
                     centre - half_length * along + half_width * across])


def stadium(centre, half_straight: float, radius: float, angle: float, n: int = 40) -> np.ndarray:
    """Outline of a running-track shape: two straights joined by half circles."""
    along, across = unit_vectors(angle)
    centre = np.asarray(centre, np.float64)
    t = np.linspace(-math.pi / 2, math.pi / 2, n)[:, None]
    right = centre + half_straight * along + radius * (np.cos(t) * along + np.sin(t) * across)
    left = centre - half_straight * along - radius * (np.cos(t) * along + np.sin(t) * across)
    return np.vstack([right, left])


def circle_poly(centre, radius, n: int = 12) -> np.ndarray:
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])


def lerp(a, b, t):
    return np.asarray(a, np.float64) * (1 - t) + np.asarray(b, np.float64) * t


def resample(pts: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every `step` px along a polyline and their arc length."""
    pts = np.asarray(pts, np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return pts[:1], np.zeros(1)
    t = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])]), t


def dashes(pts, dash: float, gap: float, phase: float = 0.0) -> list[np.ndarray]:
    """The dashes of a dashed line along a polyline, as short polylines."""
    q, s = resample(pts, 1.0)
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
