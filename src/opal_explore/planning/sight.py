"""Line of sight on the robot's map: is a straight segment enterable (3D DDA), and the greedy
shortcut of a grid path (``planning/space.py`` says which voxels a path may hold)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from opal_explore.config import PlannerConfig
from opal_explore.errors import OpalInputError
from opal_explore.planning.space import escape_r2, map_space, voxel_ok


@njit(cache=True, nogil=True)
def _segment_free(space, origin, res, p0, p1, si, sj, sk, esc_r2):
    """3D DDA from p0 to p1: True when every voxel the segment passes is allowed.

    At exact ties (the segment crosses an edge or a corner) every voxel around the crossing is
    checked, so that no corner is cut through a non-traversable voxel.
    """
    nx, ny, nz = space[2], space[3], space[4]
    cur = np.empty(3, np.int64)
    last = np.empty(3, np.int64)
    step = np.empty(3, np.int64)
    tmax = np.empty(3)
    tdelta = np.empty(3)
    d = np.empty(3)
    for a in range(3):  # loops, not array expressions: those compile numba's ufunc machinery
        d[a] = p1[a] - p0[a]
        step[a] = 0
        tmax[a] = np.inf
        tdelta[a] = np.inf
    for a in range(3):
        cur[a] = int(math.floor((p0[a] - origin[a]) / res))
        last[a] = int(math.floor((p1[a] - origin[a]) / res))
        if d[a] > 0:
            step[a] = 1
            tmax[a] = ((origin[a] + (cur[a] + 1) * res) - p0[a]) / d[a]
            tdelta[a] = res / d[a]
        elif d[a] < 0:
            step[a] = -1
            tmax[a] = ((origin[a] + cur[a] * res) - p0[a]) / d[a]
            tdelta[a] = -res / d[a]
    dims = (nx, ny, nz)
    for a in range(3):
        if cur[a] < 0 or cur[a] >= dims[a] or last[a] < 0 or last[a] >= dims[a]:
            return False
    if not voxel_ok(space, cur[0], cur[1], cur[2],
                     si, sj, sk, esc_r2):
        return False
    eps = 1e-9
    for _ in range(nx + ny + nz + 3):
        if cur[0] == last[0] and cur[1] == last[1] and cur[2] == last[2]:
            return True
        tm = min(tmax[0], min(tmax[1], tmax[2]))
        if tm > 1.0 + eps:
            return True
        tied0 = tmax[0] <= tm + eps
        tied1 = tmax[1] <= tm + eps
        tied2 = tmax[2] <= tm + eps
        if int(tied0) + int(tied1) + int(tied2) > 1:
            # every voxel around the crossing: each non-empty subset of the tied axes
            for m in range(1, 8):
                if ((m & 1) and not tied0) or ((m & 2) and not tied1) or ((m & 4) and not tied2):
                    continue
                ci = cur[0] + (step[0] if m & 1 else 0)
                cj = cur[1] + (step[1] if m & 2 else 0)
                ck = cur[2] + (step[2] if m & 4 else 0)
                if ci < 0 or ci >= nx or cj < 0 or cj >= ny or ck < 0 or ck >= nz:
                    return False
                if not voxel_ok(space, ci, cj, ck,
                                 si, sj, sk, esc_r2):
                    return False
        if tied0:
            cur[0] += step[0]
            tmax[0] += tdelta[0]
        if tied1:
            cur[1] += step[1]
            tmax[1] += tdelta[1]
        if tied2:
            cur[2] += step[2]
            tmax[2] += tdelta[2]
        if cur[0] < 0 or cur[0] >= nx or cur[1] < 0 or cur[1] >= ny or cur[2] < 0 or cur[2] >= nz:
            return False
        if not voxel_ok(space, cur[0], cur[1], cur[2],
                         si, sj, sk, esc_r2):
            return False
    return True


@njit(cache=True, nogil=True)
def _shortcut(space, origin, res, path, esc_r2):
    """Greedy line of sight: from each anchor, walk forward while the segment stays free and
    keep the last visible point. Returns the kept indices into ``path``."""
    n = path.shape[0]
    keep = np.empty(n, np.int64)
    keep[0] = 0
    nk = 1
    si = int(math.floor((path[0, 0] - origin[0]) / res))
    sj = int(math.floor((path[0, 1] - origin[1]) / res))
    sk = int(math.floor((path[0, 2] - origin[2]) / res))
    anchor = 0
    j = 1
    while j < n:
        if j > anchor + 1 and not _segment_free(space, origin, res, path[anchor], path[j],
                                                si, sj, sk, esc_r2):
            anchor = j - 1
            keep[nk] = anchor
            nk += 1
            continue
        j += 1
    if keep[nk - 1] != n - 1:
        keep[nk] = n - 1
        nk += 1
    return keep[:nk]


def segment_free(omap, p0, p1, escape_center=None,
                 escape_radius_m: float = PlannerConfig.escape_radius_m) -> bool:
    """True when every voxel the segment p0 -> p1 passes is traversable (the voxel of
    ``escape_center``, default p0, and FREE voxels within ``escape_radius_m`` of it excepted)."""
    grid = omap.grid
    a = np.ascontiguousarray(p0, dtype=np.float64).reshape(3)  # one kernel signature
    b = np.ascontiguousarray(p1, dtype=np.float64).reshape(3)
    c = a if escape_center is None else np.asarray(escape_center, dtype=np.float64).reshape(3)
    s = grid.index_of(c)[0]
    centre = int(grid.flat(s[None, :])[0]) if grid.in_range(s[None, :])[0] else None
    return bool(_segment_free(map_space(omap), grid.origin_array, float(grid.resolution), a, b,
                              s[0], s[1], s[2], escape_r2(escape_radius_m, grid.resolution, omap, centre)))


def shortcut(omap, path, escape_radius_m: float = PlannerConfig.escape_radius_m) -> np.ndarray:
    """Greedy line-of-sight shortcut of a grid path (N, 3): keeps the first and last points and
    drops every waypoint the segment from the last kept one can see past. A segment is valid
    when every voxel it passes (3D DDA) is traversable, except the escape zone around path[0]."""
    p = np.ascontiguousarray(np.asarray(path, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise OpalInputError(f"path must be an (N, 3) array, got shape {p.shape}")
    if p.shape[0] <= 2:
        return p.copy()
    grid = omap.grid
    s0 = grid.index_of(p[:1])
    centre = int(grid.flat(s0)[0]) if grid.in_range(s0)[0] else None
    keep = _shortcut(map_space(omap), grid.origin_array, float(grid.resolution), p,
                     escape_r2(escape_radius_m, grid.resolution, omap, centre))
    return p[keep]
