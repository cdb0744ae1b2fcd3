"""``ul14 predict --checkpoint``: batched inference writing the harness's submission format.

Heatmap -> sigmoid -> resized (bilinear) to the stored satellite image -> argmax: the integer
(row, col) of the authors' evaluation, written as ``query,satellite,row,col``.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from .. import atomic
from ..layout import read_test_split
from .data import load_rgb, to_tensor, uav_tensor


@torch.no_grad()
def predict_with_model(model, data, out, device="cpu", batch_size: int = 12, heatmaps: str | Path | None = None,
                       show_progress: bool = True) -> Path:
    split = read_test_split(data)
    model.eval()
    lines = ["query,satellite,row,col"]
    if heatmaps is not None:
        Path(heatmaps).mkdir(parents=True, exist_ok=True)
    for q in tqdm(split.queries, desc="predict", unit="query", disable=not show_progress):
        uav = uav_tensor(q.uav_path, model.uav_size).to(device)
        views = list(q.views)
        for i in range(0, len(views), batch_size):
            chunk = views[i:i + batch_size]
            sats = torch.stack([to_tensor(load_rgb(v.path), model.sat_size) for v in chunk]).to(device)
            logits = model(uav.expand(len(chunk), -1, -1, -1), sats).float()
            for v, heat in zip(chunk, torch.sigmoid(logits)):
                full = F.interpolate(heat[None], size=(v.height, v.width), mode="bilinear", align_corners=False)[0, 0]
                idx = int(torch.argmax(full))
                row, col = divmod(idx, v.width)
                lines.append(f"{q.name},{v.name},{row},{col}")
                if heatmaps is not None:
                    img = (full.cpu().numpy() * 255).clip(0, 255).astype(np.uint8)
                    ok, buf = cv2.imencode(".png", cv2.applyColorMap(img, cv2.COLORMAP_JET))
                    atomic.write_bytes(Path(heatmaps) / f"{q.name}_{Path(v.name).stem}.png", buf.tobytes())
    atomic.write_text(out, "\n".join(lines) + "\n")
    return Path(out)
