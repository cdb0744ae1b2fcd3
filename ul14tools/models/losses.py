"""Balance loss and Hanning loss of WAMF-FPI: weighted binary cross-entropy over the heatmap.

Positives are a Center-R x Center-R square around the label pixel. Hanning loss weighs them by a
normalised 2-D Hanning window, balance loss uniformly; either way the positive weights sum to
1, the negatives share NG (the "negative weight"), and all weights are divided by NG + 1 so that
they sum to 1.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F


REFERENCE_SIZE = 400  # Center-R is given for a 400 x 400 heatmap, as in the paper


def scaled_center_r(center_r: int, map_size: int) -> int:
    """Center-R given for a 400-pixel map, scaled to a map of ``map_size`` cells, to the nearest
    odd side (so that the square centres on the label cell; an even value goes up): 33 -> 33 at
    400, 13 at 160, 9 at 101, 3 at 26; Table 3's 16 -> 5 at 101, 1 at 26."""
    return math.floor(center_r * map_size / REFERENCE_SIZE / 2) * 2 + 1


def hanning_window(center_r: int) -> np.ndarray:
    """Center-R x Center-R window: the outer product of numpy.hanning(R + 2) without its zero
    border, normalised to sum 1 (the construction of the authors' code)."""
    w = np.outer(np.hanning(center_r + 2), np.hanning(center_r + 2))[1:-1, 1:-1]
    return w / w.sum()


def _square(size: int, centre: int, r: int) -> tuple[int, int, int, int]:
    """[a, b) of the image and [wa, wb) of the window for a window of side r centred at centre."""
    start = centre - r // 2
    a, b = max(start, 0), min(start + r, size)
    return a, b, a - start, b - start


def loss_weights(height: int, width: int, row: int, col: int, center_r: int = 33, negative_weight: float = 15.0,
                 hanning: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(target, weight) maps for a label pixel. Where the square leaves the map, the part inside
    is renormalised so that positive weights still sum to 1."""
    if not (0 <= row < height and 0 <= col < width):
        raise ValueError(f"label ({row}, {col}) is outside the {height} x {width} map")
    target = np.zeros((height, width), np.float32)
    weight = np.zeros((height, width), np.float64)
    r0, r1, wr0, wr1 = _square(height, row, center_r)
    c0, c1, wc0, wc1 = _square(width, col, center_r)
    target[r0:r1, c0:c1] = 1.0
    window = hanning_window(center_r)[wr0:wr1, wc0:wc1] if hanning else np.ones((r1 - r0, c1 - c0))
    weight[r0:r1, c0:c1] = window / window.sum()
    n_neg = height * width - (r1 - r0) * (c1 - c0)
    if n_neg:
        weight[target == 0] = negative_weight / n_neg
    weight /= negative_weight + 1.0
    return target, weight.astype(np.float32)


def batch_targets(height: int, width: int, rows: Sequence[int], cols: Sequence[int], center_r: int,
                  negative_weight: float, hanning: bool,
                  device: str | torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets and weights (B, 1, H, W) of a batch of labels (:func:`loss_weights` each)."""
    maps = [loss_weights(height, width, int(r), int(c), center_r, negative_weight, hanning)
            for r, c in zip(rows, cols)]
    target = torch.from_numpy(np.stack([t for t, _ in maps]))[:, None]
    weight = torch.from_numpy(np.stack([w for _, w in maps]))[:, None]
    return target.to(device), weight.to(device)


def weighted_bce(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Sum of weight x BCE-with-logits per sample, averaged over the batch."""
    per_pixel = F.binary_cross_entropy_with_logits(logits.float(), target, reduction="none")
    return (per_pixel * weight).flatten(1).sum(1).mean()
