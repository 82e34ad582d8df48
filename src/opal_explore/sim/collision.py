"""Collision check of executed motion against the ground truth (must stay at zero)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from opal_explore.world.scene import Scene


class CollisionChecker:
    """The drone is a sphere of ``body_radius_m``: a position collides when it lies in a voxel
    within that radius (centre to centre) of a ground-truth occupied voxel. Out-of-box positions
    collide too (the drone must stay in the exploration box)."""

    def __init__(self, scene: Scene, body_radius_m: float) -> None:
        self.grid = scene.grid
        r = int(np.floor(body_radius_m / scene.grid.resolution + 1e-9))
        occ = scene.occupied.astype(bool)
        if r > 0:
            o = np.arange(-r, r + 1)
            ball = (o[:, None, None] ** 2 + o[None, :, None] ** 2 + o[None, None, :] ** 2) <= r * r
            occ = ndimage.binary_dilation(occ, structure=ball)
        self._hit = occ.ravel()

    def colliding(self, points: np.ndarray) -> np.ndarray:
        """Bool per point (N, 3)."""
        idx = self.grid.index_of(points)
        inside = self.grid.in_range(idx)
        out = ~inside
        flat = self.grid.flat(np.where(inside[:, None], idx, 0))
        return out | (inside & self._hit[flat])

    def segment_points(self, pos: np.ndarray) -> np.ndarray:
        """Points along a polyline (N, 3) no farther apart than half a voxel."""
        if len(pos) < 2:
            return pos
        step = 0.5 * self.grid.resolution
        seg = np.diff(pos, axis=0)
        n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(np.int64))
        which = np.repeat(np.arange(len(seg)), n)  # segment of each point
        k = np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n) + 1  # 1..n within it
        f = (k / n[which])[:, None]
        return np.vstack([pos[:1], pos[which] + f * seg[which]])
