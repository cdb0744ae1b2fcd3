"""Training and inference inputs: UAV and satellite tensors, the augmentations, and the train
samples of a split. The datasets built on them are in ``models.dataset``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..errors import LayoutError
from ..crop import centre_square
from ..layout import has_labels, read_test_split, read_train_split
from . import UAV_INPUTS

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def load_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"{path}: cannot decode image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def to_tensor(rgb: np.ndarray, size: int) -> torch.Tensor:
    """Resize (area) to size x size, normalise with the ImageNet statistics, CHW float32."""
    if rgb.shape[:2] != (size, size):
        rgb = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
    x = (rgb.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def rotate_about_centre(img: np.ndarray, degrees: float) -> np.ndarray:
    """The image turned counter-clockwise about its centre, same size, edges reflected (the
    UAV stays at the centre, so its label does not move)."""
    h, w = img.shape[:2]
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, 1.0)
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)


def uav_tensor(path: Path, size: int, rotate_deg: float = 0.0, uav_input: str = "square") -> torch.Tensor:
    """The UAV photo at the model's input size (turned first, if asked): with ``uav_input``
    "square" its centre square (the paper's text), with "squash" the whole frame resized to a
    square, a 4:3 frame squeezed sideways (the authors' loaders). On a photo stored square, as
    our builder stores it, both give the same tensor."""
    if uav_input not in UAV_INPUTS:
        raise ValueError(f"unknown UAV input {uav_input!r}; choose from {', '.join(UAV_INPUTS)}")
    img = load_rgb(path)
    if rotate_deg:
        img = rotate_about_centre(img, rotate_deg)
    return to_tensor(centre_square(img) if uav_input == "square" else img, size)


def dihedral(uav: torch.Tensor, sat: torch.Tensor, label: tuple[int, int], turns: int,
             transpose: bool) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
    """One of the 8 symmetries of the square applied to both images alike (the scene stays the
    same, the UAV's heading and the map's north change) and the label moved with them: first an
    optional transpose, then ``turns`` quarter turns counter-clockwise.

    Labels are positions measured from the image's top-left edge (the cells of a heatmap sit
    at 0 .. n, ``xcorr.cell_position``), so a quarter turn takes column c to row n - c (not
    n - 1 - c, which would follow the pixel whose top-left corner it is); n itself is kept
    inside the image as n - 1, as the crop's labels are."""
    n = sat.shape[-1]
    r, c = label
    if transpose:
        uav, sat, (r, c) = uav.transpose(-1, -2), sat.transpose(-1, -2), (c, r)
    for _ in range(turns % 4):  # torch.rot90: new[i, j] = old[j, n - 1 - i]
        uav, sat, (r, c) = torch.rot90(uav, 1, (-2, -1)), torch.rot90(sat, 1, (-2, -1)), (n - c, r)
    return uav.contiguous(), sat.contiguous(), (min(r, n - 1), min(c, n - 1))


@dataclass(frozen=True)
class TrainSample:
    uav: Path
    windows: tuple[Path, ...]
    labels: tuple[tuple[float, float], ...]  # UAV position in each window, pixels


def train_samples(split_dir: str | Path) -> list[TrainSample]:
    """Our builder's train split (labels.json per window) or the released one (UAV at the centre)."""
    split_dir = Path(split_dir)
    if has_labels(split_dir):
        split = read_test_split(split_dir)
        return [TrainSample(q.uav_path, tuple(v.path for v in q.views),
                            tuple((v.label_row, v.label_col) for v in q.views)) for q in split.queries]
    out = []
    for pair in read_train_split(split_dir):
        labels = []
        for path in pair.satellite_paths:
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise LayoutError([f"{path}: cannot decode image"])
            labels.append((img.shape[0] / 2, img.shape[1] / 2))
        out.append(TrainSample(pair.uav_path, pair.satellite_paths, tuple(labels)))
    return out
