"""The ground truth of a mission: occupied voxels, optional colours, the exploration box, starts.

A strategy never reads a Scene (the oracle excepted, by name): it sees only the robot's belief.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from opal_explore.grid import GridSpec


@dataclass
class Scene:
    name: str
    grid: GridSpec  # covers the exploration box exactly
    occupied: np.ndarray  # bool, grid.shape: ground-truth occupancy
    colors: np.ndarray | None = None  # uint8 (nx, ny, nz, 3) per-voxel colour, or None
    starts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (K, 3) world xyz
    source: str = ""  # file path or "builtin:NAME"
    # derived ground-truth arrays (observable set, main free region, clearance), filled lazily
    # by opal_explore.observable / world.starts and keyed by what they depend on
    cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def bounds_min(self) -> np.ndarray:
        return self.grid.origin_array

    @property
    def bounds_max(self) -> np.ndarray:
        return self.grid.upper
