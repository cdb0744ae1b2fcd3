"""Predictors that look at no pixels: the floors every method must beat."""
from __future__ import annotations

import hashlib

import numpy as np

from ..scoring.truth import GroundTruth


def center_of(height: int, width: int) -> tuple[float, float]:
    """The image centre in the pixel-index convention: (H / 2, W / 2)."""
    return height / 2, width / 2


def random_in(height: int, width: int, seed: int, query: str, view: str) -> tuple[float, float]:
    """A position drawn uniformly over the image, reproducible per (seed, query, view)."""
    digest = hashlib.sha256(f"random:{seed}:{query}:{view}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    return float(rng.uniform(0, height - 0.5)), float(rng.uniform(0, width - 0.5))


def center(truth: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    return truth.height / 2, truth.width / 2


def uniform_random(truth: GroundTruth, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    pairs = [random_in(int(h), int(w), seed, q, v)
             for (q, v), h, w in zip(truth.keys, truth.height, truth.width)]
    rows, cols = zip(*pairs) if pairs else ((), ())
    return np.array(rows), np.array(cols)


def oracle(truth: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    """The labels themselves: a check that the harness and the ground truth agree."""
    return truth.label_row.copy(), truth.label_col.copy()


PREDICTORS = {"center": center, "random": uniform_random, "oracle": oracle}
