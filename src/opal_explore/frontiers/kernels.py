"""Numba hot loops of the frontier finder: frontier tests, box scans, 26-connected growth, rays.

All take the map's flat uint8 ``state`` (UNKNOWN=0, FREE=1, OCCUPIED=2) and the grid shape
``(nx, ny, nz)``; a flat index is ``(i * ny + j) * nz + k``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

UNKNOWN = 0
FREE = 1
OCCUPIED = 2


@njit(cache=True, nogil=True)
def _is_frontier(state, nx, ny, nz, i, j, k):
    """FREE with an UNKNOWN 6-neighbour inside the box."""
    f = (i * ny + j) * nz + k
    if state[f] != FREE:
        return False
    if i > 0 and state[f - ny * nz] == UNKNOWN:
        return True
    if i < nx - 1 and state[f + ny * nz] == UNKNOWN:
        return True
    if j > 0 and state[f - nz] == UNKNOWN:
        return True
    if j < ny - 1 and state[f + nz] == UNKNOWN:
        return True
    if k > 0 and state[f - 1] == UNKNOWN:
        return True
    if k < nz - 1 and state[f + 1] == UNKNOWN:
        return True
    return False


@njit(cache=True, nogil=True)
def is_frontier_flat(state, nx, ny, nz, flat):
    """Frontier test of each flat index in ``flat``: bool array."""
    out = np.zeros(flat.size, dtype=np.bool_)
    for n in range(flat.size):
        f = flat[n]
        k = f % nz
        j = (f // nz) % ny
        i = f // (ny * nz)
        out[n] = _is_frontier(state, nx, ny, nz, i, j, k)
    return out


@njit(cache=True, nogil=True)
def unowned_frontier_cells_in_box(state, owner, nx, ny, nz, lo, hi):
    """Flat indices (ascending) of frontier cells in the inclusive box ``lo..hi`` with owner -1."""
    vol = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1)
    buf = np.empty(max(vol, 0), dtype=np.int64)
    n = 0
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            base = (i * ny + j) * nz
            for k in range(lo[2], hi[2] + 1):
                f = base + k
                if state[f] == FREE and owner[f] < 0 and _is_frontier(state, nx, ny, nz, i, j, k):
                    buf[n] = f
                    n += 1
    return buf[:n].copy()


@njit(cache=True, nogil=True)
def grow_components(state, owner, absorbable, nx, ny, nz, seeds, mark, first_label):
    """Grow 26-connected components of frontier cells from ``seeds`` (region growing, FUEL).

    A cell joins when it is a frontier cell not yet marked whose owner is -1 or an absorbable
    (tiny) cluster: ``absorbable[owner] >= 1``. ``mark`` (int32, grid size, -1 = unvisited) gets
    the component label of every visited cell; the caller resets it. Absorbable clusters met
    are returned once each (their flag is set to 2). Returns (cells, labels, touched ids,
    next free label).
    """
    cap = max(64, 2 * seeds.size)
    cells = np.empty(cap, dtype=np.int64)
    labels = np.empty(cap, dtype=np.int32)
    touched = np.empty(16, dtype=np.int64)
    n_touched = 0
    n = 0
    label = first_label
    for s in range(seeds.size):
        seed = seeds[s]
        if mark[seed] >= 0:
            continue
        head = n
        mark[seed] = label
        cells[n] = seed
        labels[n] = label
        n += 1
        while head < n:
            f = cells[head]
            head += 1
            o = owner[f]
            if o >= 0 and absorbable[o] == 1:
                absorbable[o] = 2
                if n_touched == touched.size:
                    grown_t = np.empty(2 * touched.size, dtype=np.int64)
                    grown_t[:n_touched] = touched[:n_touched]
                    touched = grown_t
                touched[n_touched] = o
                n_touched += 1
            k0 = f % nz
            j0 = (f // nz) % ny
            i0 = f // (ny * nz)
            for di in range(-1, 2):
                i = i0 + di
                if i < 0 or i >= nx:
                    continue
                for dj in range(-1, 2):
                    j = j0 + dj
                    if j < 0 or j >= ny:
                        continue
                    for dk in range(-1, 2):
                        k = k0 + dk
                        if k < 0 or k >= nz:
                            continue
                        g = (i * ny + j) * nz + k
                        if mark[g] >= 0:
                            continue
                        og = owner[g]
                        if og >= 0 and absorbable[og] == 0:
                            continue
                        if not _is_frontier(state, nx, ny, nz, i, j, k):
                            continue
                        if n == cap:
                            cap *= 2
                            c2 = np.empty(cap, dtype=np.int64)
                            c2[:n] = cells[:n]
                            cells = c2
                            l2 = np.empty(cap, dtype=np.int32)
                            l2[:n] = labels[:n]
                            labels = l2
                        mark[g] = label
                        cells[n] = g
                        labels[n] = label
                        n += 1
        label += 1
    return cells[:n].copy(), labels[:n].copy(), touched[:n_touched].copy(), label


@njit(cache=True, nogil=True)
def _ray_blocked(state, nx, ny, nz, origin, res, p, target):
    """True when the segment from world point ``p`` to the centre of voxel ``target`` passes an
    OCCUPIED voxel (the start and end voxels excluded; unknown voxels do not block)."""
    cur = np.empty(3, dtype=np.int64)
    step = np.empty(3, dtype=np.int64)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    for a in range(3):
        q = origin[a] + (target[a] + 0.5) * res
        d = q - p[a]
        cur[a] = int(math.floor((p[a] - origin[a]) / res))
        if d > 0.0:
            step[a] = 1
            t_max[a] = (origin[a] + (cur[a] + 1) * res - p[a]) / d
            t_delta[a] = res / d
        elif d < 0.0:
            step[a] = -1
            t_max[a] = (origin[a] + cur[a] * res - p[a]) / d
            t_delta[a] = -res / d
        else:
            step[a] = 0
            t_max[a] = np.inf
            t_delta[a] = np.inf
    while True:
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        if t_max[a] > 1.0:
            return False
        cur[a] += step[a]
        t_max[a] += t_delta[a]
        if cur[0] == target[0] and cur[1] == target[1] and cur[2] == target[2]:
            return False
        if cur[0] < 0 or cur[0] >= nx or cur[1] < 0 or cur[1] >= ny or cur[2] < 0 or cur[2] >= nz:
            return False
        if state[(cur[0] * ny + cur[1]) * nz + cur[2]] == OCCUPIED:
            return True


@njit(cache=True, nogil=True)
def _count_in_frustum(p, yaw, pts, visible, tan_h, tan_v, want_bearing):
    """Visible points inside a level pinhole frustum at ``yaw``; optionally their mean bearing."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    count = 0
    sx = 0.0
    sy = 0.0
    for n in range(pts.shape[0]):
        if not visible[n]:
            continue
        dx = pts[n, 0] - p[0]
        dy = pts[n, 1] - p[1]
        dz = pts[n, 2] - p[2]
        fwd = dx * c + dy * s
        if fwd <= 0.0:
            continue
        lat = -dx * s + dy * c
        if abs(lat) > tan_h * fwd or abs(dz) > tan_v * fwd:
            continue
        count += 1
        if want_bearing:
            h = math.sqrt(dx * dx + dy * dy)
            sx += dx / h
            sy += dy / h
    return count, math.atan2(sy, sx)


@njit(cache=True, nogil=True)
def evaluate_viewpoints(state, nx, ny, nz, origin, res, cand, pts, pts_idx,
                        min_range, max_range, tan_h, tan_v):
    """Yaw and coverage of each candidate position ``cand`` (M, 3) for target cells ``pts`` (N, 3)
    (world centres, voxel indices ``pts_idx``).

    A cell is visible from a candidate when it lies within range, could fit the vertical field of
    view, and its ray passes no OCCUPIED voxel. The yaw is the mean bearing of the visible cells,
    refined once to the mean bearing of those inside the frustum; the coverage is the number of
    visible cells inside the level frustum at that yaw.
    """
    m = cand.shape[0]
    yaws = np.zeros(m)
    cover = np.zeros(m, dtype=np.int64)
    visible = np.zeros(pts.shape[0], dtype=np.bool_)
    for c in range(m):
        p = cand[c]
        sx = 0.0
        sy = 0.0
        n_vis = 0
        for n in range(pts.shape[0]):
            visible[n] = False
            dx = pts[n, 0] - p[0]
            dy = pts[n, 1] - p[1]
            dz = pts[n, 2] - p[2]
            h = math.sqrt(dx * dx + dy * dy)
            r = math.sqrt(h * h + dz * dz)
            if r < min_range or r > max_range or h <= 0.0 or abs(dz) > tan_v * h:
                continue
            if _ray_blocked(state, nx, ny, nz, origin, res, p, pts_idx[n]):
                continue
            visible[n] = True
            n_vis += 1
            sx += dx / h
            sy += dy / h
        if n_vis == 0:
            continue
        yaw0 = math.atan2(sy, sx)
        cov0, yaw1 = _count_in_frustum(p, yaw0, pts, visible, tan_h, tan_v, True)
        if cov0 == 0:
            continue
        cov1, _ = _count_in_frustum(p, yaw1, pts, visible, tan_h, tan_v, False)
        if cov1 > cov0:
            yaws[c] = yaw1
            cover[c] = cov1
        else:
            yaws[c] = yaw0
            cover[c] = cov0
    return yaws, cover
