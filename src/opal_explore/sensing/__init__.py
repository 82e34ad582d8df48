"""Cameras: pinhole model, depth and RGB frames rendered from the Scene by voxel raycasting."""

from opal_explore.sensing.camera import CameraModel
from opal_explore.sensing.raycast import render_depth, render_hits, render_into_map, render_rgb

__all__ = ["CameraModel", "render_depth", "render_hits", "render_into_map", "render_rgb"]
