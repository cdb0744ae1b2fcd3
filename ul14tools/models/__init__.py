"""Reference models (extra ``models``): FPI and WAMF-FPI, their losses, and a model registry.

    model = create_model("wamf-fpi", pretrained="pcpvt_small.pth")
    heatmap = model(uav_batch, satellite_batch)   # logits, (B, 1, H, W)

Importing this package imports no torch (the command line reads its names and choices).
"""
from __future__ import annotations

from .registry import create_model, is_model, list_models, model_info, register_model  # noqa: F401

#: training augmentations (``ul14 train --augment``; models.dataset); none in the paper
AUGMENTATIONS = ("uav-rotation", "dihedral")
#: how the UAV photo becomes the model's square input (``--uav-input``; models.data):
#: its centre square (the paper's text) or the whole frame resized (the authors' loaders)
UAV_INPUTS = ("square", "squash")
#: heatmap -> position (``ul14 predict --decode``; models.decode): our argmax cell, the
#: authors' filtered and resized map, or both (two files)
DECODERS = ("ours", "authors")
DECODE_CHOICES = DECODERS + ("both",)
DEFAULT_DECODE = "ours"
#: ``--pretrained timm``: the backbone's ImageNet weights fetched by timm itself (online only)
PRETRAINED_FROM_TIMM = "timm"
#: stochastic depth of the authors' code for the paper's backbones: PCPVT-S 0.2
#: (Dmmm1997/FPI models/Backbone/pcpvt.py, pcpvt_small), DeiT-S 0.1 (Dmmm1997/FPI
#: models/FSRA/backbones/vit_pytorch.py, deit_small_patch16_224_FSRA); 0 for any other backbone
AUTHORS_DROP_PATH = {"twins_pcpvt_small": 0.2, "deit_small_patch16_224": 0.1}

# The two reference models, by name (the name a checkpoint's config stores). The correlation
# scales: FPI's code uses 0.001 (Dmmm1997/FPI models/Head/groupfusion.py), the WAMF module's 0.01
# (cjhing/OS-FPI models/model_neck_query.py, class WAMF, with models/head.py
# SiamFC_HEAD(out_scale=0.01)); see docs/models.md.
# Center-R: WAMF-FPI's loss 33 at 400 px (the paper), FPI's a single positive.
register_model("fpi", "ul14tools.models.fpi:FPI", default_backbone="deit_small_patch16_224",
               xcorr_scale=0.001, center_r=1, weight_markers=("*.cls_token",),
               description="FPI: two DeiT-S, one cross-correlation of their last maps")
#: the paper's pair, baseline first: what the demo trains and the latency benchmark compares
REFERENCE_MODELS = ("fpi", "wamf-fpi")
register_model("wamf-fpi", "ul14tools.models.wamf:WAMFFPI", default_backbone="twins_pcpvt_small",
               xcorr_scale=0.01, center_r=33, weight_markers=("sat_neck.*", "fusion_logits*"),
               description="WAMF-FPI: PCPVT-S pyramids, weight-adaptive multi-feature fusion")


def default_drop_path(backbone: str | None) -> float:
    """The authors' drop-path rate for a backbone: 0.2 for PCPVT-S, 0.1 for DeiT-S, else 0."""
    return AUTHORS_DROP_PATH.get(backbone or "", 0.0)
