"""Grid search on the robot's map: Dijkstra distance fields, A* and line-of-sight shortcuts.

Search runs over *traversable* voxels of an ``OccupancyMap`` (FREE, ``blocked == 0`` and in the
flight band), 26-connected, with edge lengths ``res * {1, sqrt2, sqrt3}``. Traversability is read
on the fly from ``state``/``blocked``/the band inside the kernels (no per-search mask). The start
voxel is always allowed, and so are FREE voxels within ``escape_radius_m`` of it, so that a drone
that drifted into the clearance margin can leave it.

The queue is a Dial bucket queue: integer edge weights ``1000/1414/1732`` (per voxel step) select
the bucket, so push, decrease-key and pop are O(1); the reported lengths are float sums of the
exact edge lengths along the chosen parents (the integer rounding changes which of two
near-equal paths wins by at most 0.02 %, never a reported length). Measured about 6x faster than
a binary heap with lazy deletion in numba (full Dijkstra over 1.2 M voxels: 120 vs 730 ms).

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
from opal_explore.mapping.occupancy import FREE

# flag bits of the search buffers
_OPEN = np.uint8(1)
_CLOSED = np.uint8(2)
_TARGET = np.uint8(4)
_BEYOND = np.uint8(8)  # popped with a float length beyond max_length_m: not settled, not expanded
_DONE = np.uint8(10)  # CLOSED | BEYOND

_W1, _W2, _W3 = 1000, 1414, 1732  # integer edge weights per voxel step (axis, face diag, cube diag)
_N_BUCKETS = 4096  # power of two > the largest key step (A*: 2 * _W3)
_INT_MAX = 2**31 - 1


# ---------------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True)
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
def _grid_search(state, blocked, nx, ny, nz, band_lo, band_hi, start, esc_r2, goal,
                 max_key, max_len, res, flags, key, dist, parent, nxt, prv, head,
                 touched, n_touched, n_targets):
    """Dijkstra (goal < 0) or A* to ``goal`` over traversable voxels; bucket queue.

    Returns ``(n_touched, n_settled, goal_reached)``. Settled voxels carry the CLOSED flag,
    their float length in ``dist`` and their predecessor in ``parent``. Dijkstra stops when a
    popped key exceeds ``max_key`` or after ``n_targets`` TARGET voxels were settled
    (``n_targets <= 0``: no early stop).
    """
    off, wi, wf = _neighbour_table(ny, nz, res)
    oi = off[:, 0].copy()
    oj = off[:, 1].copy()
    ok = off[:, 2].copy()
    of = off[:, 3].copy()
    nyz = ny * nz
    mask = _N_BUCKETS - 1
    lo0, lo1, lo2 = band_lo[0], band_lo[1], band_lo[2]
    hi0, hi1, hi2 = band_hi[0], band_hi[1], band_hi[2]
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

    esc_outer = (math.sqrt(esc_r2) + 1.0) ** 2  # beyond this, no neighbour is in the escape zone
    for b in range(_N_BUCKETS):
        head[b] = -1
    flags[start] |= _OPEN
    key[start] = 0
    dist[start] = 0.0
    parent[start] = -1
    touched[n_touched] = start
    n_touched += 1
    cur = _octile_key(si - gi, sj - gj, sk - gk) if astar else 0
    nxt[start] = -1
    prv[start] = -1
    head[cur & mask] = start
    n_open = 1
    n_settled = 0
    reached = False

    while n_open > 0:
        while head[cur & mask] == -1:
            cur += 1
        if cur > max_key:
            break
        b = cur & mask
        u = head[b]
        # pop u (head of its bucket)
        nu = nxt[u]
        head[b] = nu
        if nu >= 0:
            prv[nu] = -1
        n_open -= 1
        if not astar and dist[u] > max_len:
            # integer key within the slack, float length beyond the bound: not settled
            flags[u] = (flags[u] & ~_OPEN) | _BEYOND
            continue
        flags[u] = (flags[u] & ~_OPEN) | _CLOSED
        n_settled += 1
        if astar:
            if u == goal:
                reached = True
                break
        elif (flags[u] & _TARGET) != 0:
            n_targets -= 1
            if n_targets == 0:
                break
        ui = u // nyz
        uj = (u // nz) % ny
        uk = u % nz
        ku = key[u]
        du = dist[u]
        # fast path: u strictly inside the band (so are its neighbours) and clear of the escape
        # zone; the slow path checks the grid bounds, the band and the escape zone per neighbour
        ei = ui - si
        ej = uj - sj
        ek = uk - sk
        inner = (lo0 < ui < hi0 and lo1 < uj < hi1 and lo2 < uk < hi2
                 and ei * ei + ej * ej + ek * ek > esc_outer)
        if inner:
            for c in range(26):
                v = u + of[c]
                fv = flags[v]
                if (fv & _DONE) != 0 or state[v] != FREE or blocked[v] != 0:
                    continue
                kv = ku + wi[c]
                hv = 0
                if astar:
                    hv = _octile_key(ui + oi[c] - gi, uj + oj[c] - gj, uk + ok[c] - gk)
                if (fv & _OPEN) != 0 and kv >= key[v]:
                    continue
                if (fv & _OPEN) != 0:
                    # decrease-key: unlink v from its bucket
                    pv = prv[v]
                    nv = nxt[v]
                    if pv >= 0:
                        nxt[pv] = nv
                    else:
                        head[(key[v] + hv) & mask] = nv
                    if nv >= 0:
                        prv[nv] = pv
                else:
                    if fv == 0:
                        touched[n_touched] = v
                        n_touched += 1
                    flags[v] = fv | _OPEN
                    n_open += 1
                key[v] = kv
                dist[v] = du + wf[c]
                parent[v] = u
                bv = (kv + hv) & mask
                hd = head[bv]
                nxt[v] = hd
                prv[v] = -1
                if hd >= 0:
                    prv[hd] = v
                head[bv] = v
        else:
            for c in range(26):
                vi = ui + oi[c]
                vj = uj + oj[c]
                vk = uk + ok[c]
                if vi < 0 or vi >= nx or vj < 0 or vj >= ny or vk < 0 or vk >= nz:
                    continue
                v = u + of[c]
                fv = flags[v]
                if (fv & _DONE) != 0 or state[v] != FREE:
                    continue
                if blocked[v] != 0 or not (lo0 <= vi <= hi0 and lo1 <= vj <= hi1
                                           and lo2 <= vk <= hi2):
                    ei = vi - si
                    ej = vj - sj
                    ek = vk - sk
                    if ei * ei + ej * ej + ek * ek > esc_r2:
                        continue  # not traversable and not in the escape zone
                kv = ku + wi[c]
                hv = 0
                if astar:
                    hv = _octile_key(vi - gi, vj - gj, vk - gk)
                if (fv & _OPEN) != 0 and kv >= key[v]:
                    continue
                if (fv & _OPEN) != 0:
                    # decrease-key: unlink v from its bucket
                    pv = prv[v]
                    nv = nxt[v]
                    if pv >= 0:
                        nxt[pv] = nv
                    else:
                        head[(key[v] + hv) & mask] = nv
                    if nv >= 0:
                        prv[nv] = pv
                else:
                    if fv == 0:
                        touched[n_touched] = v
                        n_touched += 1
                    flags[v] = fv | _OPEN
                    n_open += 1
                key[v] = kv
                dist[v] = du + wf[c]
                parent[v] = u
                bv = (kv + hv) & mask
                hd = head[bv]
                nxt[v] = hd
                prv[v] = -1
                if hd >= 0:
                    prv[hd] = v
                head[bv] = v
    return n_touched, n_settled, reached


@njit(cache=True, nogil=True)
def _reset(flags, touched, n_touched):
    for t in range(n_touched):
        flags[touched[t]] = 0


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


@njit(cache=True, nogil=True)
def _voxel_ok(state, blocked, ny, nz, band_lo, band_hi, i, j, k, si, sj, sk, esc_r2):
    """Traversable, or a FREE voxel of the escape zone around (si, sj, sk), or the start.
    (i, j, k) must lie in the grid."""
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
    return ei * ei + ej * ej + ek * ek <= esc_r2


@njit(cache=True, nogil=True)
def _segment_free(state, blocked, nx, ny, nz, band_lo, band_hi, origin, res, p0, p1,
                  si, sj, sk, esc_r2):
    """3D DDA from p0 to p1: True when every voxel the segment passes is allowed.

    At exact ties (the segment crosses an edge or a corner) every voxel around the crossing is
    checked, so that no corner is cut through a non-traversable voxel.
    """
    cur = np.empty(3, np.int64)
    last = np.empty(3, np.int64)
    step = np.zeros(3, np.int64)
    tmax = np.full(3, np.inf)
    tdelta = np.full(3, np.inf)
    d = p1 - p0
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
    if not _voxel_ok(state, blocked, ny, nz, band_lo, band_hi, cur[0], cur[1], cur[2],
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
                if not _voxel_ok(state, blocked, ny, nz, band_lo, band_hi, ci, cj, ck,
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
        if not _voxel_ok(state, blocked, ny, nz, band_lo, band_hi, cur[0], cur[1], cur[2],
                         si, sj, sk, esc_r2):
            return False
    return True


@njit(cache=True, nogil=True)
def _shortcut(state, blocked, nx, ny, nz, band_lo, band_hi, origin, res, path, esc_r2):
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
        if j > anchor + 1 and not _segment_free(state, blocked, nx, ny, nz, band_lo, band_hi,
                                                origin, res, path[anchor], path[j],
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


def _escape_r2(escape_radius_m: float, res: float) -> float:
    if not (escape_radius_m >= 0 and math.isfinite(escape_radius_m)):
        raise OpalInputError(f"escape_radius_m must be a non-negative number, got {escape_radius_m!r}")
    return (escape_radius_m / res) ** 2 + 1e-9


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
    (~25 bytes per grid voxel). One search at a time: not to be shared between threads."""

    def __init__(self, grid: GridSpec):
        self.grid = grid
        n = grid.size
        if n >= _INT_MAX:
            raise OpalInputError(f"grid of {n} voxels is too large for the planner (int32 indices)")
        self._flags = np.zeros(n, dtype=np.uint8)
        self._key = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float32)
        self._parent = np.zeros(n, dtype=np.int32)
        self._nxt = np.zeros(n, dtype=np.int32)
        self._prv = np.zeros(n, dtype=np.int32)
        self._head = np.full(_N_BUCKETS, -1, dtype=np.int32)
        self._touched = np.zeros(n + 1, dtype=np.int32)  # + the start, listed again if a target
        self._n_touched = 0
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
        _reset(self._flags, self._touched, self._n_touched)
        self._n_touched = 0
        self._generation += 1
        return _map_arrays(omap)

    def _run(self, omap, start: int, goal: int, max_key: int, max_len: float, esc_r2: float,
             n_targets: int) -> tuple[int, bool]:
        grid, state, blocked, band_lo, band_hi = _map_arrays(omap)
        nx, ny, nz = grid.shape
        n_t, n_settled, reached = _grid_search(
            state, blocked, nx, ny, nz, band_lo, band_hi, np.int64(start), esc_r2, np.int64(goal),
            np.int64(max_key), max_len, float(grid.resolution), self._flags, self._key,
            self._dist, self._parent, self._nxt, self._prv, self._head, self._touched,
            np.int64(self._n_touched), np.int64(n_targets))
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
                       escape_radius_m: float = PlannerConfig.escape_radius_m) -> DistanceField:
        """Dijkstra from the voxel of ``start_xyz`` over traversable voxels.

        Stops once lengths exceed ``max_length_m`` or when every reachable voxel among
        ``targets`` (flat indices) is settled. The field is valid until the next search.
        """
        self._begin(omap)
        grid = self.grid
        start = self._start_flat(start_xyz)
        esc_r2 = _escape_r2(escape_radius_m, grid.resolution)
        max_key, max_len = self._max_key(max_length_m, grid.resolution)
        n_targets = 0
        if targets is not None:
            t = np.unique(np.asarray(targets, dtype=np.int64).reshape(-1))
            t = t[(t >= 0) & (t < grid.size)]
            t = t[self._allowed(omap, start, t, esc_r2)]  # the others can never be settled
            if t.size == 0:
                n_targets = -1  # nothing reachable to wait for: settle only the start
                max_key, max_len = 0, 0.0
            else:
                fresh = t[self._flags[t] == 0]
                self._flags[t] |= _TARGET
                self._touched[self._n_touched:self._n_touched + fresh.size] = fresh
                self._n_touched += fresh.size
                n_targets = int(t.size)
        n_settled, _ = self._run(omap, start, -1, max_key, max_len, esc_r2, n_targets)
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
        return trav | esc | (flat == start)

    def search(self, omap, start_xyz, goal_xyz, max_length_m: float | None = None,
               escape_radius_m: float = PlannerConfig.escape_radius_m) -> np.ndarray | None:
        """A* (octile-3D heuristic) to the voxel of ``goal_xyz``: world waypoints (N, 3), voxel
        centres start -> goal, or None when the goal is unreachable (or farther than
        ``max_length_m``)."""
        self._begin(omap)
        grid = self.grid
        start = self._start_flat(start_xyz)
        esc_r2 = _escape_r2(escape_radius_m, grid.resolution)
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
    a = np.asarray(p0, dtype=np.float64).reshape(3)
    b = np.asarray(p1, dtype=np.float64).reshape(3)
    c = a if escape_center is None else np.asarray(escape_center, dtype=np.float64).reshape(3)
    s = grid.index_of(c)[0]
    return bool(_segment_free(state, blocked, nx, ny, nz, band_lo, band_hi, grid.origin_array,
                              float(grid.resolution), a, b, s[0], s[1], s[2],
                              _escape_r2(escape_radius_m, grid.resolution)))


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
    keep = _shortcut(state, blocked, nx, ny, nz, band_lo, band_hi, grid.origin_array,
                     float(grid.resolution), p, _escape_r2(escape_radius_m, grid.resolution))
    return p[keep]
