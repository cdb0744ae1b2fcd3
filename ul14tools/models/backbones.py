"""Backbones from timm, one per branch, returning feature maps (B, C, H, W).

No weights are ever downloaded: ``pretrained`` names a local checkpoint file (a timm/PyTorch
state dict, optionally under "state_dict" or "model"), loaded with position embeddings resampled
to the input size.
"""
from __future__ import annotations

from pathlib import Path

import timm
import torch
from torch import nn

from .checkpoints import safe_load


def load_local_weights(model: nn.Module, path: str | Path) -> None:
    """Load a local state dict into ``model``; refuse one that matches none of its weights."""
    path = Path(path)
    state = safe_load(path, what="pretrained weights")
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a state dict of tensors (it holds a {type(state).__name__})")
    state = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    own = model.state_dict()
    if "pos_embed" in state and "pos_embed" in own and state["pos_embed"].shape != own["pos_embed"].shape:
        from timm.layers import resample_abs_pos_embed

        grid = getattr(model, "patch_embed").grid_size
        state["pos_embed"] = resample_abs_pos_embed(
            state["pos_embed"], new_size=list(grid), num_prefix_tokens=getattr(model, "num_prefix_tokens", 1))
    usable = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not usable:
        raise ValueError(f"{path}: none of its {len(state)} tensors fit {type(model).__name__}")
    missing = [k for k in own if k not in usable]
    if missing:  # a checkpoint of another variant would leave layers at random values
        raise ValueError(f"{path}: {len(missing)} of the {len(own)} tensors of {type(model).__name__} "
                         f"are missing or of another shape (first: {', '.join(missing[:3])}); "
                         "is it a checkpoint of this backbone?")
    model.load_state_dict(usable, strict=False)


def pyramid_indices(feature_info, stages: int) -> tuple[int, ...]:
    """Indices of the ``stages`` feature levels at strides 4, 8, 16, ...: the first three stages
    of PCPVT-S; for a CNN whose first level is the stride-2 stem, the stages after it."""
    by_reduction = {f["reduction"]: i for i, f in enumerate(feature_info)}
    wanted = [4 * 2 ** k for k in range(stages)]
    missing = [r for r in wanted if r not in by_reduction]
    if missing:
        have = ", ".join(str(f["reduction"]) for f in feature_info)
        raise ValueError(f"backbone has no feature level at stride {missing[0]} (it has {have})")
    return tuple(by_reduction[r] for r in wanted)


class PyramidBackbone(nn.Module):
    """The stages of a pyramid backbone (default PCPVT-S, its first three) that give maps at
    1/4, 1/8, 1/16 ... of the input; any timm model with ``forward_intermediates``."""

    def __init__(self, name: str = "twins_pcpvt_small", stages: int = 3, pretrained: str | None = None):
        super().__init__()
        self.model = timm.create_model(name, pretrained=False, num_classes=0)
        if pretrained:
            load_local_weights(self.model, pretrained)
        self.indices = pyramid_indices(self.model.feature_info, stages)
        self.model.prune_intermediate_layers(indices=self.indices, prune_head=True)
        self.channels = [self.model.feature_info[i]["num_chs"] for i in self.indices]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.model.forward_intermediates(x, indices=self.indices, intermediates_only=True)


class VitBackbone(nn.Module):
    """A plain ViT (default DeiT-S) at a fixed input size; its patch tokens as one map."""

    def __init__(self, name: str = "deit_small_patch16_224", img_size: int = 400, pretrained: str | None = None):
        super().__init__()
        self.model = timm.create_model(name, pretrained=False, num_classes=0, img_size=img_size)
        if pretrained:
            load_local_weights(self.model, pretrained)
        self.channels = [self.model.num_features]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        tokens = self.model.forward_features(x)[:, self.model.num_prefix_tokens:]
        h, w = self.model.patch_embed.grid_size
        return [tokens.transpose(1, 2).reshape(x.shape[0], -1, h, w)]
