"""Reference models (extra ``models``): FPI and WAMF-FPI, their losses, and a name registry.

    model = create_model("wamf-fpi", pretrained="pcpvt_small.pth")
    heatmap = model(uav_batch, satellite_batch)   # logits, (B, 1, H, W)
"""
from __future__ import annotations

MODELS = ("fpi", "wamf-fpi")
#: training augmentations (``ul14 train --augment``; models.data); none in the paper
AUGMENTATIONS = ("uav-rotation", "dihedral")


def create_model(name: str, **options):
    """A model by name; ``options`` are the model class's keyword arguments (plain data)."""
    if name == "fpi":
        from .fpi import FPI

        return FPI(**options)
    if name == "wamf-fpi":
        from .wamf import WAMFFPI

        return WAMFFPI(**options)
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODELS)}")
