"""The shape of the paths a distance field holds, for costs that look at more than their length.

FALCON's path cost (pathfinding ``PathCostEvaluator::computePathCost``) reads the path itself: the
direction of its first segment (against the drone's velocity), a velocity-change term at every
corner, and the height changes summed along it. :func:`path_shapes` gives those three for many
targets of one field in one kernel call: the straight segment when it is free (FALCON's
``searchPath`` tries it first), else the field's grid path from the start, shortened by line of
sight (``sight.py``'s greedy shortcut), so that a corner is a turn the drone would fly, not a
step of the voxel staircase (FALCON's A* runs on a 0.5-1 m grid, whose paths have few).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from opal_explore.planning.distance_field import DistanceField
from opal_explore.planning.search_kernel import CLOSED, trace
from opal_explore.planning.sight import _segment_free, _shortcut
from opal_explore.planning.space import escape_r2, map_space


@njit(cache=True, nogil=True)
def _corner_s(d1, d2, vm, am):
    """FALCON's velocity change at a corner from direction d1 into d2 (unit vectors), seconds:
    ``(vm - |vc|)^2 / (2 vm am)``, plus ``2 |vc| / am`` when the turn reverses (``vc < 0``)."""
    vc = vm * (d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2])
    t = (vm - abs(vc)) ** 2 / (2.0 * vm * am)
    if vc < 0:
        t += 2.0 * abs(vc) / am
    return t


@njit(cache=True, nogil=True)
def _shapes(space, origin, res, parent, dist, closed_flags, closed_bit, use_flags, closed,
            start, targets, tpos, esc_r2, vm, am, first, corners, climb):
    nx, ny, nz = space[2], space[3], space[4]
    si = int(math.floor((start[0] - origin[0]) / res))
    sj = int(math.floor((start[1] - origin[1]) / res))
    sk = int(math.floor((start[2] - origin[2]) / res))
    d1 = np.empty(3)
    d2 = np.empty(3)
    for t in range(targets.shape[0]):
        v = targets[t]
        settled = False
        if 0 <= v < nx * ny * nz:
            settled = (closed_flags[v] & closed_bit) != 0 if use_flags else closed[v]
        if not settled or not math.isfinite(dist[v]):
            first[t, 0] = first[t, 1] = first[t, 2] = np.nan
            corners[t] = np.inf
            climb[t] = np.inf
            continue
        if _segment_free(space, origin, res, start, tpos[t], si, sj, sk, esc_r2):
            pts = np.empty((2, 3))
            pts[0] = start
            pts[1] = tpos[t]
        else:
            idx = trace(parent, v)
            raw = np.empty((idx.shape[0], 3))
            for q in range(idx.shape[0]):
                f = idx[q]
                raw[q, 0] = origin[0] + ((f // (ny * nz)) + 0.5) * res
                raw[q, 1] = origin[1] + (((f // nz) % ny) + 0.5) * res
                raw[q, 2] = origin[2] + ((f % nz) + 0.5) * res
            raw[0] = start
            raw[idx.shape[0] - 1] = tpos[t]
            keep = _shortcut(space, origin, res, raw, esc_r2)
            pts = np.empty((keep.shape[0], 3))
            for q in range(keep.shape[0]):
                pts[q] = raw[keep[q]]
        n = pts.shape[0]
        cs = 0.0
        cz = 0.0
        have = False
        for q in range(n - 1):
            L = 0.0
            for a in range(3):
                d2[a] = pts[q + 1, a] - pts[q, a]
                L += d2[a] * d2[a]
            L = math.sqrt(L)
            cz += abs(d2[2])
            if L < 1e-9:
                continue
            for a in range(3):
                d2[a] /= L
            if not have:
                for a in range(3):
                    first[t, a] = d2[a]
                have = True
            else:
                cs += _corner_s(d1, d2, vm, am)
            for a in range(3):
                d1[a] = d2[a]
        if not have:
            first[t, 0] = first[t, 1] = first[t, 2] = 0.0
        corners[t] = cs
        climb[t] = cz


def path_shapes(field: DistanceField, omap, start_xyz, target_xyz, v_max_mps: float, a_max_mps2: float,
                escape_radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per target of ``field`` (searched from ``start_xyz`` on ``omap``): the unit direction of
    the path's first segment (N, 3), FALCON's corner terms summed along it (s, at ``v_max_mps``
    and ``a_max_mps2``), and the path's summed height changes (m). Targets the field did not
    reach: NaN direction, inf terms. The path starts at ``start_xyz`` and ends at the target."""
    field._check()
    grid = omap.grid
    tp = np.ascontiguousarray(np.asarray(target_xyz, dtype=np.float64).reshape(-1, 3))
    n = tp.shape[0]
    first = np.full((n, 3), np.nan)
    corners = np.full(n, np.inf)
    climb = np.full(n, np.inf)
    if n == 0:
        return first, corners, climb
    start = np.ascontiguousarray(np.asarray(start_xyz, dtype=np.float64).reshape(3))
    t_idx = grid.index_of(tp)
    inside = grid.in_range(t_idx)
    flats = np.full(n, -1, dtype=np.int64)
    flats[inside] = grid.flat(t_idx[inside])
    s_idx = grid.index_of(start[None, :])
    centre = int(grid.flat(s_idx)[0]) if grid.in_range(s_idx)[0] else None
    use_flags = field._closed is None
    flags = field._flags if use_flags else np.zeros(1, np.uint8)
    closed = field._closed if not use_flags else np.zeros(1, np.bool_)
    _shapes(map_space(omap), grid.origin_array, float(grid.resolution), field._parent, field._dist,
            flags, CLOSED, use_flags, closed, start, flats,
            tp, escape_r2(escape_radius_m, grid.resolution, omap, centre), float(v_max_mps), float(a_max_mps2),
            first, corners, climb)
    return first, corners, climb
