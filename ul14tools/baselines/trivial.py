"""Predictors that look at no pixels: the floors every method must beat."""
from __future__ import annotations

import hashlib

import numpy as np


def center_of(height: int, width: int) -> tuple[float, float]:
    """The image centre in the pixel-index convention: (H / 2, W / 2)."""
    return height / 2, width / 2


def random_in(height: int, width: int, seed: int, query: str, view: str) -> tuple[float, float]:
    """A position drawn uniformly over the image, reproducible per (seed, query, view)."""
    digest = hashlib.sha256(f"random:{seed}:{query}:{view}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    return float(rng.uniform(0, height - 0.5)), float(rng.uniform(0, width - 0.5))
