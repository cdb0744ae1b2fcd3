"""FPI: two DeiT-S (no weight sharing) and one cross-correlation of their last maps.

A 400 x 400 satellite image gives 25 x 25 tokens, a 128 x 128 UAV image 8 x 8; correlating with
padding 8 // 2 = 4 gives a 26 x 26 heatmap (the size the WAMF-FPI paper's Table 3 lists for its
no-pyramid variant), scaled by 0.001 as in the authors' FPI code. Drop path 0.1 by default,
as the authors' DeiT-S.
"""
from __future__ import annotations

import torch
from torch import nn

from . import default_drop_path, model_info
from .backbones import VitBackbone
from .xcorr import cross_correlation

_REGISTERED = model_info("fpi")  # the defaults live in the registry (ul14tools/models/__init__.py)


class FPI(nn.Module):
    """``pretrained``: a local weights file of the backbone, ``"timm"`` (timm's ImageNet weights,
    fetched online by timm) or None (random weights)."""

    def __init__(self, backbone: str = _REGISTERED.default_backbone, sat_size: int = 400, uav_size: int = 128,
                 pretrained: str | None = None, xcorr_scale: float = _REGISTERED.xcorr_scale,
                 drop_path: float | None = None):
        super().__init__()
        drop_path = default_drop_path(backbone) if drop_path is None else drop_path
        self.sat_branch = VitBackbone(backbone, sat_size, pretrained, drop_path)
        self.uav_branch = VitBackbone(backbone, uav_size, pretrained, drop_path)
        self.sat_size, self.uav_size, self.xcorr_scale = sat_size, uav_size, xcorr_scale
        self.center_r = _REGISTERED.center_r  # FPI's single positive

    def forward(self, uav: torch.Tensor, sat: torch.Tensor) -> torch.Tensor:
        s = self.sat_branch(sat)[-1]
        u = self.uav_branch(uav)[-1]
        return cross_correlation(u, s, scale=self.xcorr_scale)

    def coarse_logits(self, uav: torch.Tensor, sat: torch.Tensor) -> torch.Tensor:
        """The heatmap logits before any upsampling: FPI's map is its only one (26 x 26)."""
        return self(uav, sat)

    def trained_map(self, coarse: torch.Tensor) -> torch.Tensor:
        """The map the loss saw, from :meth:`coarse_logits`: the same map."""
        return coarse

    def backbone_parameters(self) -> list[nn.Parameter]:
        return list(self.sat_branch.parameters()) + list(self.uav_branch.parameters())
