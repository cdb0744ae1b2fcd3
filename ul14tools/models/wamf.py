"""WAMF-FPI: pyramid backbones, a top-down feature pyramid, weight-adaptive multi-feature fusion.

Per branch: the first three stages of PCPVT-S (maps at 1/4, 1/8, 1/16), 1 x 1 lateral convs to
64 channels, top-down pathway (upsample + add) and a 3 x 3 smoothing conv per level. The
satellite's finest map S (1/4: 100 x 100 for 400 px) is correlated with the UAV's maps U1
(1/16, 8 x 8), U2 (1/8, 16 x 16) and U3 (1/4, 32 x 32), padding half the kernel, giving A1..A3
of 101 x 101; they are fused with learnable weights normalised to sum 1 and upsampled (nearest,
the paper's "adjacent point" interpolation) to the satellite size before the loss.

Ablations (the paper's Tables 3-6): ``pyramid=False`` correlates the last stages only (26 x 26);
``branches`` picks a subset of A1..A3; ``fusion="equal"`` fixes equal weights; ``upsample=False``
keeps the 101 x 101 map; the loss choice lives in the trainer (``hanning``).

The correlations are scaled by ``xcorr_scale``, 0.01 by default as in the WAMF module of the
authors' code (cjhing/OS-FPI models/model_neck_query.py); PCPVT-S uses drop path 0.2.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from . import default_drop_path, model_info
from .backbones import PyramidBackbone
from .xcorr import cross_correlation

_REGISTERED = model_info("wamf-fpi")  # the defaults live in the registry (ul14tools/models/__init__.py)

BRANCHES = ("A1", "A2", "A3")
_UAV_LEVEL = {"A1": 2, "A2": 1, "A3": 0}  # U1 = 1/16 (coarsest), U2 = 1/8, U3 = 1/4 (finest)


class FeaturePyramid(nn.Module):
    """Lateral 1 x 1 convs, top-down sum, and a 3 x 3 smoothing conv for each level in
    ``outputs`` only: a level nobody reads gets no conv, so every parameter takes part in the
    loss (DistributedDataParallel relies on that, and the parameter count stays honest)."""

    def __init__(self, in_channels: list[int], out_channels: int = 64, outputs: tuple[int, ...] = (0, 1, 2)):
        super().__init__()
        self.outputs = tuple(sorted(outputs))
        self.first = self.outputs[0]  # levels finer than every output are never needed
        self.lateral = nn.ModuleDict({str(i): nn.Conv2d(c, out_channels, 1)
                                      for i, c in enumerate(in_channels) if i >= self.first})
        self.smooth = nn.ModuleDict({str(i): nn.Conv2d(out_channels, out_channels, 3, padding=1)
                                     for i in self.outputs})

    def forward(self, feats: list[torch.Tensor]) -> dict[int, torch.Tensor]:
        """Finest level first, as the backbone gives them; returns {level: map} for ``outputs``."""
        top = len(feats) - 1
        merged = {top: self.lateral[str(top)](feats[top])}
        for i in range(top - 1, self.first - 1, -1):
            lat = self.lateral[str(i)](feats[i])
            merged[i] = lat + F.interpolate(merged[i + 1], size=lat.shape[-2:], mode="nearest")
        return {i: self.smooth[str(i)](merged[i]) for i in self.outputs}


class WAMFFPI(nn.Module):
    """``pretrained``: a local weights file of the backbone, ``"timm"`` (timm's ImageNet weights,
    fetched online by timm) or None (random weights)."""

    def __init__(self, backbone: str = _REGISTERED.default_backbone, sat_size: int = 400, uav_size: int = 128,
                 pretrained: str | None = None, channels: int = 64, pyramid: bool = True,
                 branches: tuple[str, ...] = BRANCHES, fusion: str = "learned", upsample: bool = True,
                 xcorr_scale: float = _REGISTERED.xcorr_scale, drop_path: float | None = None):
        super().__init__()
        if not set(branches) <= set(BRANCHES) or not branches:
            raise ValueError(f"branches must be a subset of {BRANCHES}, got {branches}")
        if fusion not in ("learned", "equal"):
            raise ValueError("fusion must be 'learned' or 'equal'")
        drop_path = default_drop_path(backbone) if drop_path is None else drop_path
        self.sat_branch = PyramidBackbone(backbone, 3, pretrained, drop_path)
        self.uav_branch = PyramidBackbone(backbone, 3, pretrained, drop_path)
        self.pyramid = pyramid
        chans = self.sat_branch.channels
        if pyramid:
            self.branches = tuple(b for b in BRANCHES if b in branches)
            self.sat_neck = FeaturePyramid(chans, channels, outputs=(0,))  # only S, the finest
            self.uav_neck = FeaturePyramid(chans, channels, outputs=tuple(sorted(_UAV_LEVEL[b] for b in self.branches)))
        else:
            self.branches = ("A1",)  # last stage with last stage: one map
        self.fusion = fusion
        self.fusion_logits = nn.Parameter(torch.zeros(len(self.branches))) if fusion == "learned" else None
        self.sat_size, self.uav_size, self.upsample, self.xcorr_scale = sat_size, uav_size, upsample, xcorr_scale
        self.center_r = _REGISTERED.center_r  # the paper's 33 at 400 px

    def fusion_weights(self) -> torch.Tensor:
        """Weights of A_i, positive and summing to 1 (softmax of learnable logits)."""
        if self.fusion_logits is None:
            return torch.full((len(self.branches),), 1.0 / len(self.branches))
        return torch.softmax(self.fusion_logits, dim=0)

    def correlation_maps(self, uav: torch.Tensor, sat: torch.Tensor) -> list[torch.Tensor]:
        s_feats, u_feats = self.sat_branch(sat), self.uav_branch(uav)
        if not self.pyramid:
            return [cross_correlation(u_feats[-1], s_feats[-1], scale=self.xcorr_scale)]
        s = self.sat_neck(s_feats)[0]  # finest satellite level (S3 in the paper)
        u = self.uav_neck(u_feats)
        return [cross_correlation(u[_UAV_LEVEL[b]], s, scale=self.xcorr_scale) for b in self.branches]

    def forward(self, uav: torch.Tensor, sat: torch.Tensor, upsample: bool | None = None) -> torch.Tensor:
        """Heatmap logits; ``upsample=False`` returns the fused correlation map (101 x 101)
        whatever the model's setting, which inference uses to find the position."""
        maps = self.correlation_maps(uav, sat)
        w = self.fusion_weights().to(maps[0].device, maps[0].dtype)
        fused = sum(wi * m for wi, m in zip(w, maps))
        if self.upsample if upsample is None else upsample:
            fused = F.interpolate(fused, size=sat.shape[-2:], mode="nearest")
        return fused

    def coarse_logits(self, uav: torch.Tensor, sat: torch.Tensor) -> torch.Tensor:
        """The fused correlation map before any upsampling (101 x 101), which inference decodes."""
        return self(uav, sat, upsample=False)

    def trained_map(self, coarse: torch.Tensor) -> torch.Tensor:
        """The map the loss saw, from :meth:`coarse_logits`: upsampled by nearest neighbour to the
        input size, as ``forward`` does (unless built with ``upsample=False``)."""
        if self.upsample and coarse.shape[-1] != self.sat_size:
            return F.interpolate(coarse, size=(self.sat_size, self.sat_size), mode="nearest")
        return coarse

    def backbone_parameters(self) -> list[nn.Parameter]:
        return list(self.sat_branch.parameters()) + list(self.uav_branch.parameters())
