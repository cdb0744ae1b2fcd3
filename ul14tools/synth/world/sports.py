"""Sports grounds: a running track around a football pitch, tennis and basketball courts."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import COURT, COURT_EDGE, PITCH, PLAZA, TRACK, px
from .geometry import circle_poly, rect, stadium, unit_vectors
from .occupancy import OccupancyGrid
from .raster import fill, polyline
from .roads import cut_roads
from .site import Z_COURTS, Z_TRACK, NetShadow, PitchStripes, Site

LANE_WIDTH = px(1.22)


def place_running_track(site: Site) -> None:
    """One track on a large enough site, anywhere but across the main avenue; the other roads
    make way for it."""
    if site.side_m < 190:
        return
    rng = site.rng
    main_avenue = OccupancyGrid(site.size)
    for r in site.roads:
        if r.main:
            main_avenue.mark_line(r.pts, r.width + 2 * r.sidewalk + px(1.0))
    for _ in range(40):
        scale = rng.uniform(0.6, 1.0)
        r_in = px(36.5 * scale)
        half_straight = px(42.2 * scale)
        n_lanes = int(rng.integers(4, 9))
        r_out = r_in + n_lanes * LANE_WIDTH
        angle = site.angle + (math.pi / 2 if rng.random() < 0.5 else 0.0)
        centre = rng.uniform(0.12, 0.88, 2) * site.size
        if not main_avenue.free([stadium(centre, half_straight, r_out + px(3), angle)], 0.97):
            continue
        site.roads = cut_roads(site.roads, stadium(centre, half_straight, r_out + px(4), angle),
                               px(4))
        site.occupied.mark([stadium(centre, half_straight, r_out + px(5), angle)])

        def draw_track(ground, centre=centre, half_straight=half_straight, r_in=r_in,
                       r_out=r_out, angle=angle):
            fill(ground, [stadium(centre, half_straight, r_out + px(2.5), angle)], PLAZA)
            fill(ground, [stadium(centre, half_straight, r_out, angle)], TRACK)
            fill(ground, [stadium(centre, half_straight, r_in, angle)], PITCH)
        site.add_ground(Z_TRACK, draw_track)
        _paint_track(site.paint_white, centre, half_straight, r_in, r_out, n_lanes, angle)
        pitch = _paint_football_pitch(site.paint_white, centre, half_straight, r_in, angle, scale)
        site.patterns.append(PitchStripes(pitch, angle, px(rng.uniform(4.0, 6.5)),
                                          0.05 if not site.colours["turf"] else 0.035))
        return


def _paint_track(paint, centre, half_straight, r_in, r_out, n_lanes, angle) -> None:
    lw = max(1.0, px(0.06))
    for k in range(n_lanes + 1):
        polyline(paint, stadium(centre, half_straight, r_in + k * LANE_WIDTH, angle, 80), 200, lw,
                 aa=True, closed=True)
    along, across = unit_vectors(angle)
    finish = centre + half_straight * 0.3 * along
    polyline(paint, np.array([finish + r_in * across, finish + r_out * across]), 230, px(0.3))


def _paint_football_pitch(paint, centre, half_straight, r_in, angle, scale) -> np.ndarray:
    """The pitch inside the track with its markings; returns its outline."""
    along, across = unit_vectors(angle)
    half_length, half_width = half_straight + 0.6 * r_in, 0.75 * r_in
    pitch = rect(centre, half_length, half_width, angle)
    lw = max(1.0, px(0.12))
    polyline(paint, pitch, 220, lw, aa=True, closed=True)
    polyline(paint, np.array([centre - half_width * across, centre + half_width * across]), 220,
             lw, aa=True)
    polyline(paint, circle_poly(centre, px(9.15 * scale), 48), 220, lw, aa=True, closed=True)
    for s in (-1, 1):
        penalty_area = rect(centre + s * (half_length - px(8.25 * scale)) * along,
                            px(8.25 * scale), min(px(20.15 * scale), half_width * 0.7), angle)
        polyline(paint, penalty_area, 220, lw, aa=True, closed=True)
        goal_area = rect(centre + s * (half_length - px(2.75 * scale)) * along, px(2.75 * scale),
                         min(px(9.16 * scale), half_width * 0.35), angle)
        polyline(paint, goal_area, 220, lw, aa=True, closed=True)
    return pitch


@dataclass(frozen=True)
class _Court:
    centre: np.ndarray
    half_length: float
    half_width: float
    angle: float

    def outline(self, half_width_factor: float = 1.0) -> np.ndarray:
        return rect(self.centre, self.half_length, self.half_width * half_width_factor, self.angle)


def place_courts(site: Site) -> None:
    """Groups of one to three tennis or basketball courts side by side."""
    wanted = int(round(site.area_m2 / 60000.0))
    placed = 0
    for _ in range(max(wanted, 0) * 30):
        if placed >= wanted:
            break
        outcome = _try_court_group(site)
        if outcome is None:      # no free ground left
            break
        placed += outcome


def _try_court_group(site: Site) -> int | None:
    """1 when a group was placed, 0 when the drawn spot was taken, None when none is left."""
    rng = site.rng
    tennis = rng.random() < 0.6
    n_courts = int(rng.integers(1, 4))
    half_length, half_width = (px(11.9), px(5.5)) if tennis else (px(14.0), px(7.5))
    # each court with its run-off
    outer_hl = half_length + px(5.5 if tennis else 2.0)
    outer_hw = half_width + px(3.0 if tennis else 2.0)
    angle = site.angle + (math.pi / 2 if rng.random() < 0.5 else 0.0)
    _along, across = unit_vectors(angle)
    centre = site.occupied.sample(rng, min(outer_hl, outer_hw * n_courts) + px(3))
    if centre is None:
        return None
    group = rect(centre, outer_hl, outer_hw * n_courts, angle)
    if not site.occupied.free([rect(centre, outer_hl + px(3), outer_hw * n_courts + px(3), angle)],
                              0.95):
        return 0
    site.occupied.mark([rect(centre, outer_hl + px(3), outer_hw * n_courts + px(3), angle)])
    courts = []
    for k in range(n_courts):
        court = _Court(centre + ((k - (n_courts - 1) / 2) * 2 * outer_hw) * across, half_length,
                       half_width, angle)
        courts.append(court)
        lw = max(1.0, px(0.08))
        polyline(site.paint_white, court.outline(), 230, lw, aa=True, closed=True)
        if tennis:
            _paint_tennis(site.paint_white, court, lw)
            site.patterns.append(NetShadow(court.centre, half_width + px(0.9), angle))
        else:
            _paint_basketball(site.paint_white, court, lw)

    def draw_courts(ground, group=group, courts=courts, tennis=tennis):
        fill(ground, [group], COURT_EDGE if tennis else COURT)
        if tennis:
            for court in courts:
                fill(ground, [court.outline()], COURT)
    site.add_ground(Z_COURTS, draw_courts)
    if rng.random() < 0.6:
        ring = rect(centre, outer_hl + px(1.2), outer_hw * n_courts + px(1.2), angle)
        site.hedges.append(np.vstack([ring, ring[:1]]))
    return 1


def _paint_tennis(paint, court: _Court, lw) -> None:
    along, across = unit_vectors(court.angle)
    c, singles_hw = court.centre, court.half_width * 0.75
    polyline(paint, court.outline(0.75), 230, lw, aa=True, closed=True)   # singles lines
    for s in (-1, 1):   # service lines
        polyline(paint, np.array([c + s * px(6.4) * along - singles_hw * across,
                                  c + s * px(6.4) * along + singles_hw * across]), 230, lw,
                 aa=True)
    polyline(paint, np.array([c - px(6.4) * along, c + px(6.4) * along]), 230, lw, aa=True)


def _paint_basketball(paint, court: _Court, lw) -> None:
    along, across = unit_vectors(court.angle)
    c, hl, hw = court.centre, court.half_length, court.half_width
    polyline(paint, np.array([c - hw * across, c + hw * across]), 230, lw, aa=True)
    polyline(paint, circle_poly(c, px(1.8), 32), 230, lw, aa=True, closed=True)
    for s in (-1, 1):
        polyline(paint, rect(c + s * (hl - px(2.9)) * along, px(2.9), px(2.45), court.angle), 230,
                 lw, aa=True, closed=True)
        # three-point line: an arc around the basket, straight to the baseline
        basket = c + s * (hl - px(1.6)) * along
        th = np.radians(np.linspace(-78, 78, 40))[:, None]
        arc = basket + px(6.75) * (np.cos(th) * (-s * along) + np.sin(th) * across)
        arc = np.vstack([arc[:1] + (s * along) * ((arc[0] - c) @ (s * along) * -1 + hl),
                         arc,
                         arc[-1:] + (s * along) * ((arc[-1] - c) @ (s * along) * -1 + hl)])
        polyline(paint, arc, 230, lw, aa=True)
