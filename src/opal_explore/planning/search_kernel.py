"""The compiled search: Dijkstra or A* over enterable voxels (``planning/space.py``) on a Dial
bucket queue, and the buffers' reset and path trace.

The queue is a Dial bucket queue: integer edge weights ``1000/1414/1732`` (per voxel step) select
the bucket, so push, decrease-key and pop are O(1); the reported lengths are float sums of the
exact edge lengths along the chosen parents (the integer rounding changes which of two
near-equal paths wins by at most 0.02 %, never a reported length). Measured about 6x faster than
a binary heap with lazy deletion in numba (full Dijkstra over 1.2 M voxels: 120 vs 730 ms).

The kernel spends ~40-45 ns per settled voxel on a decision search (benchmarks/search_speed.py):
one int32 read per neighbour decides skip or relax, and the queue never unlinks. Memory traffic
per neighbour is one int32 (``key``: fresh, done or the open key). A fresh voxel's
state/blocked/band are read once, and a non-enterable one is marked done. A relaxation writes
``key`` and ``pdir`` (the neighbour index of the parent); ``dist`` and ``parent`` follow when the
voxel is settled, summed exactly as if written at relaxation. The queue keeps one pool entry per
push (voxel, next entry of its bucket; freed entries are reused LIFO). A decrease-key pushes a
new entry and leaves the old one stale: it pops only after its voxel is done and is skipped, so
live entries pop in the order an unlink would give, without touching the neighbours in the
bucket list.

:func:`grid_search`'s pieces are ``forceinline`` kernels compiled without reference counting
(``_nrt=False``): LLVM inlines them, so the split costs nothing. With reference counting, every
call that unpacks the buffers' tuples counts references to each array, and the search ran about
3x slower (the searches of benchmarks/search_speed.py); the pool's compaction, which allocates,
is therefore called by :func:`grid_search` itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from opal_explore.planning.space import enterable

# flag bits of the search buffers (what a DistanceField reads); the kernel's own state lives in
# ``key``: KEY_FRESH = not seen in this search, KEY_DONE = settled, beyond the bound or not
# enterable, else open with that key. One int32 read per neighbour decides "skip or relax".
CLOSED = np.uint8(2)
TARGET = np.uint8(4)
BEYOND = np.uint8(8)  # popped with a float length beyond max_length_m: not settled, not expanded

W1, W2, W3 = 1000, 1414, 1732  # integer edge weights per voxel step (axis, face diag, cube diag)
N_BUCKETS = 4096  # power of two > the largest key step (A*: 2 * W3)
INT_MAX = 2**31 - 1
KEY_FRESH = INT_MAX
KEY_DONE = -1
# The group stop waits until the search radius exceeds a group's best cost by a margin: float32
# sums of n edge lengths can fall short of the exact length (>= the integer-key bound) by up to
# n * 2**-24 of it. An exactness margin, not a knob: it costs a few voxels of search radius.
_GROUP_TOL_M = 1e-3
_GROUP_TOL_REL = 1e-4
_F32_REL_PER_STEP = 1.2e-7  # 2 * 2**-24


@njit(cache=True, nogil=True, forceinline=True)
def octile_key(di: int, dj: int, dk: int) -> int:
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
    return W3 * c + W2 * (b - c) + W1 * (a - b)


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
                wi[c] = W1 if n == 1 else (W2 if n == 2 else W3)
                wf[c] = res * math.sqrt(n)
                c += 1
    return off, wi, wf


@njit(cache=True, nogil=True)
def compact(ent_vox, ent_next, head, key, ny, nz, astar, gi, gj, gk):
    """Drop stale entries from every bucket, keeping the order of the live ones; returns the
    number of entries left (they fill the pool from 0). Runs only when the pool is full, which
    takes more queue entries at once than the grid has voxels."""
    mask = N_BUCKETS - 1
    nyz = ny * nz
    live = np.empty(ent_vox.shape[0], np.int32)
    firsts = np.zeros(N_BUCKETS, np.int64)
    counts = np.zeros(N_BUCKETS, np.int64)
    n = 0
    for b in range(N_BUCKETS):
        firsts[b] = n
        e = head[b]
        while e >= 0:
            v = ent_vox[e]
            kv = key[v]
            if kv != KEY_DONE:
                h = 0
                if astar:
                    h = octile_key(v // nyz - gi, (v // nz) % ny - gj, v % nz - gk)
                if ((kv + h) & mask) == b:  # the entry of v's current key, not an older one
                    live[n] = v
                    n += 1
            e = ent_next[e]
        counts[b] = n - firsts[b]
    for b in range(N_BUCKETS):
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


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def _group_stop(targets, u, du, n_unseen, max_key, res):
    """A settled TARGET voxel ``u`` (length ``du``) lowers its groups' best costs; once every
    group has one, returns the key past which no unsettled target can lower any (else
    ``max_key``), with the count of groups still without a settled target."""
    _, t_vox, t_ptr, t_group, t_slack, group_best, n_groups = targets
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
        # every unsettled voxel has key >= the popped key, so float length >= key / key_per_m
        # less float32 rounding (within tol): once that exceeds bmax, no unsettled target can
        # lower any group's best
        tol = _GROUP_TOL_M + bmax * max(_GROUP_TOL_REL, _F32_REL_PER_STEP * bmax / res)
        stop = int(math.floor((bmax + tol) * (W1 / res))) + 1
        if stop - 1 < max_key:
            max_key = stop - 1
    return n_unseen, max_key


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def _drops(key, u, ku, ui, uj, uk, nx, ny, nz, table, cand):
    """Pass 1 of an expansion, branch-free: the neighbours of ``u`` whose key would drop (one
    int32 read each; done voxels hold KEY_DONE, fresh ones KEY_FRESH) into ``cand``; returns
    their count. Unsigned indices (offsets wrap modulo 2**64) spare numba's negative-index
    fix-up. A voxel on the grid border (rare: the band keeps traversable voxels off it unless the
    clearance is below half a voxel) also drops the neighbours outside the grid."""
    oi, oj, ok, of, ofu, wi, _ = table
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
    return n_cand


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def _relax(space, work, table, cand, t0, pending, n_cand, u, ku, uijk, start_ijk, esc_r2, astar, goal_ijk,
           counts):
    """Pass 2 of an expansion: relax the neighbours ``cand[t0:n_cand]`` of ``u``, in neighbour
    order (each one's test is unaffected by the others). A voxel seen for the first time is
    entered when it is enterable, else marked done. Each push takes a freed pool entry, else a
    fresh one; when the pool is full it returns early, ``(t, True, counts)`` with ``t`` the
    neighbour whose key is already set and whose push is ``pending``: the caller compacts the
    pool (:func:`compact` allocates, which this kernel, free of reference counting, may not) and
    calls again from there. ``counts`` = ``(n_touched, free, n_bump, n_ent)``."""
    _, key, pdir, _, _, ent_vox, ent_next, head, touched = work
    oi, oj, ok, _, ofu, wi, _ = table
    n_touched, free, n_bump, n_ent = counts
    mask = N_BUCKETS - 1
    uu = np.uint64(u)
    for t in range(t0, n_cand):
        c = cand[t]
        v = uu + ofu[c]
        kv = ku + wi[c]
        vi = uijk[0] + oi[c]
        vj = uijk[1] + oj[c]
        vk = uijk[2] + ok[c]
        if not pending:
            if key[v] == KEY_FRESH:
                touched[n_touched] = v
                n_touched += 1
                if not enterable(space, v, vi, vj, vk, start_ijk[0], start_ijk[1], start_ijk[2], esc_r2):
                    key[v] = KEY_DONE
                    continue
            key[v] = kv
            pdir[v] = c
            if free < 0 and n_bump == ent_vox.shape[0]:
                return t, True, (n_touched, free, n_bump, n_ent)
        pending = False
        if free >= 0:  # a freed entry, else a fresh one
            e = free
            free = ent_next[e]
        else:
            e = n_bump
            n_bump += 1
        bv = kv
        if astar:
            bv += octile_key(vi - goal_ijk[0], vj - goal_ijk[1], vk - goal_ijk[2])
        bv &= mask
        ent_vox[e] = v
        ent_next[e] = head[bv]
        head[bv] = e
        n_ent += 1
    return n_cand, False, (n_touched, free, n_bump, n_ent)


@njit(cache=True, nogil=True)
def grid_search(space, start, esc_r2, goal, max_key, max_len, res, work, n_touched, targets):
    """Dijkstra (goal < 0) or A* to ``goal`` over enterable voxels; bucket queue.

    Returns ``(n_touched, n_settled, goal_reached)``. Settled voxels carry the CLOSED flag,
    their float length in ``dist`` and their predecessor in ``parent``. Dijkstra stops when a
    popped key exceeds ``max_key``, after ``n_targets`` TARGET voxels were settled
    (``n_targets <= 0``: no early stop), or once every target group is resolved
    (``n_groups > 0``; see ``GridPlanner.distance_field``).

    How the queue and the buffers are used: the module docstring.
    """
    nx, ny, nz = space[2], space[3], space[4]
    flags, key, pdir, dist, parent, ent_vox, ent_next, head, touched = work
    n_targets, n_groups = targets[0], targets[6]
    off, wi, wf = _neighbour_table(ny, nz, res)
    of = off[:, 3].copy()
    table = (off[:, 0].copy(), off[:, 1].copy(), off[:, 2].copy(), of, of.view(np.uint64), wi, wf)
    nyz = ny * nz
    mask = N_BUCKETS - 1
    inv_nyz = 1.0 / nyz
    inv_nz = 1.0 / nz
    cand = np.empty(26, np.int64)
    start_ijk = (start // nyz, (start // nz) % ny, start % nz)
    astar = goal >= 0
    goal_ijk = (goal // nyz, (goal // nz) % ny, goal % nz) if astar else (np.int64(0), np.int64(0), np.int64(0))
    n_unseen = n_groups  # groups without a settled target yet

    for b in range(N_BUCKETS):
        head[b] = -1
    touched[n_touched] = start
    n_touched += 1
    key[start] = 0
    pdir[start] = 255
    cur = octile_key(start_ijk[0] - goal_ijk[0], start_ijk[1] - goal_ijk[1], start_ijk[2] - goal_ijk[2]) if astar else 0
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
        if ku == KEY_DONE:
            continue  # stale entry of a decreased key
        key[u] = KEY_DONE
        pd = pdir[u]
        if pd == 255:
            p = -1
            du = np.float32(0.0)
        else:
            p = u - of[pd]
            du = dist[p] + wf[pd]
        if not astar and du > max_len:
            # integer key within the slack, float length beyond the bound: not settled
            flags[u] |= BEYOND
            continue
        fu = flags[u]
        flags[u] = fu | CLOSED
        dist[u] = du
        parent[u] = p
        n_settled += 1
        if astar:
            if u == goal:
                reached = True
                break
        elif (fu & TARGET) != 0:
            if n_groups > 0:
                n_unseen, max_key = _group_stop(targets, u, du, n_unseen, max_key, res)
            n_targets -= 1
            if n_targets == 0:
                break
        ui, r = _divmod(u, nyz, inv_nyz)
        uj, uk = _divmod(r, nz, inv_nz)
        n_cand = _drops(key, u, ku, ui, uj, uk, nx, ny, nz, table, cand)
        t, full = 0, False
        while True:
            t, full, counts = _relax(space, work, table, cand, t, full, n_cand, u, ku, (ui, uj, uk),
                                     start_ijk, esc_r2, astar, goal_ijk, (n_touched, free, n_bump, n_ent))
            n_touched, free, n_bump, n_ent = counts
            if not full:
                break
            n_bump = compact(ent_vox, ent_next, head, key, ny, nz, astar, goal_ijk[0], goal_ijk[1], goal_ijk[2])
            n_ent = n_bump
            if n_bump == ent_vox.shape[0]:
                raise RuntimeError("search queue pool too small for the open voxels")
    return n_touched, n_settled, reached


@njit(cache=True, nogil=True)
def reset(flags, key, touched, n_touched, targets):
    """Forget the previous search: keys of the voxels it saw, flags of those and its targets."""
    for t in range(n_touched):
        v = touched[t]
        flags[v] = 0
        key[v] = KEY_FRESH
    for t in range(targets.shape[0]):
        flags[targets[t]] = 0


@njit(cache=True, nogil=True)
def trace(parent, target):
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
