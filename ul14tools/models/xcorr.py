"""Cross-correlation of a UAV feature map over a satellite feature map, batched."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def cross_correlation(uav: torch.Tensor, sat: torch.Tensor, padding: int | None = None) -> torch.Tensor:
    """Slide each sample's UAV map (B, C, k, k) over its own satellite map (B, C, H, W).

    One grouped convolution for the whole batch (groups = B), no Python loop: the satellite maps
    become the B * C channels of one image and the UAV maps its B filters. ``padding`` defaults
    to k // 2 ("half the kernel"), giving H + 2 * (k // 2) - k + 1 rows. Returns (B, 1, H', W').
    """
    b, c, kh, kw = uav.shape
    if sat.shape[:2] != (b, c):
        raise ValueError(f"batch and channels differ: UAV {tuple(uav.shape)}, satellite {tuple(sat.shape)}")
    pad = (kh // 2, kw // 2) if padding is None else (padding, padding)
    out = F.conv2d(sat.reshape(1, b * c, *sat.shape[2:]), uav, padding=pad, groups=b)
    return out.reshape(b, 1, *out.shape[2:])
