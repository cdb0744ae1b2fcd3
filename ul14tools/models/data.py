"""Training and inference inputs: UAV and satellite tensors, with the training-time random crop.

The random crop is the builder's own: a map size drawn in [512, 1000) (scaled to the window),
a centre drawn within the cover rate by ``crop.draw_view_box`` and the crop cut by
``crop.crop_with_mean_padding``, so training sees exactly the kind of view the test set holds.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..crop import crop_with_mean_padding, draw_view_box
from ..errors import LayoutError
from ..layout import LABELS_FILE, read_test_split, read_train_split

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


def uav_tensor(path: Path, size: int) -> torch.Tensor:
    """The centre square of the UAV photo at the model's input size."""
    img = load_rgb(path)
    h, w = img.shape[:2]
    s = min(h, w)
    return to_tensor(img[(h - s) // 2:(h - s) // 2 + s, (w - s) // 2:(w - s) // 2 + s], size)


@dataclass(frozen=True)
class TrainSample:
    uav: Path
    windows: tuple[Path, ...]
    labels: tuple[tuple[float, float], ...]  # UAV position in each window, pixels


def train_samples(split_dir: Path) -> list[TrainSample]:
    """Our builder's train split (labels.json per window) or the released one (UAV at the centre)."""
    split_dir = Path(split_dir)
    dirs = [d for d in split_dir.iterdir() if d.is_dir() and not d.name.startswith(".")] if split_dir.is_dir() else []
    if any((d / LABELS_FILE).is_file() for d in dirs):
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


class TrainDataset(torch.utils.data.Dataset):
    """Random views of the train windows; deterministic for (seed, epoch, index)."""

    def __init__(self, split_dir, sat_size: int = 400, uav_size: int = 128, cover_rate: float = 0.9,
                 map_size_range: tuple[int, int] = (512, 1000), window_reference: int = 1280, seed: int = 0):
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

    def __getitem__(self, i: int):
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
        f = self.sat_size / size
        # rounded, as the builder rounds its labels
        label = tuple(int(min(max(round((v - start) * f), 0), self.sat_size - 1))
                      for v, start in ((row, box.top), (col, box.left)))
        return uav_tensor(s.uav, self.uav_size), to_tensor(crop, self.sat_size), torch.tensor(label)
