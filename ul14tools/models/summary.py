"""``ul14 models summary``: parameters and multiply-accumulates beside the paper's Table 2.

Two parameter counts: "as in the paper" counts each branch's backbone whole, as timm builds it
with its classifier (what the paper's 48.5 M for two full PCPVT-S implies, although only three
stages run), plus the rest of the model; "used" counts the parameters of the model as built,
every one of which takes part in the forward pass.

Two compute counts, in multiply-accumulates (MACs, "GFLOPs" in the paper's sense): "linear +
conv" counts nn.Linear and nn.Conv2d modules only, the convention of the common thop counter
behind Table 2; "all" counts every matrix product and convolution torch dispatches, attention
and the cross-correlation included (torch.utils.flop_counter, FLOPs / 2).
"""
from __future__ import annotations

import timm
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from . import create_model
from .xcorr import direct_only

PAPER = {"fpi": {"params_m": 44.48, "gmacs": 14.88, "rds": 57.22},
         "wamf-fpi": {"params_m": 48.5, "gmacs": 13.32, "rds": 65.33}}


def count_linear_conv_macs(model: nn.Module, *inputs) -> int:
    total = 0

    def on_linear(module, args, out):
        nonlocal total
        total += args[0].numel() // module.in_features * module.in_features * module.out_features

    def on_conv(module, args, out):
        nonlocal total
        kh, kw = module.kernel_size
        total += out.numel() * (module.in_channels // module.groups) * kh * kw

    handles = [m.register_forward_hook(on_linear) for m in model.modules() if isinstance(m, nn.Linear)]
    handles += [m.register_forward_hook(on_conv) for m in model.modules() if isinstance(m, nn.Conv2d)]
    try:
        with torch.no_grad():
            model(*inputs)
    finally:
        for h in handles:
            h.remove()
    return total


def count_all_macs(model: nn.Module, *inputs) -> int:
    """Every product torch dispatches. Fused attention kernels are switched to timm's explicit
    q @ k^T path for the count, as the counter does not see inside some fused CPU kernels."""
    fused = [m for m in model.modules() if getattr(m, "fused_attn", False)]
    for m in fused:
        m.fused_attn = False
    counter = FlopCounterMode(display=False)
    try:
        with torch.no_grad(), direct_only(), counter:  # correlations counted as convolutions
            model(*inputs)
    finally:
        for m in fused:
            m.fused_attn = True
    return counter.get_total_flops() // 2


def _params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def paper_style_params(model: nn.Module) -> int:
    """Whole backbones (all stages, classifier) per branch, plus everything after them."""
    rest = _params(model) - sum(_params(b) for b in (model.sat_branch, model.uav_branch))
    whole = 0
    for branch, size in ((model.sat_branch, model.sat_size), (model.uav_branch, model.uav_size)):
        name = branch.model.default_cfg["architecture"]
        kwargs = {"img_size": size} if hasattr(branch.model, "patch_embed") else {}
        whole += _params(timm.create_model(name, pretrained=False, **kwargs))
    return whole + rest


def summarize_model(name: str, **options) -> dict:
    model = create_model(name, **options).eval()
    uav = torch.zeros(1, 3, model.uav_size, model.uav_size)
    sat = torch.zeros(1, 3, model.sat_size, model.sat_size)
    with torch.no_grad():
        out = model(uav, sat)
    used = _params(model)
    paper_params = paper_style_params(model)
    macs = count_linear_conv_macs(model, uav, sat)
    macs_all = count_all_macs(model, uav, sat)
    ref = PAPER.get(name, {})
    return {
        "model": name, "options": options, "input": {"satellite": model.sat_size, "uav": model.uav_size},
        "output_shape": list(out.shape),
        "params_m": {"as_in_paper": paper_params / 1e6, "used": used / 1e6},
        "gmacs": {"linear_conv": macs / 1e9, "all": macs_all / 1e9},
        "paper": ref,
        "params_vs_paper": (paper_params / 1e6 / ref["params_m"] - 1) if ref else None,
    }


def to_markdown(rows: list[dict]) -> str:
    lines = ["| model | output | params M (as in paper) | params M (used) | paper params M | "
             "GMACs linear+conv | GMACs all | paper GFLOPs |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r["paper"]
        lines.append(f"| {r['model']} | {' x '.join(map(str, r['output_shape'][-2:]))} | "
                     f"{r['params_m']['as_in_paper']:.2f} | {r['params_m']['used']:.2f} | "
                     f"{p.get('params_m', '-')} | {r['gmacs']['linear_conv']:.2f} | {r['gmacs']['all']:.2f} | "
                     f"{p.get('gmacs', '-')} |")
    return "\n".join(lines) + "\n"
