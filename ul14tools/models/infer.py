"""``ul14 predict --checkpoint``: batched inference writing the harness's submission format.

The position is the argmax cell of the correlation map before any upsampling, mapped to the
input position that cell stands for (``xcorr.cell_position``: cell i of n + 1 cells is input
pixel i * size / n) and then to the stored image's pixels. (The authors resize the heatmap to
the image and take its argmax pixel, which shifts FPI's answer by up to half a cell and
WAMF-FPI's nearest-upsampled one by up to 4 px at the far edge.) Written as
``query,satellite,row,col`` in the UL14 pixel-index convention.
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
from ..outputs import Output, check_outputs
from .data import load_rgb, to_tensor, uav_tensor
from .xcorr import cell_position


def for_inference(model, device="cpu"):
    """Eval mode and, on the CPU, convolution weights in channels-last layout: oneDNN runs
    PCPVT-S's strided convolutions (patch embeddings, attention sub-sampling; kernel = stride)
    several times faster in that layout than in NCHW, which takes WAMF-FPI's latency below FPI's
    (benchmarks/bench_models.py). Same arithmetic, another memory order."""
    model.eval()
    if torch.device(device).type == "cpu":
        model.to(memory_format=torch.channels_last)
    return model


def coarse_logits(model, uav, sats):
    """Heatmap logits before any upsampling to the input size."""
    if hasattr(model, "fusion_weights"):  # WAMF-FPI: its fused correlation map
        return model(uav, sats, upsample=False).float()
    return model(uav, sats).float()


def check_prediction_outputs(out, heatmaps, inputs, overwrite: bool) -> None:
    """The output guard for a predictions file and an optional heatmap folder."""
    outputs = [Output(Path(out))]
    if heatmaps is not None:
        outputs.append(Output(Path(heatmaps), "--heatmaps", folder=True))
    check_outputs(outputs, inputs=inputs, overwrite=overwrite)


def predict_checkpoint(checkpoint, data, out, heatmaps: str | Path | None = None, overwrite: bool = False,
                       show_progress: bool = True) -> Path:
    """``ul14 predict --checkpoint``: the checkpoint's model over a test split on the GPU if there
    is one, else on the CPU; writes the predictions CSV (and heatmap PNGs) and returns its path.
    The outputs are checked before anything is loaded."""
    from .allocator import keep_freed_memory
    from .checkpoints import load_model

    check_prediction_outputs(out, heatmaps, [checkpoint, data], overwrite)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        keep_freed_memory()  # a whole process of inference: reuse freed activations
    model, _ = load_model(checkpoint, device=device)
    return predict_with_model(model, data, out, device=device, heatmaps=heatmaps, show_progress=show_progress,
                              overwrite=overwrite)


@torch.no_grad()
def predict_with_model(model, data, out, device="cpu", batch_size: int = 12, heatmaps: str | Path | None = None,
                       show_progress: bool = True, overwrite: bool = False) -> Path:
    """Predict every view of a test split into the CSV ``out``; an existing ``out`` is replaced
    only with ``overwrite``."""
    check_prediction_outputs(out, heatmaps, [data], overwrite)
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
            logits = coarse_logits(model, uav.expand(len(chunk), -1, -1, -1), sats)
            cells = logits.shape[-1]
            for v, heat in zip(chunk, torch.sigmoid(logits)):
                i, j = divmod(int(torch.argmax(heat)), cells)
                if cells == model.sat_size:  # a map at the input's own size: pixel = cell
                    r, c = float(i), float(j)
                else:
                    r, c = cell_position(i, cells, model.sat_size), cell_position(j, cells, model.sat_size)
                row = min(r * v.height / model.sat_size, v.height - 1)
                col = min(c * v.width / model.sat_size, v.width - 1)
                lines.append(f"{q.name},{v.name},{row:.2f},{col:.2f}")
                if heatmaps is not None:
                    full = F.interpolate(heat[None], size=(v.height, v.width), mode="bilinear",
                                         align_corners=False)[0, 0]
                    img = (full.cpu().numpy() * 255).clip(0, 255).astype(np.uint8)
                    ok, buf = cv2.imencode(".png", cv2.applyColorMap(img, cv2.COLORMAP_JET))
                    atomic.write_bytes(Path(heatmaps) / f"{q.name}_{Path(v.name).stem}.png", buf.tobytes())
    atomic.write_text(out, "\n".join(lines) + "\n")
    return Path(out)
