"""``ul14 models summary``: parameters and multiply-accumulates beside the paper's Table 2.

Ours ("used"): the parameters of the model as built, every one of which takes part in the
forward pass, and the multiply-accumulates (MACs, "GFLOPs" in the paper's sense) it computes.

"As counted in the paper": the same model counted as the authors' code builds and runs it,
which reproduces Table 2 (docs/models.md):

- WAMF-FPI: each branch's PCPVT-S whole, as timm builds it with its classifier (parameters),
  running all four stages (MACs: the authors' backbone computes stage 4 and its pyramid neck
  reads three levels of it), and a satellite neck with a smoothing convolution on every level,
  two of whose outputs nothing reads (their code's ``PyramidFeatures`` on both branches): 48.50 M,
  13.31 G against the paper's 48.5 M and 13.32 G;
- FPI: each branch's DeiT-S with the 1000-class head and the position embeddings of both input
  sizes (the authors' FSRA-style DeiT-S holds ``pos_embed_z`` and ``pos_embed_x`` in each
  branch): 44.48 M exactly; its MACs are ours, 14.88 G as in the paper.

Both counts are made with our own modules (the four-stage backbone and the full neck are built
for counting only). Two compute counts: "linear + conv" counts nn.Linear and nn.Conv2d modules
only, the convention of the thop counter behind Table 2; "all" counts every matrix product and
convolution torch dispatches, attention and the cross-correlation included
(torch.utils.flop_counter, FLOPs / 2).
"""
from __future__ import annotations

from typing import Any, Callable

import timm
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from .backbones import PyramidBackbone, VitBackbone
from .registry import create_model
from .xcorr import direct_only

PAPER = {"fpi": {"params_m": 44.48, "gmacs": 14.88, "rds": 57.22},
         "wamf-fpi": {"params_m": 48.5, "gmacs": 13.32, "rds": 65.33}}


def count_linear_conv_macs(model: nn.Module, *inputs: torch.Tensor) -> int:
    """Multiply-accumulates of the ``nn.Linear`` and ``nn.Conv2d`` modules in one forward pass."""
    total = 0

    def on_linear(module: nn.Linear, args: tuple, out: torch.Tensor) -> None:
        nonlocal total
        total += args[0].numel() // module.in_features * module.in_features * module.out_features

    def on_conv(module: nn.Conv2d, args: tuple, out: torch.Tensor) -> None:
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


def count_all_macs(model: nn.Module, *inputs: torch.Tensor) -> int:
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


class _Features(nn.Module):
    """A whole timm model's feature extractor (every stage, no classifier), for counting."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.forward_features(x)


def _whole_backbone(branch: nn.Module, size: int) -> nn.Module:
    """The branch's timm model whole, with its classifier, at the branch's input size."""
    name = branch.model.default_cfg["architecture"]
    kwargs = {"img_size": size} if isinstance(branch, VitBackbone) else {}  # a ViT's grid
    return timm.create_model(name, pretrained=False, **kwargs).eval()


def _full_satellite_neck(model: nn.Module) -> nn.Module | None:
    """WAMF-FPI's satellite neck as the authors' code has it: a smoothing conv on every level."""
    from .wamf import FeaturePyramid

    if not getattr(model, "pyramid", False):
        return None
    smooth = model.sat_neck.smooth[str(model.sat_neck.outputs[0])]
    return FeaturePyramid(model.sat_branch.channels, smooth.out_channels, outputs=(0, 1, 2)).eval()


def paper_style_params(model: nn.Module) -> int:
    """Parameters as the paper counts them (see the module's docstring)."""
    rest = _params(model) - sum(_params(b) for b in (model.sat_branch, model.uav_branch))
    sizes = ((model.sat_branch, model.sat_size), (model.uav_branch, model.uav_size))
    whole = [_whole_backbone(branch, size) for branch, size in sizes]
    total = sum(_params(w) for w in whole) + rest
    if isinstance(model.sat_branch, PyramidBackbone):  # WAMF-FPI
        neck = _full_satellite_neck(model)
        if neck is not None:
            total += _params(neck) - _params(model.sat_neck)
    elif isinstance(model.sat_branch, VitBackbone):  # FPI: each branch also holds the other's position embedding
        total += sum(w.pos_embed.numel() for w in whole if getattr(w, "pos_embed", None) is not None)
    return total


def paper_style_macs(model: nn.Module, uav: torch.Tensor, sat: torch.Tensor, ours: int) -> int:
    """Linear + conv MACs as the paper counts them, from ours (``ours``): WAMF-FPI's backbones
    run whole (stage 4 included) and its satellite neck smooths every level; FPI's are ours."""
    if not isinstance(model.sat_branch, PyramidBackbone):  # a ViT branch runs whole already
        return ours
    total = ours
    for branch, x in ((model.sat_branch, sat), (model.uav_branch, uav)):
        whole = _Features(_whole_backbone(branch, x.shape[-1]))
        total += count_linear_conv_macs(whole, x) - count_linear_conv_macs(branch, x)
    neck = _full_satellite_neck(model)
    if neck is not None:
        with torch.no_grad():
            feats = model.sat_branch(sat)
        total += count_linear_conv_macs(neck, feats) - count_linear_conv_macs(model.sat_neck, feats)
    return total


def summarize_model(name: str, progress: Callable[[str], None] | None = None, **options: Any) -> dict[str, Any]:
    """Sizes of a model beside Table 2; ``progress`` is told what is being counted."""
    say = progress or (lambda message: None)
    say(f"{name}: building the model")
    model = create_model(name, **options).eval()
    uav = torch.zeros(1, 3, model.uav_size, model.uav_size)
    sat = torch.zeros(1, 3, model.sat_size, model.sat_size)
    with torch.no_grad():
        out = model(uav, sat)
    used = _params(model)
    say(f"{name}: counting parameters as in the paper (whole backbones)")
    paper_params = paper_style_params(model)
    say(f"{name}: counting multiply-accumulates of linear and conv layers")
    macs = count_linear_conv_macs(model, uav, sat)
    say(f"{name}: counting them as in the paper")
    paper_macs = paper_style_macs(model, uav, sat, macs)
    say(f"{name}: counting every operation (attention and correlation included)")
    macs_all = count_all_macs(model, uav, sat)
    ref = PAPER.get(name, {})
    return {
        "model": name, "options": options, "input": {"satellite": model.sat_size, "uav": model.uav_size},
        "output_shape": list(out.shape),
        "params_m": {"used": used / 1e6, "as_counted_in_paper": paper_params / 1e6},
        "gmacs": {"linear_conv": macs / 1e9, "linear_conv_as_counted_in_paper": paper_macs / 1e9,
                  "all": macs_all / 1e9},
        "paper": ref,
        "params_vs_paper": (paper_params / 1e6 / ref["params_m"] - 1) if ref else None,
        "gmacs_vs_paper": (paper_macs / 1e9 / ref["gmacs"] - 1) if ref else None,
    }


def to_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| model | output | params M (ours) | params M (as counted in the paper) | paper params M | "
             "GMACs linear+conv (ours) | GMACs linear+conv (as counted in the paper) | paper GFLOPs | "
             "GMACs all (ours) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p, params, macs = r["paper"], r["params_m"], r["gmacs"]
        lines.append(f"| {r['model']} | {' x '.join(map(str, r['output_shape'][-2:]))} | "
                     f"{params['used']:.2f} | {params['as_counted_in_paper']:.2f} | {p.get('params_m', '-')} | "
                     f"{macs['linear_conv']:.2f} | {macs['linear_conv_as_counted_in_paper']:.2f} | "
                     f"{p.get('gmacs', '-')} | {macs['all']:.2f} |")
    return "\n".join(lines) + "\n"
