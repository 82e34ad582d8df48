"""Grid search on the robot's map: ``GridPlanner``, Dijkstra distance fields and A*.

Search runs over the *enterable* voxels of an ``OccupancyMap`` (``planning/space.py``:
traversable, the escape zone around the start, the start), 26-connected, with edge lengths
``res * {1, sqrt2, sqrt3}``. Traversability is read from ``state``/``blocked``/the band inside
the kernel (``planning/search_kernel.py``, a Dial bucket queue), once per voxel and search, when
the voxel is first seen (no per-search mask).

A decision epoch asks for the best viewpoint of each frontier, not for the whole field: with
target groups (``distance_field(..., groups=, target_slack_m=)``) the search stops as soon as no
group's best cost can still drop, and ``best_per_group`` (``planning/distance_field.py``) reads
the result (exact; on complex_office the median decision search settles ~35 % fewer voxels).

``GridPlanner`` owns the buffers (sized ``grid.size``) and resets only the voxels the previous
search touched, so a small search on a big grid costs little.

The module is the planner's front: it also gives callers the names of its neighbours
(``DistanceField``, ``best_per_group``; ``escape_voxels``; ``segment_free``, ``shortcut``).
"""

from __future__ import annotations

import math

import numpy as np

from opal_explore.config import PlannerConfig
from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.planning.distance_field import (
    NO_GROUPS,
    DistanceField,
    TargetGroups,
    best_per_group,
)
from opal_explore.planning.search_kernel import (
    INT_MAX,
    KEY_FRESH,
    N_BUCKETS,
    TARGET,
    W1,
    W3,
    grid_search,
    reset,
    trace,
)
from opal_explore.planning.sight import segment_free, shortcut
from opal_explore.planning.space import allowed, escape_r2, escape_voxels, map_space

__all__ = ["DistanceField", "GridPlanner", "best_per_group", "escape_voxels", "path_length",
           "segment_free", "shortcut"]


class GridPlanner:
    """Dijkstra and A* over an OccupancyMap's traversable voxels, with reusable buffers
    (~26 bytes per grid voxel). One search at a time: not to be shared between threads."""

    def __init__(self, grid: GridSpec):
        self.grid = grid
        n = grid.size
        if n >= INT_MAX - 64:
            raise OpalInputError(f"grid of {n} voxels is too large for the planner (int32 indices)")
        self._flags = np.zeros(n, dtype=np.uint8)
        self._key = np.full(n, KEY_FRESH, dtype=np.int32)
        self._pdir = np.zeros(n, dtype=np.uint8)
        self._dist = np.zeros(n, dtype=np.float32)
        self._parent = np.zeros(n, dtype=np.int32)
        # queue entries: live ones never outnumber the grid, stale ones are compacted away
        self._ent_vox = np.zeros(n + 32, dtype=np.int32)
        self._ent_next = np.zeros(n + 32, dtype=np.int32)
        self._head = np.full(N_BUCKETS, -1, dtype=np.int32)
        self._touched = np.zeros(n, dtype=np.int32)  # each voxel at most once per search
        self._n_touched = 0
        self._targets = np.zeros(0, dtype=np.int64)  # TARGET flags to clear before the next search
        self._generation = 0

    def _start_flat(self, start_xyz) -> int:
        p = np.asarray(start_xyz, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise OpalInputError(f"start position must be 3 finite numbers, got {start_xyz!r}")
        idx = self.grid.index_of(p)
        if not self.grid.in_range(idx)[0]:
            raise OpalInputError(f"start position {tuple(np.round(p, 3))} lies outside the map")
        return int(self.grid.flat(idx)[0])

    def _begin(self, omap) -> None:
        if omap.grid != self.grid:
            raise ValueError("map grid differs from the planner grid")
        reset(self._flags, self._key, self._touched, self._n_touched, self._targets)
        self._n_touched = 0
        self._targets = np.zeros(0, dtype=np.int64)
        self._generation += 1

    def _run(self, omap, start: int, goal: int, max_key: int, max_len: float, esc_r2: float,
             n_targets: int, groups: TargetGroups | None = None) -> tuple[int, bool]:
        g = groups if groups is not None else NO_GROUPS
        n_t, n_settled, reached = grid_search(
            map_space(omap), np.int64(start), esc_r2,
            np.int64(goal), np.int64(max_key), max_len, float(self.grid.resolution),
            (self._flags, self._key, self._pdir, self._dist, self._parent, self._ent_vox,
             self._ent_next, self._head, self._touched), np.int64(self._n_touched),
            (np.int64(n_targets), g.vox, g.ptr, g.group, g.slack, g.best, np.int64(g.best.size)))
        self._n_touched = int(n_t)
        return int(n_settled), bool(reached)

    @staticmethod
    def _max_key(max_length_m: float | None, res: float) -> tuple[int, float]:
        if max_length_m is None or math.isinf(max_length_m):
            return INT_MAX - 4 * W3, math.inf
        if not (max_length_m >= 0):
            raise OpalInputError(f"max_length_m must be non-negative, got {max_length_m!r}")
        # integer keys underestimate lengths by < 0.02 %: keep a slack, settle by float length
        k = int(max_length_m / res * W1 * 1.001) + W3
        return min(k, INT_MAX - 4 * W3), float(max_length_m) + 1e-6

    def distance_field(self, omap, start_xyz, max_length_m: float | None = None,
                       targets=None,
                       escape_radius_m: float = PlannerConfig.escape_radius_m, *,
                       groups=None, target_slack_m=None) -> DistanceField:
        """Dijkstra from the voxel of ``start_xyz`` over traversable voxels.

        Stops once lengths exceed ``max_length_m`` or when every reachable voxel among
        ``targets`` (flat indices) is settled. The field is valid until the next search.

        Group stop (exact): with ``groups`` (an integer id per target) and ``target_slack_m``
        (per target Y_j >= 0 in metres, default 0), the cost of target j is
        ``max(L_j, Y_j)`` with L_j its path length, and group g is resolved once the search
        radius R exceeds ``best_g``, the lowest cost of its settled targets: every unsettled
        target has ``L_j >= R``. The search stops when every group that has an enterable
        target is resolved (or at the budget), so ``best_per_group`` on the returned field gives
        the same per-group minimum and argmin as a full search. Several targets may share a
        voxel. Lengths of settled voxels are those of a full search.
        """
        self._begin(omap)
        grid = self.grid
        start = self._start_flat(start_xyz)
        esc_r2 = escape_r2(escape_radius_m, grid.resolution, omap, start)
        max_key, max_len = self._max_key(max_length_m, grid.resolution)
        n_targets = 0
        spec = None
        if targets is None:
            if groups is not None or target_slack_m is not None:
                raise OpalInputError("groups and target_slack_m need targets")
        else:
            flat_t = np.asarray(targets, dtype=np.int64).reshape(-1)
            keep = (flat_t >= 0) & (flat_t < grid.size)
            keep[keep] = allowed(omap, start, flat_t[keep], esc_r2)  # others never settle
            t = np.unique(flat_t[keep])
            if groups is not None:
                spec = TargetGroups.build(flat_t, keep, groups, target_slack_m)
            elif target_slack_m is not None:
                raise OpalInputError("target_slack_m needs groups")
            if t.size == 0:
                n_targets = -1  # nothing reachable to wait for: settle only the start
                max_key, max_len = 0, 0.0
                spec = None
            else:
                self._flags[t] |= TARGET
                self._targets = t
                n_targets = int(t.size)
        n_settled, _ = self._run(omap, start, -1, max_key, max_len, esc_r2, n_targets, spec)
        return DistanceField(self, grid, start, n_settled, flags=self._flags, dist=self._dist,
                             parent=self._parent)

    def search(self, omap, start_xyz, goal_xyz, max_length_m: float | None = None,
               escape_radius_m: float = PlannerConfig.escape_radius_m) -> np.ndarray | None:
        """A* (octile-3D heuristic) to the voxel of ``goal_xyz``: world waypoints (N, 3), voxel
        centres start -> goal, or None when the goal is unreachable (or farther than
        ``max_length_m``)."""
        self._begin(omap)
        grid = self.grid
        start = self._start_flat(start_xyz)
        esc_r2 = escape_r2(escape_radius_m, grid.resolution, omap, start)
        g = np.asarray(goal_xyz, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise OpalInputError(f"goal position must be 3 finite numbers, got {goal_xyz!r}")
        gidx = grid.index_of(g)
        if not grid.in_range(gidx)[0]:
            return None
        goal = int(grid.flat(gidx)[0])
        if not allowed(omap, start, np.array([goal]), esc_r2)[0]:
            return None
        max_key, max_len = self._max_key(max_length_m, grid.resolution)
        _, reached = self._run(omap, start, goal, max_key, max_len, esc_r2, 0)
        if not reached:
            return None
        if max_length_m is not None and float(self._dist[goal]) > max_len:
            return None
        idx = trace(self._parent, np.int64(goal))
        return grid.center_of(grid.unflat(idx))


def path_length(path) -> float:
    """Length (m) of a polyline (N, 3)."""
    p = np.asarray(path, dtype=np.float64)
    if p.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

