"""``ul14 predict --checkpoint``: batched inference writing the harness's submission format.

Each heatmap is decoded our way (``--decode ours``, the default: the argmax cell of the map
before any upsampling, mapped to the input position that cell stands for), the authors' way
(``--decode authors``: sigmoid, their Hanning filter, bilinear resize to the input, integer
argmax; ``models.decode``) or both, into two files (``--decode both``: ``OUT`` ours and
``OUT-stem-authors.suffix`` the authors'). Positions go to the stored image's pixels and are
written as ``query,satellite,row,col`` in the UL14 pixel-index convention.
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
from .decode import authors_filter_r, decode_authors, decode_ours, decoders_for, trained_map

HEADER = "query,satellite,row,col"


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


def decoded_outputs(out, decode: str = "ours") -> dict[str, Path]:
    """The file each decoding writes: ``out`` for one; for "both", ``out`` holds ours and
    ``<out stem>-authors<suffix>`` beside it the authors'."""
    out = Path(out)
    names = decoders_for(decode)
    if len(names) == 1:
        return {names[0]: out}
    return {"ours": out, "authors": out.with_name(f"{out.stem}-authors{out.suffix}")}


def check_prediction_outputs(outs, heatmaps, inputs, overwrite: bool) -> None:
    """The output guard for the predictions file(s) and an optional heatmap folder."""
    outputs = [Output(Path(o)) for o in ([outs] if isinstance(outs, (str, Path)) else outs)]
    if heatmaps is not None:
        outputs.append(Output(Path(heatmaps), "--heatmaps", folder=True))
    check_outputs(outputs, inputs=inputs, overwrite=overwrite)


def predict_checkpoint(checkpoint, data, out, heatmaps: str | Path | None = None, overwrite: bool = False,
                       show_progress: bool = True, decode: str = "ours") -> Path:
    """``ul14 predict --checkpoint``: the checkpoint's model over a test split on the GPU if there
    is one, else on the CPU; writes the predictions CSV(s) of ``decode`` (see
    :func:`decoded_outputs`; and heatmap PNGs) and returns the path of ``out``. The outputs are
    checked before anything is loaded."""
    from .allocator import keep_freed_memory
    from .checkpoints import load_model

    check_prediction_outputs(decoded_outputs(out, decode).values(), heatmaps, [checkpoint, data], overwrite)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        keep_freed_memory()  # a whole process of inference: reuse freed activations
    model, cfg = load_model(checkpoint, device=device)
    return predict_with_model(model, data, out, device=device, heatmaps=heatmaps, show_progress=show_progress,
                              overwrite=overwrite, decode=decode, cfg=cfg)


def _heatmap_png(heat: torch.Tensor, height: int, width: int) -> bytes:
    full = F.interpolate(heat[None], size=(height, width), mode="bilinear", align_corners=False)[0, 0]
    img = (full.cpu().numpy() * 255).clip(0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", cv2.applyColorMap(img, cv2.COLORMAP_JET))
    return buf.tobytes()


@torch.no_grad()
def predict_with_model(model, data, out, device="cpu", batch_size: int = 12, heatmaps: str | Path | None = None,
                       show_progress: bool = True, overwrite: bool = False, decode: str = "ours",
                       cfg=None) -> Path:
    """Predict every view of a test split into the CSV ``out`` (for ``decode="both"`` also the
    authors' file beside it, :func:`decoded_outputs`); an existing output is replaced only with
    ``overwrite``. ``cfg``, the run's TrainConfig, gives the UAV input and the Center-R of the
    authors' filter (None: the defaults, centre square and the model's Center-R)."""
    outs = decoded_outputs(out, decode)
    check_prediction_outputs(outs.values(), heatmaps, [data], overwrite)
    split = read_test_split(data)
    model.eval()
    uav_input = cfg.uav_input if cfg is not None else "square"
    center_r = cfg.center_r if cfg is not None else None
    lines = {name: [HEADER] for name in outs}
    if heatmaps is not None:
        Path(heatmaps).mkdir(parents=True, exist_ok=True)
    s = model.sat_size
    for q in tqdm(split.queries, desc="predict", unit="query", disable=not show_progress):
        uav = uav_tensor(q.uav_path, model.uav_size, uav_input=uav_input).to(device)
        views = list(q.views)
        for i in range(0, len(views), batch_size):
            chunk = views[i:i + batch_size]
            sats = torch.stack([to_tensor(load_rgb(v.path), s) for v in chunk]).to(device)
            logits = coarse_logits(model, uav.expand(len(chunk), -1, -1, -1), sats)
            trained = trained_map(model, logits) if "authors" in outs else None
            for k, v in enumerate(chunk):
                for name in outs:
                    if name == "ours":
                        r, c = decode_ours(logits[k, 0], s)
                    else:
                        r, c = decode_authors(trained[k, 0], authors_filter_r(model, center_r, trained.shape[-1]), s)
                    row, col = min(r * v.height / s, v.height - 1), min(c * v.width / s, v.width - 1)
                    lines[name].append(f"{q.name},{v.name},{row:.2f},{col:.2f}")
                if heatmaps is not None:
                    atomic.write_bytes(Path(heatmaps) / f"{q.name}_{Path(v.name).stem}.png",
                                       _heatmap_png(torch.sigmoid(logits[k]), v.height, v.width))
    for name, path in outs.items():
        atomic.write_text(path, "\n".join(lines[name]) + "\n")
    return Path(out)
