"""What a Dijkstra search leaves: a :class:`DistanceField` (lengths and paths from one start,
a view of the planner's buffers), and the target groups of the group stop with
:func:`best_per_group`, the per-group minimum a decision reads."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.planning.search_kernel import CLOSED, trace

if TYPE_CHECKING:
    from opal_explore.planning.search import GridPlanner


def group_inputs(n: int, groups, target_slack_m) -> tuple[np.ndarray, np.ndarray]:
    """Validated (group ids int64, slacks float64) for ``n`` targets."""
    g = np.asarray(groups).reshape(-1)
    if g.shape != (n,):
        raise OpalInputError(f"groups must have one id per target ({n}), got {g.shape[0]}")
    if g.size and (not np.issubdtype(g.dtype, np.integer) or g.min() < 0):
        raise OpalInputError("groups must be non-negative integers")
    if target_slack_m is None:
        y = np.zeros(n)
    else:
        y = np.asarray(target_slack_m, dtype=np.float64).reshape(-1)
        if y.shape != (n,):
            raise OpalInputError(f"target_slack_m must have one value per target ({n}), "
                                 f"got {y.shape[0]}")
        if y.size and not (np.all(np.isfinite(y)) and y.min() >= 0):
            raise OpalInputError("target_slack_m must be finite and non-negative (metres)")
    return g.astype(np.int64), y


class TargetGroups:
    """Kernel inputs of the group stop: the enterable targets sorted by voxel (several may share
    one), ``ptr`` their CSR ranges per distinct voxel ``vox``, compact group ids and slacks, and
    ``best`` (per group, filled by the kernel)."""

    def __init__(self, vox, ptr, group, slack, n_groups: int):
        self.vox, self.ptr, self.group, self.slack = vox, ptr, group, slack
        self.best = np.full(n_groups, np.inf)

    @classmethod
    def build(cls, flat_t: np.ndarray, keep: np.ndarray, groups, target_slack_m) -> TargetGroups:
        g, y = group_inputs(flat_t.size, groups, target_slack_m)
        t, g, y = flat_t[keep], g[keep], y[keep]
        order = np.argsort(t, kind="stable")
        t, g, y = t[order], g[order], y[order]
        _, compact = np.unique(g, return_inverse=True)  # groups without an enterable target drop out
        vox, first = np.unique(t, return_index=True)
        ptr = np.append(first, t.size).astype(np.int64)
        return cls(vox.astype(np.int64), ptr, compact.astype(np.int64).reshape(-1), y,
                   int(compact.max()) + 1 if compact.size else 0)


NO_GROUPS = TargetGroups(np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64),
                     np.zeros(0), 0)


def best_per_group(field: DistanceField, targets, groups, target_slack_m=None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per group id g (0..max id): the lowest cost ``max(L_j, Y_j)`` (m) over its targets j
    with a finite length in ``field``, and the index into ``targets`` of that target (the first
    one on ties); ``inf`` and -1 for a group with no reached target.

    ``cost_j * v_max`` of the planner cost when hovering, with ``Y_j = v_max * |dyaw_j| /
    yaw_rate_max``; on a field searched with the same groups and slacks it equals the result on
    a full search."""
    t = np.asarray(targets, dtype=np.int64).reshape(-1)
    g, y = group_inputs(t.size, groups, target_slack_m)
    n_groups = int(g.max()) + 1 if g.size else 0
    cost = np.maximum(field.lengths(t), y)
    best = np.full(n_groups, np.inf)
    np.minimum.at(best, g, cost)
    index = np.full(n_groups, -1, dtype=np.int64)
    hit = np.flatnonzero(np.isfinite(cost) & (cost == best[g]))
    ids, first = np.unique(g[hit], return_index=True)  # the first target of each group
    index[ids] = hit[first]
    return best, index


class DistanceField:
    """Shortest path lengths from one start voxel, as left by ``GridPlanner.distance_field``.

    A field returned by the planner *views* the planner's buffers: it is valid only until the
    planner's next search, after which every query raises ``RuntimeError`` (it never returns
    stale numbers). Call ``copy()`` to keep a field beyond that (dense copy of lengths and
    parents, ~8 bytes per grid voxel).
    """

    def __init__(self, planner: GridPlanner | None, grid: GridSpec, start_flat: int,
                 n_settled: int, closed: np.ndarray | None = None, dist: np.ndarray | None = None,
                 parent: np.ndarray | None = None, flags: np.ndarray | None = None):
        self._planner = planner
        self._generation = planner._generation if planner is not None else -1
        self.grid = grid
        self.start_flat = int(start_flat)
        self.n_settled = int(n_settled)
        self._flags = flags
        self._closed = closed
        self._dist = dist
        self._parent = parent

    def _check(self) -> None:
        if self._planner is not None and self._planner._generation != self._generation:
            raise RuntimeError("DistanceField is stale: its planner ran another search since "
                               "(use DistanceField.copy() to keep a field)")

    def _settled(self, flat: np.ndarray) -> np.ndarray:
        if self._closed is not None:
            return self._closed[flat]
        return (self._flags[flat] & CLOSED) != 0

    def lengths(self, flat) -> np.ndarray:
        """Path lengths (m, float64) to flat voxel indices; inf where not reached."""
        self._check()
        f = np.asarray(flat, dtype=np.int64).reshape(-1)
        out = np.full(f.shape, np.inf)
        ok = (f >= 0) & (f < self.grid.size)
        fo = f[ok]
        vals = np.where(self._settled(fo), self._dist[fo].astype(np.float64), np.inf)
        out[ok] = vals
        return out

    def length(self, flat: int) -> float:
        """Path length (m) to one flat voxel index; inf when not reached."""
        return float(self.lengths([flat])[0])

    def reached(self, flat) -> np.ndarray:
        """Bool per flat index: a shortest path to it is known."""
        return np.isfinite(self.lengths(flat))

    def path_indices(self, flat: int) -> np.ndarray | None:
        """Flat voxel indices start -> ``flat`` (int64), or None when not reached."""
        self._check()
        if not np.isfinite(self.length(flat)):
            return None
        return trace(self._parent, np.int64(flat))

    def path(self, flat: int) -> np.ndarray | None:
        """World waypoints (N, 3), voxel centres from the start voxel to ``flat``; None if not
        reached. Replace ``path[0]`` with the drone's position before flying it."""
        idx = self.path_indices(flat)
        if idx is None:
            return None
        return self.grid.center_of(self.grid.unflat(idx))

    def copy(self) -> DistanceField:
        """A standalone field that stays valid whatever the planner does next."""
        self._check()
        if self._planner is None:
            return self
        p = self._planner
        settled = p._touched[: p._n_touched]
        settled = settled[(self._flags[settled] & CLOSED) != 0]
        closed = np.zeros(self.grid.size, dtype=bool)
        closed[settled] = True
        dist = np.zeros(self.grid.size, dtype=np.float32)
        dist[settled] = self._dist[settled]
        parent = np.full(self.grid.size, -1, dtype=np.int32)
        parent[settled] = self._parent[settled]
        return DistanceField(None, self.grid, self.start_flat, self.n_settled,
                             closed=closed, dist=dist, parent=parent)
