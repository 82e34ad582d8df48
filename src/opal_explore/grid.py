"""Voxel grid geometry shared by the scene, the map and every planner.

The grid covers the exploration box exactly: voxel (0, 0, 0) has its min corner at the box's
min corner. Arrays over the grid are C-ordered with shape (nx, ny, nz); a flat index is
``(i * ny + j) * nz + k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSpec:
    origin: tuple[float, float, float]  # world xyz of the min corner of voxel (0, 0, 0), m
    resolution: float  # voxel edge, m
    shape: tuple[int, int, int]  # (nx, ny, nz)

    @classmethod
    def from_bounds(cls, bounds_min, bounds_max, resolution: float) -> GridSpec:
        bmin = np.asarray(bounds_min, dtype=float)
        bmax = np.asarray(bounds_max, dtype=float)
        ext = (bmax - bmin) / resolution
        shape = tuple(max(1, int(math.ceil(e - 1e-6))) for e in ext)
        return cls(tuple(float(v) for v in bmin), float(resolution), shape)  # type: ignore[arg-type]

    @property
    def origin_array(self) -> np.ndarray:
        return np.asarray(self.origin, dtype=np.float64)

    @property
    def size(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def upper(self) -> np.ndarray:
        """World xyz of the max corner of the last voxel."""
        return self.origin_array + np.asarray(self.shape) * self.resolution

    def index_of(self, points) -> np.ndarray:
        """Voxel indices (N, 3) int64 of world points (N, 3); may be out of range."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return np.floor((p - self.origin_array) / self.resolution).astype(np.int64)

    def center_of(self, idx) -> np.ndarray:
        """World xyz (N, 3) of voxel centres."""
        i = np.atleast_2d(np.asarray(idx, dtype=np.float64))
        return self.origin_array + (i + 0.5) * self.resolution

    def in_range(self, idx) -> np.ndarray:
        i = np.atleast_2d(np.asarray(idx))
        return np.all((i >= 0) & (i < np.asarray(self.shape)), axis=1)

    def flat(self, idx) -> np.ndarray:
        i = np.atleast_2d(np.asarray(idx, dtype=np.int64))
        _, ny, nz = self.shape
        return (i[:, 0] * ny + i[:, 1]) * nz + i[:, 2]

    def unflat(self, flat) -> np.ndarray:
        f = np.asarray(flat, dtype=np.int64)
        return np.stack(np.unravel_index(f, self.shape), axis=-1).astype(np.int64)

    def shaped(self, state) -> np.ndarray:
        """A per-voxel array (flat or grid-shaped) as ``shape``; OpalInputError when its size is
        not the grid's (a map of another grid)."""
        from opal_explore.errors import OpalInputError

        s = np.asarray(state)
        if s.size != self.size:
            raise OpalInputError(f"map state has {s.size} voxels, grid {self.shape} has {self.size}")
        return s.reshape(self.shape)


def block_view(a: np.ndarray, c: int, fill=0, dtype=None) -> np.ndarray:
    """``a`` (3D) as blocks of ``c`` voxels a side: padded with ``fill`` up to whole blocks and
    viewed as ``(nx, c, ny, c, nz, c)`` with ``nx = ceil(shape[0] / c)`` (and so on), so that
    block ``(i, j, k)`` is ``[i, :, j, :, k, :]`` and a reduction over axes ``(1, 3, 5)`` gives
    one value a block. ``dtype`` defaults to ``a``'s."""
    c = int(c)
    nx, ny, nz = (int(math.ceil(s / c)) for s in a.shape)
    pad = np.full((nx * c, ny * c, nz * c), fill, dtype=a.dtype if dtype is None else dtype)
    pad[: a.shape[0], : a.shape[1], : a.shape[2]] = a
    return pad.reshape(nx, c, ny, c, nz, c)


# the 13 offsets of the 26-neighbourhood after (0, 0, 0) in lexicographic order: with their
# negatives they are all 26, so that a loop over them meets each pair of neighbours once
HALF_NEIGHBOURS: tuple[tuple[int, int, int], ...] = tuple(
    (a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) > (0, 0, 0))
