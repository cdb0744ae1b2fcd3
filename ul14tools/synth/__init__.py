"""Synthetic UL14-style imagery as arrays: a campus orthophoto per imagery year and UAV photos over it."""
from .camera import UavShot, draw_shots, render_uav_view
from .world import METRES_PER_PX, WorldSpec, render_world

__all__ = ["METRES_PER_PX", "UavShot", "WorldSpec", "draw_shots", "render_uav_view",
           "render_world"]
