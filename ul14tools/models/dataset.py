"""Torch datasets of UL14-layout splits, with the transforms our models use, for anyone who
trains or tests a model of their own (docs/models.md, "Datasets"):

    from torch.utils.data import DataLoader
    from ul14tools.models.dataset import UL14TestDataset, UL14TrainDataset

    train = UL14TrainDataset("UL14/train", sat_size=400, uav_size=128, seed=0)
    for epoch in range(24):
        train.set_epoch(epoch)                    # a new random view of every window per epoch
        for batch in DataLoader(train, batch_size=16, shuffle=True):
            batch.uav, batch.satellite, batch.label   # (B, 3, 128, 128), (B, 3, 400, 400), (B, 2)

    for batch in DataLoader(UL14TestDataset("UL14/test"), batch_size=12):
        batch.label, batch.stored_label, batch.query, batch.view

Images: RGB, resized (area) to a square input, normalised with the ImageNet mean and standard
deviation, float32 (C, H, W). Labels: the UAV's (row, col) in the UL14 pixel-index convention
(pixel (0, 0) is the top-left one; a label names the pixel the UAV lies in).

The train views are the builder's own: a map size drawn in [512, 1000) (scaled to the window),
a centre drawn within the cover rate by ``crop.draw_view_box`` and the crop cut by
``crop.crop_with_mean_padding``, so training sees exactly the kind of view the test set holds.
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..crop import crop_with_mean_padding, draw_view_box, label_in_box
from ..errors import LayoutError
from ..layout import SatelliteView, TestSplit, read_test_split
from . import AUGMENTATIONS, UAV_INPUTS
from .data import dihedral, load_rgb, to_tensor, train_samples, uav_tensor


class TrainItem(NamedTuple):
    """One training sample (a tuple: ``uav, satellite, label = item`` works too)."""

    uav: torch.Tensor  #: (3, uav_size, uav_size) float32
    satellite: torch.Tensor  #: (3, sat_size, sat_size) float32, a random view of a window
    label: torch.Tensor  #: (2,) int64: the UAV's pixel (row, col) in ``satellite``, 0 .. sat_size - 1


class ViewItem(NamedTuple):
    """One view of a test split: its tensors, where the UAV is, and which view it is."""

    uav: torch.Tensor  #: (3, uav_size, uav_size) float32
    satellite: torch.Tensor  #: (3, sat_size, sat_size) float32, the stored view resized
    label: torch.Tensor  #: (2,) float32: the UAV's (row, col) in ``satellite``'s pixels
    stored_label: torch.Tensor  #: (2,) float64: the same in the stored image's pixels (labels.json)
    stored_size: torch.Tensor  #: (2,) int64: the stored image's (height, width)
    query: str  #: the query folder's name
    view: str  #: the satellite image's file name


class UL14TrainDataset(torch.utils.data.Dataset):
    """Random views of the train windows of a train split (our builder's, with labels.json per
    window, or the released one, with the UAV at each window's centre); deterministic for
    (seed, epoch, index): call :meth:`set_epoch` before each epoch.

    ``augment`` (none by default, as in the paper) may name "uav-rotation" (the UAV photo turned
    by a random angle about its centre, a new heading for the same position) and "dihedral"
    (both images flipped / turned by quarter turns together, the label moved with them).
    ``uav_input``: the UAV photo's centre square ("square", the paper's text) or the whole
    frame resized ("squash", the authors' loaders).
    """

    def __init__(self, split_dir: str | Path, sat_size: int = 400, uav_size: int = 128, cover_rate: float = 0.9,
                 map_size_range: tuple[int, int] = (512, 1000), window_reference: int = 1280, seed: int = 0,
                 augment: tuple[str, ...] = (), uav_input: str = "square"):
        unknown = [a for a in augment if a not in AUGMENTATIONS]
        if unknown:
            raise ValueError(f"unknown augmentation {unknown[0]!r}; choose from {', '.join(AUGMENTATIONS)}")
        if uav_input not in UAV_INPUTS:
            raise ValueError(f"unknown UAV input {uav_input!r}; choose from {', '.join(UAV_INPUTS)}")
        self.augment, self.uav_input = tuple(augment), uav_input
        self.samples = train_samples(split_dir)
        if not self.samples:
            raise LayoutError([f"{split_dir}: no training pairs"])
        self.sat_size, self.uav_size, self.cover_rate = sat_size, uav_size, cover_rate
        self.map_size_range, self.window_reference, self.seed = map_size_range, window_reference, seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> TrainItem:
        s = self.samples[i]
        rng = np.random.default_rng([self.seed, self.epoch, i])
        k = int(rng.integers(len(s.windows)))
        window = load_rgb(s.windows[k])
        scale = window.shape[0] / self.window_reference  # map sizes are given for 1280 windows
        lo, hi = self.map_size_range
        size = max(8, int(rng.uniform(lo, hi) * scale))
        row, col = s.labels[k]
        box = draw_view_box(rng, row, col, size, self.cover_rate)
        crop = crop_with_mean_padding(window, box.top, box.left, size, size)
        # rounded, as the builder rounds its labels (the same function)
        label = (label_in_box(row, box.top, size, self.sat_size),
                 label_in_box(col, box.left, size, self.sat_size))
        # drawn after the crop, so that the crops stay those of a run without augmentation
        angle = float(rng.uniform(0.0, 360.0)) if "uav-rotation" in self.augment else 0.0
        uav, sat = uav_tensor(s.uav, self.uav_size, angle, self.uav_input), to_tensor(crop, self.sat_size)
        if "dihedral" in self.augment:
            uav, sat, label = dihedral(uav, sat, label, int(rng.integers(4)), bool(rng.integers(2)))
        return TrainItem(uav, sat, torch.tensor(label))


class UL14TestDataset(torch.utils.data.Dataset):
    """Every view of a test (or val) split, in the split's order (queries in natural order,
    each query's views as listed), as ``ul14 predict --checkpoint`` feeds them to a model.

    A prediction (r, c) in the satellite input's pixels goes to the stored image's pixels as
    ``r * height / sat_size`` (and ``c * width / sat_size``), which ``ul14 score`` reads."""

    def __init__(self, split: str | Path | TestSplit, sat_size: int = 400, uav_size: int = 128,
                 uav_input: str = "square"):
        if uav_input not in UAV_INPUTS:
            raise ValueError(f"unknown UAV input {uav_input!r}; choose from {', '.join(UAV_INPUTS)}")
        self.split = split if isinstance(split, TestSplit) else read_test_split(split)
        self.sat_size, self.uav_size, self.uav_input = sat_size, uav_size, uav_input
        self.views: list[tuple[str, Path, SatelliteView]] = [
            (q.name, q.uav_path, v) for q in self.split.queries for v in q.views]

    def __len__(self) -> int:
        return len(self.views)

    def __getitem__(self, i: int) -> ViewItem:
        query, uav_path, view = self.views[i]
        stored = torch.tensor([view.label_row, view.label_col], dtype=torch.float64)
        size = torch.tensor([view.height, view.width], dtype=torch.int64)
        label = (stored * self.sat_size / size).to(torch.float32)
        return ViewItem(uav_tensor(uav_path, self.uav_size, uav_input=self.uav_input),
                        to_tensor(load_rgb(view.path), self.sat_size), label, stored, size, query, view.name)
