"""Public data sets of the field, each read in its own published layout (``--layout NAME``).

Each reader returns what :func:`ul14tools.builder.sources.discover` returns for a UL14 tree (a
:class:`~ul14tools.builder.sources.Discovery` of orthophotos and UAV items, with the unusable
and skipped items named), so the plan, writer and provenance are the same for every layout.

    ul14         satellite/<year>/<place>.tif + PosInfo.txt, uav/ (the builder's own reader)
    uav-visloc   NN/drone/NN_XXXX.JPG, NN/NN.csv, NN/satelliteNN*.tif,
                 satellite_coordinates_range.csv                          (:mod:`.visloc`)
    aerialvl     @name@LTlon@LTlat@RBlon@RBlat@.tif, VPR tiles @name@LB..@RT..@.png,
                 @UTC@lon@lat@.png                                          (:mod:`.aerialvl`)
    denseuav     Dense_GPS_ALL.txt, */drone/<id>/H80.JPG, */satellite/<id>/H80.tif
                                                                          (:mod:`.denseuav`)
"""
from __future__ import annotations

from importlib import import_module
from pathlib import Path

from ..builder.options import LAYOUTS

# layout name -> module of its reader (each has ``read(src, rule, facts, opts) -> Discovery``)
READERS = {"uav-visloc": "visloc", "aerialvl": "aerialvl", "denseuav": "denseuav"}
assert set(READERS) | {"ul14"} == set(LAYOUTS)


def read_layout(name: str, src: Path, rule, facts=None, opts=None):
    """The :class:`Discovery` of ``src`` read as layout ``name`` (not ``ul14``)."""
    if name not in READERS:
        raise ValueError(f"--layout {name}: give one of {', '.join(LAYOUTS)}")
    return import_module(f".{READERS[name]}", __name__).read(Path(src), rule, facts, opts)
