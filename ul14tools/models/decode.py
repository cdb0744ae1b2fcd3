"""From a heatmap to a position: our decoding and the authors'.

- ``ours``: the argmax cell of the correlation map before any upsampling (WAMF-FPI's fused
  101 x 101, FPI's 26 x 26), mapped to the input position the cell stands for
  (``xcorr.cell_position``: cell i of n + 1 cells is input pixel i * size / n).
- ``authors``: what the authors' newest evaluation does with the map their model returns
  (Dmmm1997/DRL test_meter.py; cjhing/OS-FPI tool/model_test_server.py does the same with
  its training Center-R): sigmoid; when the filter size (``filterR``, in their configs the
  Center-R of the loss at the map's resolution) is above 1, ``cv2.filter2D`` with the
  normalised Hanning window of that side (``create_hanning_mask``: the outer product of
  ``numpy.hanning(R + 2)`` without its zero border, which is our loss's window), borders
  reflected (OpenCV's default); ``cv2.resize`` (bilinear) to the satellite input size; the
  integer argmax pixel. The map is the one the loss saw: WAMF-FPI's upsampled 400 x 400,
  FPI's 26 x 26.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch

from . import DECODE_CHOICES, DECODERS
from .losses import hanning_window, scaled_center_r
from .xcorr import cell_position


def decoders_for(decode: str) -> tuple[str, ...]:
    if decode == "both":
        return DECODERS
    if decode not in DECODERS:
        raise ValueError(f"unknown decoding {decode!r}; choose from {', '.join(DECODE_CHOICES)}")
    return (decode,)


def decode_ours(logits: torch.Tensor, sat_size: int) -> tuple[float, float]:
    """(row, col) in the satellite input's pixels of the argmax cell of a coarse map (H x W);
    on a map of the input's own size the cell is the pixel."""
    cells = logits.shape[-1]
    i, j = divmod(int(torch.argmax(logits)), cells)
    if cells == sat_size:
        return float(i), float(j)
    return cell_position(i, cells, sat_size), cell_position(j, cells, sat_size)


def authors_filter(heat: np.ndarray, filter_r: int) -> np.ndarray:
    """The authors' Hanning smoothing of a probability map (2-D float32); none for R <= 1."""
    if filter_r <= 1:
        return heat
    return cv2.filter2D(heat, -1, hanning_window(filter_r), borderType=cv2.BORDER_REFLECT_101)


def decode_authors(logits: torch.Tensor, filter_r: int, sat_size: int) -> tuple[int, int]:
    """(row, col), integers in the satellite input's pixels, of a map as the model was trained
    on it (H x W logits), decoded as the authors' test script does."""
    heat = torch.sigmoid(logits.float()).cpu().numpy().astype(np.float32)
    heat = cv2.resize(authors_filter(heat, filter_r), (sat_size, sat_size))  # bilinear, as theirs
    return divmod(int(np.argmax(heat)), sat_size)


def trained_map(model: torch.nn.Module, coarse: torch.Tensor) -> torch.Tensor:
    """The map the loss saw, from the coarse one (B, 1, h, w): the model's own ``trained_map``
    (WAMF-FPI's forward upsamples by nearest neighbour to the input size unless built with
    ``upsample=False``; FPI's map is itself)."""
    return model.trained_map(coarse)


def authors_filter_r(model: torch.nn.Module, center_r: int | None, map_size: int) -> int:
    """The filter side of the authors' decoding: the run's Center-R (``center_r`` at 400 px, or
    the model's: 33, FPI 1) scaled to the map, as the loss used it."""
    return scaled_center_r(center_r if center_r is not None else model.center_r, map_size)
