"""Grid search on the robot's map: Dijkstra distance fields, A* and line-of-sight shortcuts.

Search runs over *traversable* voxels of an ``OccupancyMap`` (FREE, ``blocked == 0`` and in the
flight band), 26-connected, with edge lengths ``res * {1, sqrt2, sqrt3}``. Traversability is read
from ``state``/``blocked``/the band inside the kernel, once per voxel and search, when the voxel
is first seen (no per-search mask). The start voxel is always allowed, and so are FREE voxels
within ``escape_radius_m`` of it with no OCCUPIED voxel among their 26 neighbours (so that the
drone's body never touches a known obstacle there), so that a drone that drifted into the
clearance margin can leave it.

The queue is a Dial bucket queue: integer edge weights ``1000/1414/1732`` (per voxel step) select
the bucket, so push, decrease-key and pop are O(1); the reported lengths are float sums of the
exact edge lengths along the chosen parents (the integer rounding changes which of two
near-equal paths wins by at most 0.02 %, never a reported length). Measured about 6x faster than
a binary heap with lazy deletion in numba (full Dijkstra over 1.2 M voxels: 120 vs 730 ms).

A decision epoch asks for the best viewpoint of each frontier, not for the whole field: with
target groups (``distance_field(..., groups=, target_slack_m=)``) the search stops as soon as no
group's best cost can still drop, and ``best_per_group`` reads the result (exact; on
complex_office the median decision search settles ~35 % fewer voxels). The kernel spends
~40-45 ns per settled voxel there (benchmarks/search_speed.py; was 70-75): one int32 read per
neighbour decides skip or relax, and the queue never unlinks.

``GridPlanner`` owns the buffers (sized ``grid.size``) and resets only the voxels the previous
search touched, so a small search on a big grid costs little.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from opal_explore.config import PlannerConfig
from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED

# flag bits of the search buffers (what a DistanceField reads); the kernel's own state lives in
# ``key``: _KEY_FRESH = not seen in this search, _KEY_DONE = settled, beyond the bound or not
# enterable, else open with that key. One int32 read per neighbour decides "skip or relax".
_CLOSED = np.uint8(2)
_TARGET = np.uint8(4)
_BEYOND = np.uint8(8)  # popped with a float length beyond max_length_m: not settled, not expanded

_W1, _W2, _W3 = 1000, 1414, 1732  # integer edge weights per voxel step (axis, face diag, cube diag)
_N_BUCKETS = 4096  # power of two > the largest key step (A*: 2 * _W3)
_INT_MAX = 2**31 - 1
_KEY_FRESH = _INT_MAX
_KEY_DONE = -1
# The group stop waits until the search radius exceeds a group's best cost by a margin: float32
# sums of n edge lengths can fall short of the exact length (>= the integer-key bound) by up to
# n * 2**-24 of it. An exactness margin, not a knob: it costs a few voxels of search radius.
_GROUP_TOL_M = 1e-3
_GROUP_TOL_REL = 1e-4
_F32_REL_PER_STEP = 1.2e-7  # 2 * 2**-24


# ---------------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, forceinline=True)
def _octile_key(di: int, dj: int, dk: int) -> int:
    """Integer 26-connected distance on an empty grid (the A* heuristic: consistent, exact)."""
    a = abs(di)
    b = abs(dj)
    c = abs(dk)
    if a < b:
        a, b = b, a
    if b < c:
        b, c = c, b
    if a < b:
        a, b = b, a
    return _W3 * c + _W2 * (b - c) + _W1 * (a - b)


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _neighbour_table(ny, nz, res):
    """The 26 neighbour offsets (di, dj, dk, flat), integer and float edge lengths."""
    off = np.empty((26, 4), np.int64)
    wi = np.empty(26, np.int64)
    wf = np.empty(26, np.float32)
    c = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                n = abs(di) + abs(dj) + abs(dk)
                if n == 0:
                    continue
                off[c, 0] = di
                off[c, 1] = dj
                off[c, 2] = dk
                off[c, 3] = (di * ny + dj) * nz + dk
                wi[c] = _W1 if n == 1 else (_W2 if n == 2 else _W3)
                wf[c] = res * math.sqrt(n)
                c += 1
    return off, wi, wf


@njit(cache=True, nogil=True)
def _compact(ent_vox, ent_next, head, key, ny, nz, astar, gi, gj, gk):
    """Drop stale entries from every bucket, keeping the order of the live ones; returns the
    number of entries left (they fill the pool from 0). Runs only when the pool is full, which
    takes more queue entries at once than the grid has voxels."""
    mask = _N_BUCKETS - 1
    nyz = ny * nz
    live = np.empty(ent_vox.shape[0], np.int32)
    firsts = np.zeros(_N_BUCKETS, np.int64)
    counts = np.zeros(_N_BUCKETS, np.int64)
    n = 0
    for b in range(_N_BUCKETS):
        firsts[b] = n
        e = head[b]
        while e >= 0:
            v = ent_vox[e]
            kv = key[v]
            if kv != _KEY_DONE:
                h = 0
                if astar:
                    h = _octile_key(v // nyz - gi, (v // nz) % ny - gj, v % nz - gk)
                if ((kv + h) & mask) == b:  # the entry of v's current key, not an older one
                    live[n] = v
                    n += 1
            e = ent_next[e]
        counts[b] = n - firsts[b]
    for b in range(_N_BUCKETS):
        head[b] = -1
        for e in range(firsts[b] + counts[b] - 1, firsts[b] - 1, -1):
            ent_vox[e] = live[e]
            ent_next[e] = head[b]
            head[b] = e
    return n


@njit(cache=True, nogil=True, forceinline=True, no_cpython_wrapper=True)
def _divmod(a, d, inv_d):
    """``(a // d, a % d)`` for ``0 <= a < 2**31``, ``d > 0``: a float reciprocal and one
    correction step instead of an integer division (tens of cycles, two per settled voxel)."""
    q = np.int64(a * inv_d)
    r = a - q * d
    if r < 0:
        q -= 1
        r += d
    elif r >= d:
        q += 1
        r -= d
    return q, r


@njit(cache=True, nogil=True, forceinline=True, no_cpython_wrapper=True)
def _escape_voxel(state, nx, ny, nz, i, j, k):
    """A voxel the escape zone may hold: FREE, inside the box's faces, and none of its 26
    neighbours OCCUPIED, so that the body (radius one voxel) never touches a known obstacle.
    Unknown neighbours are allowed: right above and below the drone the camera never looks
    (its vertical field of view), so a drone in the clearance could not leave otherwise."""
    if not (0 < i < nx - 1 and 0 < j < ny - 1 and 0 < k < nz - 1):
        return False
    if state[(i * ny + j) * nz + k] != FREE:
        return False
    for a in range(i - 1, i + 2):
        for b in range(j - 1, j + 2):
            for c in range(k - 1, k + 2):
                if state[(a * ny + b) * nz + c] == OCCUPIED:
                    return False
    return True


@njit(cache=True, nogil=True)
def _escape_voxels(state, nx, ny, nz, flat, out):
    for t in range(flat.shape[0]):
        v = flat[t]
        k = v % nz
        j = (v // nz) % ny
        i = v // (ny * nz)
        out[t] = _escape_voxel(state, nx, ny, nz, i, j, k)


def escape_voxels(omap, flat) -> np.ndarray:
    """Bool per flat voxel index: may the escape zone hold it (FREE, no OCCUPIED neighbour)."""
    f = np.ascontiguousarray(np.asarray(flat, dtype=np.int64).reshape(-1))
    out = np.zeros(f.shape[0], dtype=np.bool_)
    nx, ny, nz = omap.grid.shape
    _escape_voxels(omap.state, nx, ny, nz, f, out)
    return out


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _position(sorted_vals, v):
    """``np.searchsorted(sorted_vals, v)`` (left), as a plain bisection."""
    lo = 0
    hi = sorted_vals.size
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_vals[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _grid_search(space, start, esc_r2, goal, max_key, max_len, res, work, n_touched, targets):
    """Dijkstra (goal < 0) or A* to ``goal`` over traversable voxels; bucket queue.

    Returns ``(n_touched, n_settled, goal_reached)``. Settled voxels carry the CLOSED flag,
    their float length in ``dist`` and their predecessor in ``parent``. Dijkstra stops when a
    popped key exceeds ``max_key``, after ``n_targets`` TARGET voxels were settled
    (``n_targets <= 0``: no early stop), or once every target group is resolved
    (``n_groups > 0``; see ``GridPlanner.distance_field``).

    Memory traffic per neighbour is one int32 (``key``: fresh, done or the open key). A fresh
    voxel's state/blocked/band are read once, and a non-enterable one is marked done. A
    relaxation writes ``key`` and ``pdir`` (the neighbour index of the parent); ``dist`` and
    ``parent`` follow when the voxel is settled, summed exactly as if written at relaxation.
    The queue keeps one pool entry per push (voxel, next entry of its bucket; freed entries are
    reused LIFO). A decrease-key pushes a new entry and leaves the old one stale: it pops only
    after its voxel is done and is skipped, so live entries pop in the order an unlink would
    give, without touching the neighbours in the bucket list.
    """
    state, blocked, nx, ny, nz, band_lo, band_hi = space
    flags, key, pdir, dist, parent, ent_vox, ent_next, head, touched = work
    n_targets, t_vox, t_ptr, t_group, t_slack, group_best, n_groups = targets
    off, wi, wf = _neighbour_table(ny, nz, res)
    oi = off[:, 0].copy()
    oj = off[:, 1].copy()
    ok = off[:, 2].copy()
    of = off[:, 3].copy()
    ofu = of.view(np.uint64)
    nyz = ny * nz
    mask = _N_BUCKETS - 1
    lo0, lo1, lo2 = band_lo[0], band_lo[1], band_lo[2]
    hi0, hi1, hi2 = band_hi[0], band_hi[1], band_hi[2]
    inv_nyz = 1.0 / nyz
    inv_nz = 1.0 / nz
    cand = np.empty(26, np.int64)
    si = start // nyz
    sj = (start // nz) % ny
    sk = start % nz
    astar = goal >= 0
    gi = 0
    gj = 0
    gk = 0
    if astar:
        gi = goal // nyz
        gj = (goal // nz) % ny
        gk = goal % nz
    key_per_m = _W1 / res
    n_unseen = n_groups  # groups without a settled target yet

    for b in range(_N_BUCKETS):
        head[b] = -1
    touched[n_touched] = start
    n_touched += 1
    key[start] = 0
    pdir[start] = 255
    cur = _octile_key(si - gi, sj - gj, sk - gk) if astar else 0
    ent_vox[0] = start
    ent_next[0] = -1
    head[cur & mask] = 0
    n_bump = 1  # pool entries ever used (the rest are fresh)
    free = -1  # head of the free list
    n_ent = 1  # entries in the buckets, live or stale
    n_settled = 0
    reached = False

    while n_ent > 0:
        while head[cur & mask] == -1:
            cur += 1
        if cur > max_key:
            break
        b = cur & mask
        e = head[b]
        head[b] = ent_next[e]
        ent_next[e] = free
        free = e
        n_ent -= 1
        u = ent_vox[e]
        ku = key[u]
        if ku == _KEY_DONE:
            continue  # stale entry of a decreased key
        key[u] = _KEY_DONE
        pd = pdir[u]
        if pd == 255:
            p = -1
            du = np.float32(0.0)
        else:
            p = u - of[pd]
            du = dist[p] + wf[pd]
        if not astar and du > max_len:
            # integer key within the slack, float length beyond the bound: not settled
            flags[u] |= _BEYOND
            continue
        fu = flags[u]
        flags[u] = fu | _CLOSED
        dist[u] = du
        parent[u] = p
        n_settled += 1
        if astar:
            if u == goal:
                reached = True
                break
        elif (fu & _TARGET) != 0:
            if n_groups > 0:
                t = _position(t_vox, u)
                for q in range(t_ptr[t], t_ptr[t + 1]):
                    g = t_group[q]
                    c = max(np.float64(du), t_slack[q])
                    if c < group_best[g]:
                        if group_best[g] == np.inf:
                            n_unseen -= 1
                        group_best[g] = c
                if n_unseen == 0:
                    bmax = 0.0
                    for g in range(n_groups):
                        bmax = max(bmax, group_best[g])
                    # every unsettled voxel has key >= cur, so float length >= cur / key_per_m
                    # less float32 rounding (within tol): once that exceeds bmax, no unsettled
                    # target can lower any group's best
                    tol = _GROUP_TOL_M + bmax * max(_GROUP_TOL_REL, _F32_REL_PER_STEP * bmax / res)
                    stop = int(math.floor((bmax + tol) * key_per_m)) + 1
                    if stop - 1 < max_key:
                        max_key = stop - 1
            n_targets -= 1
            if n_targets == 0:
                break
        ui, r = _divmod(u, nyz, inv_nyz)
        uj, uk = _divmod(r, nz, inv_nz)
        # pass 1, branch-free: the neighbours whose key would drop (one int32 read each; done
        # voxels hold _KEY_DONE, fresh ones _KEY_FRESH). Unsigned indices (offsets wrap modulo
        # 2**64) spare numba's negative-index fix-up. A voxel on the grid border (rare: the band
        # keeps traversable voxels off it unless the clearance is below half a voxel) also
        # drops the neighbours outside the grid.
        uu = np.uint64(u)
        n_cand = 0
        if 0 < ui < nx - 1 and 0 < uj < ny - 1 and 0 < uk < nz - 1:
            for c in range(26):
                cand[n_cand] = c
                n_cand += ku + wi[c] < key[uu + ofu[c]]
        else:
            for c in range(26):
                vi = ui + oi[c]
                vj = uj + oj[c]
                vk = uk + ok[c]
                if 0 <= vi < nx and 0 <= vj < ny and 0 <= vk < nz and ku + wi[c] < key[u + of[c]]:
                    cand[n_cand] = c
                    n_cand += 1
        # pass 2: relax them, in neighbour order (each one's test is unaffected by the others)
        for t in range(n_cand):
            c = cand[t]
            v = uu + ofu[c]
            kv = ku + wi[c]
            vi = ui + oi[c]
            vj = uj + oj[c]
            vk = uk + ok[c]
            if key[v] == _KEY_FRESH:
                # first sight: FREE and (traversable or in the escape zone), else done
                touched[n_touched] = v
                n_touched += 1
                enter = state[v] == FREE
                if enter and not (blocked[v] == 0 and lo0 <= vi <= hi0 and lo1 <= vj <= hi1
                                  and lo2 <= vk <= hi2):
                    ei = vi - si
                    ej = vj - sj
                    ek = vk - sk
                    enter = (ei * ei + ej * ej + ek * ek <= esc_r2
                             and _escape_voxel(state, nx, ny, nz, vi, vj, vk))
                if not enter:
                    key[v] = _KEY_DONE
                    continue
            key[v] = kv
            pdir[v] = c
            if free >= 0:  # a freed entry, else a fresh one (compacting the pool when full)
                e = free
                free = ent_next[e]
            else:
                if n_bump == ent_vox.shape[0]:
                    n_bump = _compact(ent_vox, ent_next, head, key, ny, nz, astar, gi, gj, gk)
                    n_ent = n_bump
                    if n_bump == ent_vox.shape[0]:
                        raise RuntimeError("search queue pool too small for the open voxels")
                e = n_bump
                n_bump += 1
            bv = kv
            if astar:
                bv += _octile_key(vi - gi, vj - gj, vk - gk)
            bv &= mask
            ent_vox[e] = v
            ent_next[e] = head[bv]
            head[bv] = e
            n_ent += 1
    return n_touched, n_settled, reached


@njit(cache=True, nogil=True)
def _reset(flags, key, touched, n_touched, targets):
    """Forget the previous search: keys of the voxels it saw, flags of those and its targets."""
    for t in range(n_touched):
        v = touched[t]
        flags[v] = 0
        key[v] = _KEY_FRESH
    for t in range(targets.shape[0]):
        flags[targets[t]] = 0


@njit(cache=True, nogil=True)
def _trace(parent, target):
    """Flat indices start -> target by following parents."""
    n = 0
    v = target
    while v >= 0:
        n += 1
        v = parent[v]
    out = np.empty(n, np.int64)
    v = target
    for t in range(n - 1, -1, -1):
        out[t] = v
        v = parent[v]
    return out


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _voxel_ok(space, i, j, k, si, sj, sk, esc_r2):
    """Traversable, or a FREE voxel of the escape zone around (si, sj, sk), or the start.
    (i, j, k) must lie in the grid."""
    state, blocked, nx, ny, nz, band_lo, band_hi = space
    if i == si and j == sj and k == sk:
        return True
    v = (i * ny + j) * nz + k
    if state[v] != FREE:
        return False
    if (blocked[v] == 0 and band_lo[0] <= i <= band_hi[0] and band_lo[1] <= j <= band_hi[1]
            and band_lo[2] <= k <= band_hi[2]):
        return True
    ei = i - si
    ej = j - sj
    ek = k - sk
    return ei * ei + ej * ej + ek * ek <= esc_r2 and _escape_voxel(state, nx, ny, nz, i, j, k)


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
    if not _voxel_ok(space, cur[0], cur[1], cur[2],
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
                if not _voxel_ok(space, ci, cj, ck,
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
        if not _voxel_ok(space, cur[0], cur[1], cur[2],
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


# ---------------------------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------------------------


def _map_arrays(omap):
    grid: GridSpec = omap.grid
    band_lo = np.asarray(omap.band_lo, dtype=np.int64).reshape(3)
    band_hi = np.asarray(omap.band_hi, dtype=np.int64).reshape(3)
    return grid, omap.state, omap.blocked, band_lo, band_hi


def _escape_r2(escape_radius_m: float, res: float, omap=None, centre_flat: int | None = None) -> float:
    """Squared escape radius in voxels. The escape zone exists only for a start that is not
    traversable itself (a drone that drifted inside the clearance): from a traversable start a
    path must stay in traversable space, or it could cut along a wall through the zone."""
    if not (escape_radius_m >= 0 and math.isfinite(escape_radius_m)):
        raise OpalInputError(f"escape_radius_m must be a non-negative number, got {escape_radius_m!r}")
    if omap is not None and centre_flat is not None and bool(omap.traversable_flat(int(centre_flat))):
        return -1.0
    return (escape_radius_m / res) ** 2 + 1e-9


def _group_inputs(n: int, groups, target_slack_m) -> tuple[np.ndarray, np.ndarray]:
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


class _Groups:
    """Kernel inputs of the group stop: the enterable targets sorted by voxel (several may share
    one), ``ptr`` their CSR ranges per distinct voxel ``vox``, compact group ids and slacks, and
    ``best`` (per group, filled by the kernel)."""

    def __init__(self, vox, ptr, group, slack, n_groups: int):
        self.vox, self.ptr, self.group, self.slack = vox, ptr, group, slack
        self.best = np.full(n_groups, np.inf)

    @classmethod
    def build(cls, flat_t: np.ndarray, keep: np.ndarray, groups, target_slack_m) -> _Groups:
        g, y = _group_inputs(flat_t.size, groups, target_slack_m)
        t, g, y = flat_t[keep], g[keep], y[keep]
        order = np.argsort(t, kind="stable")
        t, g, y = t[order], g[order], y[order]
        _, compact = np.unique(g, return_inverse=True)  # groups without an enterable target drop out
        vox, first = np.unique(t, return_index=True)
        ptr = np.append(first, t.size).astype(np.int64)
        return cls(vox.astype(np.int64), ptr, compact.astype(np.int64).reshape(-1), y,
                   int(compact.max()) + 1 if compact.size else 0)


_NO_GROUPS = _Groups(np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64),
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
    g, y = _group_inputs(t.size, groups, target_slack_m)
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
        return (self._flags[flat] & _CLOSED) != 0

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
        return _trace(self._parent, np.int64(flat))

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
        settled = settled[(self._flags[settled] & _CLOSED) != 0]
        closed = np.zeros(self.grid.size, dtype=bool)
        closed[settled] = True
        dist = np.zeros(self.grid.size, dtype=np.float32)
        dist[settled] = self._dist[settled]
        parent = np.full(self.grid.size, -1, dtype=np.int32)
        parent[settled] = self._parent[settled]
        return DistanceField(None, self.grid, self.start_flat, self.n_settled,
                             closed=closed, dist=dist, parent=parent)


class GridPlanner:
    """Dijkstra and A* over an OccupancyMap's traversable voxels, with reusable buffers
    (~26 bytes per grid voxel). One search at a time: not to be shared between threads."""

    def __init__(self, grid: GridSpec):
        self.grid = grid
        n = grid.size
        if n >= _INT_MAX - 64:
            raise OpalInputError(f"grid of {n} voxels is too large for the planner (int32 indices)")
        self._flags = np.zeros(n, dtype=np.uint8)
        self._key = np.full(n, _KEY_FRESH, dtype=np.int32)
        self._pdir = np.zeros(n, dtype=np.uint8)
        self._dist = np.zeros(n, dtype=np.float32)
        self._parent = np.zeros(n, dtype=np.int32)
        # queue entries: live ones never outnumber the grid, stale ones are compacted away
        self._ent_vox = np.zeros(n + 32, dtype=np.int32)
        self._ent_next = np.zeros(n + 32, dtype=np.int32)
        self._head = np.full(_N_BUCKETS, -1, dtype=np.int32)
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

    def _begin(self, omap) -> tuple:
        if omap.grid != self.grid:
            raise ValueError("map grid differs from the planner grid")
        _reset(self._flags, self._key, self._touched, self._n_touched, self._targets)
        self._n_touched = 0
        self._targets = np.zeros(0, dtype=np.int64)
        self._generation += 1
        return _map_arrays(omap)

    def _run(self, omap, start: int, goal: int, max_key: int, max_len: float, esc_r2: float,
             n_targets: int, groups: _Groups | None = None) -> tuple[int, bool]:
        grid, state, blocked, band_lo, band_hi = _map_arrays(omap)
        nx, ny, nz = grid.shape
        g = groups if groups is not None else _NO_GROUPS
        n_t, n_settled, reached = _grid_search(
            (state, blocked, nx, ny, nz, band_lo, band_hi), np.int64(start), esc_r2,
            np.int64(goal), np.int64(max_key), max_len, float(grid.resolution),
            (self._flags, self._key, self._pdir, self._dist, self._parent, self._ent_vox,
             self._ent_next, self._head, self._touched), np.int64(self._n_touched),
            (np.int64(n_targets), g.vox, g.ptr, g.group, g.slack, g.best, np.int64(g.best.size)))
        self._n_touched = int(n_t)
        return int(n_settled), bool(reached)

    @staticmethod
    def _max_key(max_length_m: float | None, res: float) -> tuple[int, float]:
        if max_length_m is None or math.isinf(max_length_m):
            return _INT_MAX - 4 * _W3, math.inf
        if not (max_length_m >= 0):
            raise OpalInputError(f"max_length_m must be non-negative, got {max_length_m!r}")
        # integer keys underestimate lengths by < 0.02 %: keep a slack, settle by float length
        k = int(max_length_m / res * _W1 * 1.001) + _W3
        return min(k, _INT_MAX - 4 * _W3), float(max_length_m) + 1e-6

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
        esc_r2 = _escape_r2(escape_radius_m, grid.resolution, omap, start)
        max_key, max_len = self._max_key(max_length_m, grid.resolution)
        n_targets = 0
        spec = None
        if targets is None:
            if groups is not None or target_slack_m is not None:
                raise OpalInputError("groups and target_slack_m need targets")
        else:
            flat_t = np.asarray(targets, dtype=np.int64).reshape(-1)
            keep = (flat_t >= 0) & (flat_t < grid.size)
            keep[keep] = self._allowed(omap, start, flat_t[keep], esc_r2)  # others never settle
            t = np.unique(flat_t[keep])
            if groups is not None:
                spec = _Groups.build(flat_t, keep, groups, target_slack_m)
            elif target_slack_m is not None:
                raise OpalInputError("target_slack_m needs groups")
            if t.size == 0:
                n_targets = -1  # nothing reachable to wait for: settle only the start
                max_key, max_len = 0, 0.0
                spec = None
            else:
                self._flags[t] |= _TARGET
                self._targets = t
                n_targets = int(t.size)
        n_settled, _ = self._run(omap, start, -1, max_key, max_len, esc_r2, n_targets, spec)
        return DistanceField(self, grid, start, n_settled, flags=self._flags, dist=self._dist,
                             parent=self._parent)

    def _allowed(self, omap, start: int, flat: np.ndarray, esc_r2: float) -> np.ndarray:
        """Which flat voxels a search from ``start`` may enter (traversable, escape zone, start)."""
        grid = self.grid
        ijk = grid.unflat(flat)
        lo = np.asarray(omap.band_lo).reshape(3)
        hi = np.asarray(omap.band_hi).reshape(3)
        free = omap.state[flat] == FREE
        trav = free & (omap.blocked[flat] == 0) & np.all((ijk >= lo) & (ijk <= hi), axis=1)
        s = grid.unflat(np.array([start]))[0]
        esc = free & (np.sum((ijk - s) ** 2, axis=1) <= esc_r2)
        if esc.any():
            esc[esc] = escape_voxels(omap, flat[esc])
        return trav | esc | (flat == start)

    def search(self, omap, start_xyz, goal_xyz, max_length_m: float | None = None,
               escape_radius_m: float = PlannerConfig.escape_radius_m) -> np.ndarray | None:
        """A* (octile-3D heuristic) to the voxel of ``goal_xyz``: world waypoints (N, 3), voxel
        centres start -> goal, or None when the goal is unreachable (or farther than
        ``max_length_m``)."""
        self._begin(omap)
        grid = self.grid
        start = self._start_flat(start_xyz)
        esc_r2 = _escape_r2(escape_radius_m, grid.resolution, omap, start)
        g = np.asarray(goal_xyz, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise OpalInputError(f"goal position must be 3 finite numbers, got {goal_xyz!r}")
        gidx = grid.index_of(g)
        if not grid.in_range(gidx)[0]:
            return None
        goal = int(grid.flat(gidx)[0])
        if not self._allowed(omap, start, np.array([goal]), esc_r2)[0]:
            return None
        max_key, max_len = self._max_key(max_length_m, grid.resolution)
        _, reached = self._run(omap, start, goal, max_key, max_len, esc_r2, 0)
        if not reached:
            return None
        if max_length_m is not None and float(self._dist[goal]) > max_len:
            return None
        idx = _trace(self._parent, np.int64(goal))
        return grid.center_of(grid.unflat(idx))


def path_length(path) -> float:
    """Length (m) of a polyline (N, 3)."""
    p = np.asarray(path, dtype=np.float64)
    if p.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def segment_free(omap, p0, p1, escape_center=None,
                 escape_radius_m: float = PlannerConfig.escape_radius_m) -> bool:
    """True when every voxel the segment p0 -> p1 passes is traversable (the voxel of
    ``escape_center``, default p0, and FREE voxels within ``escape_radius_m`` of it excepted)."""
    grid, state, blocked, band_lo, band_hi = _map_arrays(omap)
    nx, ny, nz = grid.shape
    a = np.ascontiguousarray(p0, dtype=np.float64).reshape(3)  # one kernel signature
    b = np.ascontiguousarray(p1, dtype=np.float64).reshape(3)
    c = a if escape_center is None else np.asarray(escape_center, dtype=np.float64).reshape(3)
    s = grid.index_of(c)[0]
    centre = int(grid.flat(s[None, :])[0]) if grid.in_range(s[None, :])[0] else None
    return bool(_segment_free((state, blocked, nx, ny, nz, band_lo, band_hi), grid.origin_array,
                              float(grid.resolution), a, b, s[0], s[1], s[2],
                              _escape_r2(escape_radius_m, grid.resolution, omap, centre)))


def shortcut(omap, path, escape_radius_m: float = PlannerConfig.escape_radius_m) -> np.ndarray:
    """Greedy line-of-sight shortcut of a grid path (N, 3): keeps the first and last points and
    drops every waypoint the segment from the last kept one can see past. A segment is valid
    when every voxel it passes (3D DDA) is traversable, except the escape zone around path[0]."""
    p = np.ascontiguousarray(np.asarray(path, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise OpalInputError(f"path must be an (N, 3) array, got shape {p.shape}")
    if p.shape[0] <= 2:
        return p.copy()
    grid, state, blocked, band_lo, band_hi = _map_arrays(omap)
    nx, ny, nz = grid.shape
    s0 = grid.index_of(p[:1])
    centre = int(grid.flat(s0)[0]) if grid.in_range(s0)[0] else None
    keep = _shortcut((state, blocked, nx, ny, nz, band_lo, band_hi), grid.origin_array,
                     float(grid.resolution), p, _escape_r2(escape_radius_m, grid.resolution, omap, centre))
    return p[keep]
