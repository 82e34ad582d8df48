"""Stand-ins the strategy tests share (test_baselines.py, test_decision.py, test_falcon.py,
test_llm.py): a frontier finder over a fixed list, a one-viewpoint frontier, a fully known map."""

from __future__ import annotations

import numpy as np

from opal_explore.config import MapConfig
from opal_explore.frontiers.finder import Frontier
from opal_explore.frontiers.viewpoints import Viewpoint
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED, OccupancyMap


class FakeFinder:
    """The part of ``FrontierFinder`` a strategy reads, over a fixed list of frontiers."""

    def __init__(self, frontiers: list[Frontier]):
        self.frontiers = list(frontiers)

    def active(self) -> list[Frontier]:
        return sorted(self.frontiers, key=lambda f: f.id)

    def overlapping_ids(self, cells) -> set[int]:
        cells = set(np.asarray(cells).tolist())
        return {f.id for f in self.frontiers if cells & set(f.cells.tolist())}


def frontier_at(fid: int, vp_xyz, yaw: float = 0.0) -> Frontier:
    """A frontier of one cell (``10 * fid``) whose one viewpoint, coverage 40, is at ``vp_xyz``."""
    vp = Viewpoint(pos=np.asarray(vp_xyz, dtype=float), yaw=yaw, coverage=40)
    return Frontier(id=fid, cells=np.array([fid * 10], dtype=np.int64), average=np.asarray(vp_xyz, float),
                    viewpoints=[vp], tiny=False, bbox=(np.zeros(3, int), np.zeros(3, int)))


def open_map(grid: GridSpec, wall_x: float | None = None, door_y: tuple[float, float] | None = None):
    """A map that knows every voxel: free, with an optional wall at x = wall_x (a door in y)."""
    omap = OccupancyMap(grid, MapConfig())
    states = np.full(grid.size, FREE, dtype=np.uint8)
    if wall_x is not None:
        c = grid.center_of(grid.unflat(np.arange(grid.size)))
        wall = np.abs(c[:, 0] - wall_x) < 0.1
        if door_y is not None:
            wall &= ~((c[:, 1] > door_y[0]) & (c[:, 1] < door_y[1]))
        states[wall] = OCCUPIED
    omap.set_states(np.arange(grid.size), states)
    return omap
