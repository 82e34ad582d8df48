"""Cameras: depth and RGB frames rendered from the Scene by voxel raycasting (the pinhole model
they share with the map is ``opal_explore.camera``). The simulator's fused sensor, which also
integrates each frame into the map, is ``opal_explore.sim.sensor.render_into_map``."""

from opal_explore.sensing.raycast import render_depth, render_hits, render_rgb

__all__ = ["render_depth", "render_hits", "render_rgb"]
