"""Synthetic UL14-style imagery as arrays: campus orthophotos per imagery year, UAV photos."""
from .camera import UavShot, draw_shots, render_uav_view
from .world import METRES_PER_PX, WorldSpec, render_world

__all__ = ["METRES_PER_PX", "UavShot", "WorldSpec", "draw_shots", "render_uav_view",
           "render_world"]
