"""Water: one pond with a bank and trees along its shore."""
from __future__ import annotations

import math

import numpy as np

from .common import BANK, DECIDUOUS, EVERGREEN, WATER, px
from .raster import fill
from .site import Z_POND, Site, WaterDepth


def place_pond(site: Site) -> None:
    if site.side_m < 45:
        return
    rng = site.rng
    for _ in range(40):
        radius = px(rng.uniform(8, 20)) * min(1.0, site.side_m / 150)
        centre = site.occupied.sample(rng, radius * 2.0)
        if centre is None:
            return
        shore = _pond_outline(rng, centre, radius)
        grow = (shore - centre) * (1 + px(2.0) / radius)
        claimed = centre + grow * 1.08
        if not site.occupied.free([claimed], 0.95):
            continue
        site.occupied.mark([centre + grow * 1.08])
        bank = centre + grow

        def draw_pond(ground, shore=shore, bank=bank):
            fill(ground, [bank], BANK)
            fill(ground, [shore], WATER)
        site.add_ground(Z_POND, draw_pond)
        site.patterns.append(WaterDepth(shore))
        for _k in range(int(rng.integers(3, 10))):
            j = int(rng.integers(len(bank)))
            at = centre + (bank[j] - centre) * rng.uniform(1.12, 1.35)
            site.add_tree(at, px(rng.uniform(2.5, 4.5)), rng.uniform(7, 14),
                          DECIDUOUS if rng.random() < 0.7 else EVERGREEN)
        return


def _pond_outline(rng, centre, radius) -> np.ndarray:
    """A wobbly, stretched and turned circle."""
    t = np.linspace(0, 2 * math.pi, 96, endpoint=False)
    wobble = np.ones_like(t)
    for k in range(2, 6):
        wobble += rng.uniform(0, 0.22) / (k - 1) * np.cos(k * t + rng.uniform(0, 6.3))
    stretch, turn = rng.uniform(1.0, 1.7), rng.uniform(0, math.pi)
    x, y = radius * wobble * np.cos(t) * stretch, radius * wobble * np.sin(t)
    return np.column_stack([centre[0] + x * math.cos(turn) - y * math.sin(turn),
                            centre[1] + x * math.sin(turn) + y * math.cos(turn)])
