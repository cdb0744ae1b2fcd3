"""Predictors that need no training and no pixels: the floors every method must beat."""
from __future__ import annotations

import numpy as np

from .scoring.truth import GroundTruth


def center(truth: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    """The centre of every satellite image, (H - 1) / 2 and (W - 1) / 2."""
    return (truth.height - 1) / 2, (truth.width - 1) / 2


def uniform_random(truth: GroundTruth, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A pixel drawn uniformly from each image, reproducibly for a seed."""
    rng = np.random.default_rng(seed)
    rows = np.floor(rng.random(len(truth)) * truth.height)
    cols = np.floor(rng.random(len(truth)) * truth.width)
    return rows, cols


def oracle(truth: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    """The labels themselves: a check that the harness and the ground truth agree."""
    return truth.label_row.copy(), truth.label_col.copy()


PREDICTORS = {"center": center, "random": uniform_random, "oracle": oracle}
