"""Reference models (extra ``models``): FPI and WAMF-FPI, their losses, and a name registry.

    model = create_model("wamf-fpi", pretrained="pcpvt_small.pth")
    heatmap = model(uav_batch, satellite_batch)   # logits, (B, 1, H, W)
"""
from __future__ import annotations

MODELS = ("fpi", "wamf-fpi")
#: training augmentations (``ul14 train --augment``; models.data); none in the paper
AUGMENTATIONS = ("uav-rotation", "dihedral")
#: how the UAV photo becomes the model's square input (``--uav-input``; models.data):
#: its centre square (the paper's text) or the whole frame resized (the authors' loaders)
UAV_INPUTS = ("square", "squash")
#: the backbone of each model unless ``backbone`` names another (the paper's)
DEFAULT_BACKBONES = {"fpi": "deit_small_patch16_224", "wamf-fpi": "twins_pcpvt_small"}
#: stochastic depth of the authors' code for the paper's backbones: PCPVT-S 0.2
#: (Dmmm1997/FPI models/Backbone/pcpvt.py, pcpvt_small), DeiT-S 0.1 (Dmmm1997/FPI
#: models/FSRA/backbones/vit_pytorch.py, deit_small_patch16_224_FSRA); 0 for any other backbone
AUTHORS_DROP_PATH = {"twins_pcpvt_small": 0.2, "deit_small_patch16_224": 0.1}
#: the cross-correlation's output scale: FPI's code uses 0.001 (Dmmm1997/FPI
#: models/Head/groupfusion.py), the WAMF module's 0.01 (cjhing/OS-FPI models/model_neck_query.py,
#: class WAMF, with models/head.py SiamFC_HEAD(out_scale=0.01)); see docs/models.md
XCORR_SCALE = {"fpi": 0.001, "wamf-fpi": 0.01}


def default_drop_path(backbone: str | None) -> float:
    """The authors' drop-path rate for a backbone: 0.2 for PCPVT-S, 0.1 for DeiT-S, else 0."""
    return AUTHORS_DROP_PATH.get(backbone or "", 0.0)


def create_model(name: str, **options):
    """A model by name; ``options`` are the model class's keyword arguments (plain data)."""
    if name == "fpi":
        from .fpi import FPI

        return FPI(**options)
    if name == "wamf-fpi":
        from .wamf import WAMFFPI

        return WAMFFPI(**options)
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODELS)}")
