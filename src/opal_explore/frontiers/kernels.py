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


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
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
def sync_changes(state, snapshot, nx, ny, nz, lo, hi):
    """Flat indices (ascending) of the voxels in the inclusive box ``lo..hi`` whose state differs
    from ``snapshot``; the snapshot takes the new states."""
    vol = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1)
    buf = np.empty(max(vol, 0), dtype=np.int64)
    n = 0
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            base = (i * ny + j) * nz
            for k in range(lo[2], hi[2] + 1):
                f = base + k
                if state[f] != snapshot[f]:
                    snapshot[f] = state[f]
                    buf[n] = f
                    n += 1
    return buf[:n].copy()


@njit(cache=True, nogil=True)
def any_in_box(idx, lo, hi):
    """Whether any voxel index row of ``idx`` (N, 3) lies in the inclusive box ``lo..hi``."""
    for n in range(idx.shape[0]):
        if (lo[0] <= idx[n, 0] <= hi[0] and lo[1] <= idx[n, 1] <= hi[1]
                and lo[2] <= idx[n, 2] <= hi[2]):
            return True
    return False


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


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _grown(a, n, cap):
    """A copy of ``a[:n]`` with room for ``cap`` items (a loop: a slice assignment would compile
    numba's broadcasting checks)."""
    out = np.empty(cap, dtype=a.dtype)
    for i in range(n):
        out[i] = a[i]
    return out


@njit(cache=True, nogil=True)
def grow_components(state, owner, absorbable, nx, ny, nz, seeds, mark, first_label):
    """Grow 26-connected components of frontier cells from ``seeds`` (region growing, FUEL).

    A cell joins when it is a frontier cell not yet marked whose owner is -1 or an absorbable
    (tiny) cluster: ``absorbable[owner] >= 1``. ``mark`` (int32, grid size, -1 = unvisited) gets
    the component label of every visited cell; the caller resets it. Absorbable clusters met
    are returned once each (their flag is set to 2). Returns (cells, labels, touched ids,
    next free label).
    """
    cap = max(64, 2 * seeds.size)  # initial capacities (these and touched's 16) double when full: memory only
    cells = np.empty(cap, dtype=np.int64)
    labels = np.empty(cap, dtype=np.int32)
    touched = np.empty(16, dtype=np.int64)
    n_touched = np.int64(0)  # not literals: a call typed with Literal[int](0) compiles twice
    n = np.int64(0)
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
                    touched = _grown(touched, n_touched, 2 * touched.size)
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
                            cells = _grown(cells, n, cap)
                            labels = _grown(labels, n, cap)
                        mark[g] = label
                        cells[n] = g
                        labels[n] = label
                        n += 1
        label += 1
    return cells[:n].copy(), labels[:n].copy(), touched[:n_touched].copy(), label


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _axis_setup(p, o, res, cur, d):
    """Step, first crossing and crossing spacing (ray parameter in [0, 1]) along one axis."""
    if d > 0.0:
        return 1, (o + (cur + 1) * res - p) / d, res / d
    if d < 0.0:
        return -1, (o + cur * res - p) / d, -res / d
    return 0, np.inf, np.inf


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _ray_blocked(state, nx, ny, nz, origin, res, p, target, unknown_blocks):
    """True when the segment from world point ``p`` to the centre of voxel ``target`` passes an
    OCCUPIED voxel, or an UNKNOWN one when ``unknown_blocks`` (FUEL's and FALCON's
    ``countVisibleCells``); the start voxel (the viewpoint) and the end voxel (the frontier cell,
    known free) are not tested."""
    ti, tj, tk = target[0], target[1], target[2]
    ci = int(math.floor((p[0] - origin[0]) / res))
    cj = int(math.floor((p[1] - origin[1]) / res))
    ck = int(math.floor((p[2] - origin[2]) / res))
    si, mi, di = _axis_setup(p[0], origin[0], res, ci, origin[0] + (ti + 0.5) * res - p[0])
    sj, mj, dj = _axis_setup(p[1], origin[1], res, cj, origin[1] + (tj + 0.5) * res - p[1])
    sk, mk, dk = _axis_setup(p[2], origin[2], res, ck, origin[2] + (tk + 0.5) * res - p[2])
    while True:
        if mi <= mj and mi <= mk:
            if mi > 1.0:
                return False
            ci += si
            mi += di
        elif mj <= mk:
            if mj > 1.0:
                return False
            cj += sj
            mj += dj
        else:
            if mk > 1.0:
                return False
            ck += sk
            mk += dk
        if ci == ti and cj == tj and ck == tk:
            return False
        if ci < 0 or ci >= nx or cj < 0 or cj >= ny or ck < 0 or ck >= nz:
            return False
        v = state[(ci * ny + cj) * nz + ck]
        if v == OCCUPIED or (unknown_blocks and v == UNKNOWN):
            return True


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _in_frustum(p, cy, sn, q, min_range, max_range, tan_h, tan_v, all_round):
    """Whether world point ``q`` lies in the level pinhole frustum at ``p`` with yaw (cos, sin);
    ``all_round``: in the band ``|dz| <= tan_v * horizontal distance`` at every azimuth instead (a
    360-degree sensor: a LiDAR's scan, a spinning mount's turn), the yaw unused."""
    dx = q[0] - p[0]
    dy = q[1] - p[1]
    dz = q[2] - p[2]
    if all_round:
        h = math.sqrt(dx * dx + dy * dy)
        if h <= 0.0 or abs(dz) > tan_v * h:
            return False
        r = math.sqrt(h * h + dz * dz)
        return min_range <= r <= max_range
    fwd = dx * cy + dy * sn
    if fwd <= 0.0:
        return False
    if abs(-dx * sn + dy * cy) > tan_h * fwd or abs(dz) > tan_v * fwd:
        return False
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    return min_range <= r <= max_range


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _order_desc(values, top):
    """Indices of ``values`` (integers in ``0..top``) by value, descending, ties by index: a
    counting sort, the order of a stable argsort of ``-values``."""
    count = np.zeros(top + 2, dtype=np.int64)
    for v in values:
        count[top - v + 1] += 1
    for b in range(1, top + 2):
        count[b] += count[b - 1]
    order = np.empty(values.size, dtype=np.int64)
    for i in range(values.size):
        b = top - values[i]
        order[count[b]] = i
        count[b] += 1
    return order


@njit(cache=True, nogil=True)
def evaluate_viewpoints(grid, cand, pts, pts_idx, cam, min_coverage, max_keep, unknown_blocks):
    """Yaw and coverage of each candidate position ``cand`` (M, 3) for target cells ``pts`` (N, 3)
    (world centres, voxel indices ``pts_idx``) in the map ``grid = (state, nx, ny, nz, origin,
    resolution)``, with the sensor ``cam = (min_range, max_range, tan_h, tan_v, all_round)``
    (``config.sensor_view``; ``all_round``: every azimuth within the vertical field, :func:`_in_frustum`).

    The yaw is the mean bearing of the cells within range (FUEL: the camera faces the cluster);
    the coverage is the number of cells inside the level pinhole frustum at that yaw (or the all-round band; within
    ``min_range..max_range``) whose ray from the candidate passes no OCCUPIED voxel and, when
    ``unknown_blocks``, no UNKNOWN voxel (FUEL's and FALCON's ``countVisibleCells``).

    Only the ranking matters, so rays are cast best-bound first: the frustum count (no rays) bounds
    the coverage; once ``max_keep`` candidates have an exact coverage above every remaining bound,
    the rest are skipped, and so are candidates whose bound is not above ``min_coverage``.
    Skipped candidates get coverage -1; the top ``max_keep`` (by coverage, then index) are exact.
    """
    state, nx, ny, nz, origin, res = grid
    min_range, max_range, tan_h, tan_v, all_round = cam
    m = cand.shape[0]
    yaws = np.zeros(m)
    bound = np.zeros(m, dtype=np.int64)
    cover = np.full(m, -1, dtype=np.int64)
    for c in range(m):
        p = cand[c]
        sx = 0.0
        sy = 0.0
        for n in range(pts.shape[0]):
            dx = pts[n, 0] - p[0]
            dy = pts[n, 1] - p[1]
            dz = pts[n, 2] - p[2]
            h = math.sqrt(dx * dx + dy * dy)
            r = math.sqrt(h * h + dz * dz)
            if r < min_range or r > max_range or h <= 0.0:
                continue
            sx += dx / h
            sy += dy / h
        if sx == 0.0 and sy == 0.0 and not all_round:  # all round: bearings that cancel still count
            continue
        yaws[c] = math.atan2(sy, sx)
        cy = math.cos(yaws[c])
        sn = math.sin(yaws[c])
        for n in range(pts.shape[0]):
            if _in_frustum(p, cy, sn, pts[n], min_range, max_range, tan_h, tan_v, all_round):
                bound[c] += 1
    order = _order_desc(bound, pts.shape[0])
    best = np.zeros(max(max_keep, 1), dtype=np.int64)  # exact coverages kept, descending
    n_best = 0
    for o in range(m):
        c = order[o]
        if bound[c] <= min_coverage:
            break
        if n_best >= max_keep and bound[c] < best[max_keep - 1]:
            break
        p = cand[c]
        cy = math.cos(yaws[c])
        sn = math.sin(yaws[c])
        count = 0
        for n in range(pts.shape[0]):
            if _in_frustum(p, cy, sn, pts[n], min_range, max_range, tan_h, tan_v, all_round) and \
                    not _ray_blocked(state, nx, ny, nz, origin, res, p, pts_idx[n], unknown_blocks):
                count += 1
        cover[c] = count
        # insert into the descending list of the best exact coverages
        pos = min(n_best, max_keep)
        while pos > 0 and best[pos - 1] < count:
            if pos < max_keep:
                best[pos] = best[pos - 1]
            pos -= 1
        if pos < max_keep:
            best[pos] = count
        n_best = min(n_best + 1, max_keep)
    return yaws, cover


@njit(cache=True, nogil=True)
def unknown_in_view(grid, cand, yaws, fan):
    """Unknown voxels each candidate's camera would look into: FALCON's second test of its
    viewpoints (frontier_finder.cpp ``sampleViewpoints``, the z-score cut). From candidate ``c``
    (``cand`` (M, 3)) at yaw ``yaws[c]``, a ray to every point of ``fan`` (F, 3: body frame, x
    ahead, y left, z up; FALCON's ``cam_fov_voxels_`` on the frustum's far plane) counts the
    UNKNOWN voxels it passes, up to the first OCCUPIED one or the map's edge; a voxel on two rays
    counts twice, as FALCON's list of them does. ``grid = (state, nx, ny, nz, origin, resolution)``."""
    state, nx, ny, nz, origin, res = grid
    m = cand.shape[0]
    counts = np.zeros(m, dtype=np.int64)
    for c in range(m):
        p = cand[c]
        cy = math.cos(yaws[c])
        sn = math.sin(yaws[c])
        ci0 = int(math.floor((p[0] - origin[0]) / res))
        cj0 = int(math.floor((p[1] - origin[1]) / res))
        ck0 = int(math.floor((p[2] - origin[2]) / res))
        for f in range(fan.shape[0]):
            dx = cy * fan[f, 0] - sn * fan[f, 1]
            dy = sn * fan[f, 0] + cy * fan[f, 1]
            dz = fan[f, 2]
            ci, cj, ck = ci0, cj0, ck0
            si, mi, di = _axis_setup(p[0], origin[0], res, ci, dx)
            sj, mj, dj = _axis_setup(p[1], origin[1], res, cj, dy)
            sk, mk, dk = _axis_setup(p[2], origin[2], res, ck, dz)
            while True:
                if mi <= mj and mi <= mk:
                    if mi > 1.0:
                        break
                    ci += si
                    mi += di
                elif mj <= mk:
                    if mj > 1.0:
                        break
                    cj += sj
                    mj += dj
                else:
                    if mk > 1.0:
                        break
                    ck += sk
                    mk += dk
                if ci < 0 or ci >= nx or cj < 0 or cj >= ny or ck < 0 or ck >= nz:
                    break
                v = state[(ci * ny + cj) * nz + ck]
                if v == OCCUPIED:
                    break
                if v == UNKNOWN:
                    counts[c] += 1
    return counts


def downsample_flat(cells, nx, ny, nz, factor):
    """One cell per ``factor``^3 block of the grid: the member nearest the block's centroid
    (lowest flat index on ties). Returns the picks, sorted. The blocks' keys and their stable
    order come from numpy; :func:`_block_picks` scans the blocks."""
    cells = np.ascontiguousarray(cells, dtype=np.int64)
    kk = cells % nz
    jj = (cells // nz) % ny
    ii = cells // (ny * nz)
    nby = (ny + factor - 1) // factor
    nbz = (nz + factor - 1) // factor
    key = ((ii // factor) * nby + jj // factor) * nbz + kk // factor
    order = np.argsort(key, kind="stable")
    return np.sort(_block_picks(cells, ii, jj, kk, key, order))


@njit(cache=True, nogil=True)
def _block_picks(cells, ii, jj, kk, key, order):
    """The pick of every block: ``order`` sorts the cells by block ``key`` (stably)."""
    n = cells.size
    picks = np.empty(n, dtype=np.int64)
    n_picks = 0
    start = 0
    while start < n:
        stop = start
        while stop < n and key[order[stop]] == key[order[start]]:
            stop += 1
        ci = 0.0
        cj = 0.0
        ck = 0.0
        for a in range(start, stop):
            ci += ii[order[a]]
            cj += jj[order[a]]
            ck += kk[order[a]]
        cnt = stop - start
        ci /= cnt
        cj /= cnt
        ck /= cnt
        best = -1
        best_d = np.inf
        for a in range(start, stop):
            o = order[a]
            d = (ii[o] - ci) ** 2 + (jj[o] - cj) ** 2 + (kk[o] - ck) ** 2
            if d < best_d - 1e-12 or (abs(d - best_d) <= 1e-12 and cells[o] < cells[best]):
                best_d = d
                best = o
        picks[n_picks] = cells[best]
        n_picks += 1
        start = stop
    return picks[:n_picks]
