"""Buildings: footprints with wings or halls, roofs and rooftop equipment, paved surrounds,
foundation shrubs, and the few that are built, demolished or repainted between the years."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import DIRT, FLAT_ROOFS, PITCHED_ROOFS, PLAZA, SHRUB, px
from .geometry import lerp, rect, unit_vectors
from .raster import fill
from .site import Z_PLAZAS, Building, Site


@dataclass(frozen=True)
class _Plan:
    """A building drawn before it is fitted onto free ground."""
    centre: np.ndarray
    angle: float
    half_length: float
    half_width: float
    wings: int             # 0, 1 or 2 wings at the ends, across the main block
    hall: bool             # one wide block instead
    wing_reach: float      # how far a wing sticks out
    wing_half_width: float
    wing_side: int
    wing_ends: tuple
    plaza: float           # width of the paved surround (0: none)
    grow: float            # clearance to keep from anything else


def place_buildings(site: Site) -> None:
    wanted = int(site.area_m2 / 4500.0) + 1
    for _ in range(wanted * 12 + 40):
        if len(site.buildings) >= wanted:
            break
        plan = _draw_plan(site)
        if plan is None:        # no free ground left
            break
        parts = _fit(site, plan)
        if parts is None:
            continue
        site.occupied.mark([rect(c, hl + px(1.5), hw + px(1.5), a) for c, hl, hw, a in parts])
        if plan.plaza > 0:
            site.occupied.mark([rect(c, hl + plan.plaza, hw + plan.plaza, a)
                                for c, hl, hw, a in parts])
            site.plazas.append([rect(c, hl + plan.plaza, hw + plan.plaza, a)
                                for c, hl, hw, a in parts])
        site.buildings.append(_dress(site.rng, parts))
        _plant_foundation_shrubs(site, parts[0])
    plazas = site.plazas

    def draw_plazas(ground):
        for polys in plazas:
            fill(ground, polys, PLAZA)
    site.add_ground(Z_PLAZAS, draw_plazas)
    _change_between_years(site)


def _draw_plan(site: Site) -> _Plan | None:
    rng = site.rng
    angle = site.angle + (math.pi / 2 if rng.random() < 0.5 else 0.0)
    if rng.random() < 0.12:
        angle = rng.uniform(0, math.pi)   # a few buildings ignore the grid
    half_length = px(rng.uniform(10, 40))
    half_width = px(rng.uniform(6.5, 14))
    if half_width > half_length:
        half_length, half_width = half_width, half_length
    clearance = px(rng.uniform(3.5, 7.0))
    centre = site.occupied.sample(rng, half_width + clearance)
    if centre is None:
        return None
    shape = rng.random()
    wings = 2 if shape < 0.12 else (1 if shape < 0.45 else 0)
    hall = 0.45 <= shape < 0.55
    wing_reach = px(rng.uniform(8, 26))
    wing_half_width = px(rng.uniform(5.5, 10))
    wing_side = 1 if rng.random() < 0.5 else -1
    wing_ends = (-1, 1) if wings == 2 else (1 if rng.random() < 0.5 else -1,)
    plaza = px(rng.uniform(3.0, 7.0)) if rng.random() < 0.45 else 0.0
    return _Plan(centre, angle, half_length, half_width, wings, hall, wing_reach, wing_half_width,
                 wing_side, wing_ends, plaza, max(clearance, plaza + px(1.5)))


def _fit(site: Site, plan: _Plan) -> list | None:
    """The parts of the planned building, shortened and turned a quarter as far as needed to
    fit on free ground, or None."""
    for shrink in (1.0, 0.8, 0.62, 0.48):
        half_length = max(plan.half_length * shrink, plan.half_width)
        for angle in (plan.angle, plan.angle + math.pi / 2):
            parts = _parts(plan, half_length, angle)
            polys = [rect(c, hl + plan.grow, hw + plan.grow, a) for c, hl, hw, a in parts]
            if site.occupied.free(polys, 0.6):
                return parts
    return None


def _parts(plan: _Plan, half_length: float, angle: float) -> list:
    along, across = unit_vectors(angle)
    hw = plan.half_width
    parts = [(plan.centre, half_length, hw, angle)]
    if plan.hall:
        parts = [(plan.centre, half_length * 1.1, max(hw * 1.6, px(14)), angle)]
    elif plan.wings and half_length > px(14):
        wing_hw = min(plan.wing_half_width, half_length * 0.45)
        for end in plan.wing_ends:
            wing_centre = plan.centre + end * (half_length - wing_hw) * along \
                + plan.wing_side * (plan.wing_reach / 2) * across
            parts.append((wing_centre, hw + plan.wing_reach / 2, wing_hw, angle + math.pi / 2))
    return parts


def _dress(rng: np.random.Generator, parts: list) -> Building:
    """Roof shape, colour, material, height and rooftop equipment."""
    roll = rng.random()
    small = max(p[1] * p[2] for p in parts) < px(14) * px(9)
    roof = "flat" if roll < (0.45 if small else 0.7) else ("gable" if roll < 0.88 else "hip")
    if roof == "flat":
        colour = FLAT_ROOFS[int(rng.integers(len(FLAT_ROOFS)))].copy()
        material = 0
    else:
        colour = PITCHED_ROOFS[int(rng.integers(len(PITCHED_ROOFS)))].copy()
        material = 1 if rng.random() < 0.6 else 2
    colour *= rng.uniform(0.9, 1.1, 3).astype(np.float32) * rng.uniform(0.9, 1.1)
    building = Building(parts=parts, height=float(rng.uniform(7, 22) if roof == "flat"
                                                  else rng.uniform(5, 12)),
                        roof=roof, colour=colour, material=material)
    if roof == "flat":
        for part in parts:
            _add_rooftop_units(rng, building, part)
            _add_solar_panels(rng, building, part)
    return building


def _add_rooftop_units(rng, building: Building, part) -> None:
    c, hl, hw, angle = part
    for _k in range(int(rng.integers(0, 6))):
        uh, uw = px(rng.uniform(0.8, 3.0)), px(rng.uniform(0.6, 2.0))
        if uh >= hl * 0.6 or uw >= hw * 0.6:
            continue
        along, across = unit_vectors(angle)
        at = c + rng.uniform(-1, 1) * (hl - uh - px(1)) * along \
            + rng.uniform(-1, 1) * (hw - uw - px(1)) * across
        colour = lerp(building.colour, [205, 205, 205] if rng.random() < 0.6 else [70, 70, 72],
                      0.6).astype(np.float32)
        building.units.append((at, uh, uw, angle, rng.uniform(0.8, 2.2), colour))


def _add_solar_panels(rng, building: Building, part) -> None:
    c, hl, hw, angle = part
    if rng.random() < 0.2 and hl > px(10):
        along, across = unit_vectors(angle)
        n_rows = int(rng.integers(2, 6))
        for k in range(n_rows):
            off = (k - (n_rows - 1) / 2) * px(2.6)
            if abs(off) + px(1.1) > hw - px(1.5):
                continue
            building.panels.append((c + off * across, hl * rng.uniform(0.4, 0.75), px(1.0), angle))


def _plant_foundation_shrubs(site: Site, part) -> None:
    rng = site.rng
    if rng.random() < 0.5:
        c, hl, hw, angle = part
        along, across = unit_vectors(angle)
        s = 1 if rng.random() < 0.5 else -1
        for _k in range(int(rng.integers(3, 9))):
            at = c + rng.uniform(-0.9, 0.9) * hl * along \
                + s * (hw + px(rng.uniform(1.6, 2.6))) * across
            site.add_tree(at, px(rng.uniform(0.7, 1.4)), rng.uniform(1.0, 2.0), SHRUB)


def _change_between_years(site: Site) -> None:
    """Some buildings new or gone from a later year on (cleared ground or not); one repainted."""
    rng, buildings, n_years = site.rng, site.buildings, site.n_years
    if len(buildings) < 2:
        return
    n_changed = max(1, int(round(len(buildings) * rng.uniform(0.08, 0.16))))
    for i in rng.choice(len(buildings), size=min(n_changed, len(buildings) - 1), replace=False):
        b = buildings[int(i)]
        b.exists = ("new" if rng.random() < 0.6 else "gone",
                    int(rng.integers(1, max(n_years, 2))))
        b.absent_fill = DIRT if rng.random() < (0.7 if b.exists[0] == "new" else 0.45) \
            else -1
    if rng.random() < 0.7:
        b = buildings[int(rng.integers(len(buildings)))]
        palette = FLAT_ROOFS if b.roof == "flat" else PITCHED_ROOFS
        b.repaint = (int(rng.integers(1, max(n_years, 2))),
                     palette[int(rng.integers(len(palette)))].copy())
