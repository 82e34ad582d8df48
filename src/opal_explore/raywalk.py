"""Voxel ray walks and column sweeps: what the renderer (``sensing/raycast.py``) and the map
integration (``mapping/kernels.py``) share, below both.

Every ray walks the voxel grid with the Amanatides–Woo DDA ("A fast voxel traversal algorithm
for ray tracing", 1987) on flat indices, started by :func:`ray_setup`: the renderer and the map
walk the very same voxels with the very same parameters, so a depth rendered there ends inside
the voxel that the map then marks as hit. Parameters along a ray are in voxel units
(``s = t / resolution``, t the Euclidean length in metres) and grid coordinates
(``g = (p - origin) / resolution``).

The sweeps' scratch arrays travel as one :class:`SweepArrays` (a named tuple of arrays, one
argument in numba). Kernels are compiled once each and called (LLVM inlines the small ones);
only :func:`row_range` and :func:`trim_run`, called at many sites inside the per-cell loops, are
inlined by numba itself (``inline="always"`` re-types the callee at every call site, so it is
kept to these two; see docs/decisions.md, "Kernels compile in a minute").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

BIG = 1.0e30  # "never" for a DDA axis the ray does not move along

# A rendered depth lies this far (voxel units) inside the hit voxel, past its entry face, or at
# half the ray's chord through the voxel if that is shorter. The map then finds the end point
# strictly inside the hit voxel despite float32 depth rounding (≈ 1e-6 voxel at 5 m), instead
# of on the shared face, where rounding would pick either voxel. Not a setting: numerics (any
# inset far above the rounding and far below a voxel gives the same map), not tuning.
HIT_INSET_VOX = 0.01
# A depth still counts as a hit up to the range plus that inset plus this margin (voxel units)
# for its float32 rounding (mapping/occupancy.py s_hit_max); numerics too.
HIT_RANGE_MARGIN_VOX = 1e-4

@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, s_start):
    """Start a DDA walk of the unit ray ``g + s·d`` through the box ``[0, n)^3`` (grid units),
    at ``s = s_start`` or where the ray enters the box, whichever is later.

    Returns ``(ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz, fsx, fsy, fsz, rx, ry, rz)``: ``ok``
    false when the ray misses the box beyond ``s_start``; ``s_in`` where the walk starts; ``tm*`` the parameters of the next x/y/z boundary; ``td*`` their
    increments; ``fs*`` the flat-index step along each axis; ``r*`` how many steps along each
    axis remain before the ray leaves the box. A surface on the box boundary counts as inside.
    """
    s_lo = s_start
    s_hi = BIG
    if dx != 0.0:
        t0, t1 = (0.0 - gx) / dx, (nx - gx) / dx
        s_lo, s_hi = max(s_lo, min(t0, t1)), min(s_hi, max(t0, t1))
    elif gx < 0.0 or gx > nx:
        s_hi = -1.0
    if dy != 0.0:
        t0, t1 = (0.0 - gy) / dy, (ny - gy) / dy
        s_lo, s_hi = max(s_lo, min(t0, t1)), min(s_hi, max(t0, t1))
    elif gy < 0.0 or gy > ny:
        s_hi = -1.0
    if dz != 0.0:
        t0, t1 = (0.0 - gz) / dz, (nz - gz) / dz
        s_lo, s_hi = max(s_lo, min(t0, t1)), min(s_hi, max(t0, t1))
    elif gz < 0.0 or gz > nz:
        s_hi = -1.0
    ok = s_lo <= s_hi
    i = min(max(int(math.floor(gx + dx * s_lo)), 0), nx - 1)
    j = min(max(int(math.floor(gy + dy * s_lo)), 0), ny - 1)
    k = min(max(int(math.floor(gz + dz * s_lo)), 0), nz - 1)
    flat = (i * ny + j) * nz + k
    nyz = ny * nz
    # boundary parameters times the reciprocal (one division an axis, as start_rays does)
    if dx > 0.0:
        tdx = 1.0 / dx
        tmx, fsx, rx = (i + 1 - gx) * tdx, nyz, nx - 1 - i
    elif dx < 0.0:
        tdx = -1.0 / dx
        tmx, fsx, rx = (i - gx) * -tdx, -nyz, i
    else:
        tmx, tdx, fsx, rx = BIG, BIG, 0, 0
    if dy > 0.0:
        tdy = 1.0 / dy
        tmy, fsy, ry = (j + 1 - gy) * tdy, nz, ny - 1 - j
    elif dy < 0.0:
        tdy = -1.0 / dy
        tmy, fsy, ry = (j - gy) * -tdy, -nz, j
    else:
        tmy, tdy, fsy, ry = BIG, BIG, 0, 0
    if dz > 0.0:
        tdz = 1.0 / dz
        tmz, fsz, rz = (k + 1 - gz) * tdz, 1, nz - 1 - k
    elif dz < 0.0:
        tdz = -1.0 / dz
        tmz, fsz, rz = (k - gz) * -tdz, -1, k
    else:
        tmz, tdz, fsz, rz = BIG, BIG, 0, 0
    return ok, s_lo, flat, tmx, tmy, tmz, tdx, tdy, tdz, fsx, fsy, fsz, rx, ry, rz



# ---------------------------------------------------------------------------------------------
# Column sweeps. A level pinhole camera puts the rays of one image column in one vertical plane:
# their walks cross the same columns (i, j) of the grid in the same order — the column's *path*
# — and differ only in the k range they cover in each. In a cell of the path, the rows that
# cross it cover, when consecutive rows lie less than a voxel apart there, exactly the span
# between the top and the bottom row's range (the ranges fall from row to row). The renderer
# and the map integration therefore sweep each image column along its path once, looking at
# a span per run of rows and cell, and at a row on its own only where it hits or stops.
#
# Every decision of a sweep is the plain walk's, for certain: the walk accumulates its event
# parameters, the sweep computes them in closed form (they differ by ~1e-13 voxel), and any
# comparison closer than EPS_T — or a column whose rows do not share a plane closely enough —
# hands the ray to the plain walk. ``tests/test_sweep_equivalence.py`` compares sweeps and
# plain walks over many random frames.

EPS_T = 1e-9  # voxel units
EPS_REL = 1e-9  # relative margin between a path's x and y events, good for all its rows
STOPS_COMPUTE, STOPS_STORE, STOPS_REUSE = 0, 1, 2  # column_stops' modes

# The map integration's record of one frame: the map (``mapping/kernels.py``) and the fused
# sweep of the renderer (``sensing/raycast.py``, which records the map's touches as it renders)
# both write it. ``mark`` bits, one byte per map voxel. MARK_SATURATED is kept between frames: a miss would
# change nothing (``miss_is_noop``), so the integration does not record the voxel. The other
# two live only while a frame is integrated and are cleared when its updates are applied.
MARK_SATURATED = 1
MARK_TOUCHED = 2
MARK_HIT = 4
MARK_KEEP = MARK_SATURATED


class SweepArrays(NamedTuple):
    """The column sweeps' arrays for one camera and grid shape (:class:`SweepWork`). Per ray, in
    the sweep's order (column by column: the camera's ray ``row * width + c`` at
    ``c * height + row``): ``rays`` (body-frame unit rays), ``dirs`` (yawed), ``tm0, td, ad``
    (walk starts), all ``(3, n)``; ``s_end``, ``hit``, ``fallback`` (to the plain walk),
    ``ifb`` (left by the fused sweep to the map's walk), and the renderer's stops and hits kept
    for the map integration of the same pose (``stop_*``, ``hit_*``, ``ent_*``, see
    :func:`column_stops`). Per cell of a column's path: ``c_i .. x_n`` (:func:`column_path`),
    ``cnt``. Per row of a column: ``q_dead .. nv_hi``, ``done``, ``win``."""

    rays: np.ndarray
    dirs: np.ndarray
    tm0: np.ndarray
    td: np.ndarray
    ad: np.ndarray
    s_end: np.ndarray
    hit: np.ndarray
    fallback: np.ndarray
    ifb: np.ndarray
    c_i: np.ndarray
    c_j: np.ndarray
    e_ax: np.ndarray
    e_n: np.ndarray
    x_ax: np.ndarray
    x_n: np.ndarray
    cnt: np.ndarray
    q_dead: np.ndarray
    k_last: np.ndarray
    kind: np.ndarray
    szs: np.ndarray
    order: np.ndarray
    rows: np.ndarray
    kin: np.ndarray
    kout: np.ndarray
    kq: np.ndarray
    iv_lo: np.ndarray
    iv_hi: np.ndarray
    nv_lo: np.ndarray
    nv_hi: np.ndarray
    done: np.ndarray
    win: np.ndarray
    stop_q: np.ndarray
    stop_k: np.ndarray
    stop_kind: np.ndarray
    hit_q: np.ndarray
    hit_k: np.ndarray
    hit_lo: np.ndarray
    hit_hi: np.ndarray
    ent_q: np.ndarray
    ent_k: np.ndarray


def sweep_arrays(unit_dirs: np.ndarray, height: int, width: int,
                 shape: tuple[int, int, int]) -> SweepArrays:
    """Fresh :class:`SweepArrays` for a camera's rays ``unit_dirs`` (camera order) on a grid."""
    nx, ny, _ = shape
    n = unit_dirs.shape[0]
    if n == height * width:  # else the camera's order (no sweeps)
        unit_dirs = unit_dirs.reshape(height, width, 3).transpose(1, 0, 2).reshape(-1, 3)
    i64 = np.int64
    n_path, n_rows = nx + ny + 3, height + 2
    return SweepArrays(
        rays=np.ascontiguousarray(unit_dirs.T, dtype=np.float64),
        dirs=np.empty((3, n)), tm0=np.empty((3, n)), td=np.empty((3, n)), ad=np.empty((3, n)),
        s_end=np.empty(n), hit=np.zeros(n, dtype=np.bool_), fallback=np.zeros(n, dtype=np.bool_),
        ifb=np.zeros(n, dtype=np.bool_),
        **{f: np.empty(n_path, dtype=i64) for f in ("c_i", "c_j", "e_ax", "e_n", "x_ax", "x_n",
                                                    "cnt")},
        **{f: np.empty(n_rows, dtype=i64) for f in ("q_dead", "k_last", "kind", "szs", "order",
                                                    "rows", "kin", "kout", "kq", "iv_lo",
                                                    "iv_hi", "nv_lo", "nv_hi")},
        done=np.zeros(n_rows, dtype=np.bool_), win=np.empty((n_rows, 2), dtype=i64),
        stop_q=np.empty(n, dtype=i64), stop_k=np.empty(n, dtype=i64),
        stop_kind=np.empty(n, dtype=i64), hit_q=np.full(n, -1, dtype=i64),
        hit_k=np.empty(n, dtype=i64), hit_lo=np.empty(n), hit_hi=np.empty(n),
        ent_q=np.full(n, -1, dtype=i64), ent_k=np.empty(n, dtype=i64))


class SweepWork:
    """The sweeps' arrays (:class:`SweepArrays`, ``arrays``) for one camera and grid shape,
    reused every frame (one frame at a time), and which pose's walk starts and renderer stops
    they hold, shared by the renderer and the map integration of that pose. The arrays read
    as attributes too (``work.fallback``)."""

    def __init__(self, unit_dirs: np.ndarray, height: int, width: int,
                 shape: tuple[int, int, int]):
        self.arrays = sweep_arrays(unit_dirs, height, width, shape)
        self._scale_res: float | None = None
        self._scale = np.empty(0)
        self.pose_key: tuple[float, ...] | None = None
        self.stops_key: tuple[float, ...] | None = None  # pose and s_max of the stops

    def __getattr__(self, name: str):
        if name == "arrays":  # not yet set (copy, pickle)
            raise AttributeError(name)
        return getattr(self.arrays, name)

    def depth_scale(self, res: float, ray_norms: np.ndarray) -> np.ndarray:
        """``res / ray_norms``: a ray parameter (voxel units) times this is its z-depth."""
        if self._scale_res != res:
            self._scale = np.ascontiguousarray(res / ray_norms, dtype=np.float64)
            self._scale_res = res
        return self._scale

    def is_pose(self, g: np.ndarray, cos_yaw: float, sin_yaw: float) -> bool:
        """Whether the walk starts are this pose's (grid coordinates ``g``, yaw cosine and sine)."""
        return (float(g[0]), float(g[1]), float(g[2]), cos_yaw, sin_yaw) == self.pose_key

    def start(self, g: np.ndarray, cos_yaw: float, sin_yaw: float) -> bool:
        """Whether the walk starts are already this pose's; records the pose as the new one."""
        fresh = self.is_pose(g, cos_yaw, sin_yaw)
        self.pose_key = (float(g[0]), float(g[1]), float(g[2]), cos_yaw, sin_yaw)
        return fresh

    def rendered(self, s_max: float) -> bool:
        """Whether the stops hold the renderer's stops and hits for the last pose and ``s_max``
        (voxel units), see :func:`column_stops`."""
        return self.pose_key is not None and self.stops_key == self.pose_key + (s_max,)


def grid_coords(grid, pose) -> tuple[float, float, float]:
    """The position of ``pose`` (``x, y, z``) in grid coordinates ``(p - origin) / resolution``
    of ``grid`` (a ``GridSpec``), as floats: the very values of the array expression, without
    its cost every frame."""
    o, res = grid.origin, grid.resolution
    return ((float(pose.x) - float(o[0])) / res, (float(pose.y) - float(o[1])) / res,
            (float(pose.z) - float(o[2])) / res)


def sweep_work(camera, shape) -> SweepWork:
    """The :class:`SweepWork` of ``camera`` (a ``sensing.CameraModel``) for grids of ``shape``
    (made on first use, kept on the camera)."""
    shape = tuple(int(n) for n in shape)
    works = camera.__dict__.setdefault("_sweep_work", {})
    work = works.get(shape)
    if work is None:
        work = SweepWork(camera.unit_dirs, camera.height_px, camera.width_px, shape)
        works.clear()
        works[shape] = work
    return work


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def touch(v, is_hit, mark, touched, n_t):
    """Record this frame's miss (or hit) of voxel ``v``; returns the new length of ``touched``.
    A miss of a MARK_SATURATED voxel is dropped: it changes nothing."""
    m = mark[v]
    if m & MARK_TOUCHED == 0:
        if m & MARK_SATURATED and not is_hit:
            return n_t
        if n_t >= touched.shape[0]:
            return n_t
        mark[v] = m | MARK_TOUCHED | (MARK_HIT if is_hit else 0)
        touched[n_t] = v
        return n_t + 1
    if is_hit:
        mark[v] = m | MARK_HIT
    return n_t


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def ray_end(d, norm, inv_res, s_max, s_hit_max):
    """Where the map integration ends a ray of depth ``d`` (metres, its pixel's ray of norm
    ``norm``): ``(s_end, hit)`` in voxel units. A depth > 0 whose ray is no longer than
    ``s_hit_max`` ends in a hit; anything else (0, negative, NaN, too long) clears to ``s_max``."""
    if d > 0.0:
        s_len = d * norm * inv_res
        if s_len <= s_hit_max:
            return s_len, True
    return s_max, False


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def count_events(t, t_exact, strict, tm0, td, ad):
    """Events of one walk axis (parameters ``tm0 + n·td``, n >= 0) processed before parameter
    ``t``: those ``<= t`` (``< t`` when ``strict``). Returns ``(count, certain)``; ``certain``
    is false when an event lies within :data:`EPS_T` of ``t``. The first event is the walk's
    own value (:func:`ray_setup`), so it is compared exactly with an exact ``t``."""
    if ad == 0.0:
        return 0, True
    if t_exact:
        first = tm0 < t if strict else tm0 <= t
        certain = True
    else:
        gap = t - tm0
        first = gap > 0.0 if strict else gap >= 0.0
        certain = abs(gap) > EPS_T
    if not first:
        return 0, certain
    f = (t - tm0) * ad
    n = int(f) if f > 0.0 else 0
    if n >= 1 and (f - n) * td <= EPS_T:
        certain = False
    if (n + 1 - f) * td <= EPS_T:
        certain = False
    return n + 1, certain


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def start_rays(gx, gy, gz, cos_yaw, sin_yaw, sw):
    """World direction of every ray (its yawed body ray) and the start of its walk from inside
    the box: first event parameter ``tm0``, step ``td`` and ``|d|`` per axis — the values of
    :func:`ray_setup` (``|1 / d|`` is its ``-1 / d`` exactly). Arrays ``(3, n)`` in the sweep's
    ray order (:class:`SweepWork`), written without branches so that the loop vectorises."""
    rays, dirs, tm0, td, ad = sw.rays, sw.dirs, sw.tm0, sw.td, sw.ad
    i0 = int(math.floor(gx))
    j0 = int(math.floor(gy))
    k0 = int(math.floor(gz))
    ux, lx = i0 + 1 - gx, i0 - gx
    uy, ly = j0 + 1 - gy, j0 - gy
    uz, lz = k0 + 1 - gz, k0 - gz
    for r in range(rays.shape[1]):
        bx, by, bz = rays[0, r], rays[1, r], rays[2, r]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        dz = bz
        dirs[0, r] = dx
        dirs[1, r] = dy
        dirs[2, r] = dz
        ax, ay, az = abs(dx), abs(dy), abs(dz)
        qx = dx if ax != 0.0 else 1.0  # divisors that are never zero
        qy = dy if ay != 0.0 else 1.0
        qz = dz if az != 0.0 else 1.0
        iqx, iqy, iqz = 1.0 / qx, 1.0 / qy, 1.0 / qz
        tmx = (ux if dx > 0.0 else lx) * iqx
        tmy = (uy if dy > 0.0 else ly) * iqy
        tmz = (uz if dz > 0.0 else lz) * iqz
        tdx, tdy, tdz = abs(iqx), abs(iqy), abs(iqz)
        tm0[0, r] = tmx if ax != 0.0 else BIG
        tm0[1, r] = tmy if ay != 0.0 else BIG
        tm0[2, r] = tmz if az != 0.0 else BIG
        td[0, r] = tdx if ax != 0.0 else BIG
        td[1, r] = tdy if ay != 0.0 else BIG
        td[2, r] = tdz if az != 0.0 else BIG
        ad[0, r] = ax
        ad[1, r] = ay
        ad[2, r] = az


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def column_ok(c, height, cos_yaw, sin_yaw, sw):
    """Whether the rows of image column ``c`` share their horizontal direction closely enough
    (relative rounding of their x and y components far below :data:`EPS_REL`) for one path."""
    rays, dirs = sw.rays, sw.dirs
    rep = c * height + height // 2
    dx, dy = dirs[0, rep], dirs[1, rep]
    if dx == 0.0 or dy == 0.0:  # along an axis: every row must be, exactly
        for row in range(height):
            r = c * height + row
            if (dirs[0, r] == 0.0) != (dx == 0.0) or (dirs[1, r] == 0.0) != (dy == 0.0):
                return False
        return True
    bx, by = rays[0, rep], rays[1, rep]
    ex = (abs(cos_yaw * bx) + abs(sin_yaw * by)) / abs(dx)
    ey = (abs(sin_yaw * bx) + abs(cos_yaw * by)) / abs(dy)
    return (ex + ey) * 1e-15 < 1e-11


# one kernel, long: the store and reuse modes walk the same column loop; split, each would repeat it
@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def column_stops(c, height, i0, j0, k0, nx, ny, nz, sw, mode, s_ref):
    """How each row of image column ``c`` stops, were nothing hit on the way: ``q_dead`` the
    cell of the path it stops in, ``k_last`` the k index of its last voxel, ``kind`` 0 at its
    end voxel (the voxel holding ``s_end``) or 1 leaving the box. Undecidable rows go to
    ``fallback``. Returns ``(ok, q_top)``: ok false if the path's own exit is undecidable.

    The renderer and the map integration of one pose share the work (:class:`SweepWork`):
    with ``mode`` :data:`STOPS_STORE` (the renderer, every ``s_end`` at ``s_ref``) each ray's
    stop goes to ``stop_q, stop_k, stop_kind`` (``stop_q = -1``: undecidable); with
    :data:`STOPS_REUSE` (the integration) a ray ending at ``s_ref`` takes that stop, and a ray
    ending certainly inside the voxel the renderer hit (``hit_*``, see :func:`sweep_rays`)
    stops there."""
    dirs, tm0, td, ad, s_end, fallback = sw.dirs, sw.tm0, sw.td, sw.ad, sw.s_end, sw.fallback
    q_dead, k_last, kind, szs = sw.q_dead, sw.k_last, sw.kind, sw.szs
    stop_q, stop_k, stop_kind = sw.stop_q, sw.stop_k, sw.stop_kind
    hit_q, hit_k, hit_lo, hit_hi = sw.hit_q, sw.hit_k, sw.hit_lo, sw.hit_hi
    rep = c * height + height // 2
    sx = (dirs[0, rep] > 0.0) - (dirs[0, rep] < 0.0)
    sy = (dirs[1, rep] > 0.0) - (dirs[1, rep] < 0.0)
    rxb = nx - 1 - i0 if sx > 0 else i0  # steps along x that stay in the box
    ryb = ny - 1 - j0 if sy > 0 else j0
    xv = tm0[0, rep] + rxb * td[0, rep] if sx != 0 else BIG
    yv = tm0[1, rep] + ryb * td[1, rep] if sy != 0 else BIG
    exit_ax = -1  # the xy event that leaves the box: the earlier of x event rxb and y event ryb
    exit_n = 0
    if xv < BIG or yv < BIG:
        take_x = xv < yv
        if abs(xv - yv) <= EPS_T + EPS_REL * max(abs(xv), abs(yv)):
            if rxb != 0 or ryb != 0:
                return False, 0
            for row in range(height):
                r = c * height + row
                if (tm0[0, r] < tm0[1, r]) != take_x:
                    return False, 0
        exit_ax = 0 if take_x else 1
        exit_n = rxb if take_x else ryb
    q_top = -1
    for row in range(height):
        r = c * height + row
        sz = (dirs[2, r] > 0.0) - (dirs[2, r] < 0.0)
        szs[row] = sz
        if fallback[r]:
            continue
        se = s_end[r]
        if mode == STOPS_REUSE:
            if se == s_ref:  # the renderer's end: its stop
                q = stop_q[r]
                if q < 0:
                    fallback[r] = True
                    continue
                q_dead[row] = q
                k_last[row] = stop_k[r]
                kind[row] = stop_kind[r]
                q_top = max(q_top, q)
                continue
            q = hit_q[r]
            if q >= 0 and hit_lo[r] + EPS_T < se < hit_hi[r] - EPS_T:  # in the rendered hit
                q_dead[row] = q
                k_last[row] = hit_k[r]
                kind[row] = 0
                q_top = max(q_top, q)
                continue
        rzb = nz - 1 - k0 if sz > 0 else k0
        tzx = tm0[2, r] + rzb * td[2, r] if sz != 0 else BIG
        txy = tm0[exit_ax, r] + exit_n * td[exit_ax, r] if exit_ax >= 0 else BIG
        z_out = tzx <= se
        xy_out = txy <= se
        if not ((rzb == 0 or abs(tzx - se) > EPS_T) and (exit_n == 0 or abs(txy - se) > EPS_T)):
            fallback[r] = True
            continue
        if z_out and xy_out:  # the first exit counts (z first on a tie)
            if abs(tzx - txy) <= EPS_T and not (rzb == 0 and exit_n == 0):
                fallback[r] = True
                continue
            if tzx <= txy:
                xy_out = False
            else:
                z_out = False
        if z_out:
            cx, okx = count_events(tzx, rzb == 0, np.bool_(True), tm0[0, r], td[0, r], ad[0, r])
            cy, oky = count_events(tzx, rzb == 0, np.bool_(True), tm0[1, r], td[1, r], ad[1, r])
            q = cx + cy
            kl = nz - 1 if sz > 0 else 0
            ok = okx and oky
            kd = 1
        elif xy_out:
            cz, ok = count_events(txy, exit_n == 0, np.bool_(False), tm0[2, r], td[2, r], ad[2, r])
            if exit_ax == 0:
                co, oko = count_events(txy, exit_n == 0, np.bool_(False), tm0[1, r], td[1, r], ad[1, r])
                q = rxb + co
            else:
                co, oko = count_events(txy, exit_n == 0, np.bool_(True), tm0[0, r], td[0, r], ad[0, r])
                q = ryb + co
            ok = ok and oko
            kl = k0 + sz * cz
            kd = 1
        else:
            cx, okx = count_events(se, np.bool_(True), np.bool_(False), tm0[0, r], td[0, r], ad[0, r])
            cy, oky = count_events(se, np.bool_(True), np.bool_(False), tm0[1, r], td[1, r], ad[1, r])
            cz, okz = count_events(se, np.bool_(True), np.bool_(False), tm0[2, r], td[2, r], ad[2, r])
            q = cx + cy
            kl = k0 + sz * cz
            ok = okx and oky and okz
            kd = 0
        if not ok:
            fallback[r] = True
            continue
        if mode == STOPS_STORE:
            stop_q[r] = q
            stop_k[r] = kl
            stop_kind[r] = kd
        q_dead[row] = q
        k_last[row] = kl
        kind[row] = kd
        q_top = max(q_top, q)
    return True, q_top


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def column_path(c, height, i0, j0, nx, ny, q_top, sw):
    """The path of image column ``c``: grid columns ``(c_i, c_j)`` of cells 0..q_top, each with
    the xy event that enters it (axis ``e_ax``, -1 for the camera's cell; index ``e_n``) and the
    one that leaves it (``x_ax``, -1 if none; ``x_n``), in the order of the middle row, with a
    margin that makes it every row's order. Returns the number of cells (fewer than q_top + 1
    if the path leaves the box first), or -1 if an order cannot be decided."""
    dirs, tm0, td = sw.dirs, sw.tm0, sw.td
    c_i, c_j, e_ax, e_n, x_ax, x_n = sw.c_i, sw.c_j, sw.e_ax, sw.e_n, sw.x_ax, sw.x_n
    rep = c * height + height // 2
    sx = (dirs[0, rep] > 0.0) - (dirs[0, rep] < 0.0)
    sy = (dirs[1, rep] > 0.0) - (dirs[1, rep] < 0.0)
    rxb = nx - 1 - i0 if sx > 0 else i0
    ryb = ny - 1 - j0 if sy > 0 else j0
    c_i[0] = i0
    c_j[0] = j0
    e_ax[0] = -1
    e_n[0] = 0
    n_cells = 1
    ii, jj = i0, j0
    nxe, nye = 0, 0
    while True:
        q = n_cells - 1
        xv = tm0[0, rep] + nxe * td[0, rep] if sx != 0 else BIG
        yv = tm0[1, rep] + nye * td[1, rep] if sy != 0 else BIG
        if xv >= BIG and yv >= BIG:
            x_ax[q] = -1
            break
        take_x = xv < yv  # y first on a tie, as the walk does
        if abs(xv - yv) <= EPS_T + EPS_REL * max(abs(xv), abs(yv)):
            if nxe != 0 or nye != 0:
                return -1
            for row in range(height):  # both first events: exact, so decide per row
                r = c * height + row
                if (tm0[0, r] < tm0[1, r]) != take_x:
                    return -1
        ax = 0 if take_x else 1
        n = nxe if take_x else nye
        x_ax[q] = ax
        x_n[q] = n
        if q >= q_top:
            break
        if take_x:
            if nxe == rxb:
                break
            ii += sx
            nxe += 1
        else:
            if nye == ryb:
                break
            jj += sy
            nye += 1
        c_i[n_cells] = ii
        c_j[n_cells] = jj
        e_ax[n_cells] = ax
        e_n[n_cells] = n
        n_cells += 1
    return n_cells


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def cell_k(r, q, tm0, td, ad, k0, sz, c_ax, c_n):
    """The k index of ray ``r`` at an xy event of its column's path, and whether it is certain:
    right after it enters cell ``q`` (``c_ax, c_n`` the entry events) or right before it leaves
    it (the exit events). z events at or before that parameter come first."""
    ax = c_ax[q]
    if ax < 0:  # cell 0 has no entry event: the walk starts in the camera's voxel
        return k0, True
    n = c_n[q]
    t = tm0[ax, r] + n * td[ax, r]
    kc, ok = count_events(t, n == 0, np.bool_(False), tm0[2, r], td[2, r], ad[2, r])
    return k0 + sz * kc, ok


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def row_range(row, q, c, height, k0, sw):
    """k range of a row crossing cell ``q`` into ``kin, kout``, and whether it is certain. A
    certain range is remembered (``kq[row] = q``): leaving cell q - 1 is entering cell q."""
    tm0, td, ad, szs = sw.tm0, sw.td, sw.ad, sw.szs
    e_ax, e_n, x_ax, x_n, kin, kout, kq = sw.e_ax, sw.e_n, sw.x_ax, sw.x_n, sw.kin, sw.kout, sw.kq
    if kq[row] == q:
        return True
    r = c * height + row
    if kq[row] == q - 1 and q > 0:
        k1, ok1 = kout[row], True
    else:
        k1, ok1 = cell_k(r, q, tm0, td, ad, k0, szs[row], e_ax, e_n)
    k2, ok2 = cell_k(r, q, tm0, td, ad, k0, szs[row], x_ax, x_n)
    kin[row] = k1
    kout[row] = k2
    if ok1 and ok2:
        kq[row] = q
        return True
    kq[row] = -2
    return False


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def trim_run(lo, hi, q, c, height, k0, sw, walk):
    """The run of rows ``lo..hi`` in cell ``q`` without its end rows whose k range is
    undecidable (those go to ``walk``, a per-ray flag of the plain walk): the new ``(lo, hi)``,
    ``lo > hi`` if none is left."""
    while lo <= hi and not row_range(lo, q, c, height, k0, sw):
        walk[c * height + lo] = True
        lo += 1
    while hi > lo and not row_range(hi, q, c, height, k0, sw):
        walk[c * height + hi] = True
        hi -= 1
    return lo, hi


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def order_rows(c, height, n_cells, sw):
    """The live rows of image column ``c`` (``rows``, ascending), the same ordered by the cell
    they stop in (``order``; ascending within a cell), and as runs of consecutive rows
    (``iv_lo, iv_hi``). Rows stopping beyond the path go to ``fallback``. Returns
    ``(n_live, n_runs)``."""
    fallback, q_dead, rows, order, cnt = sw.fallback, sw.q_dead, sw.rows, sw.order, sw.cnt
    iv_lo, iv_hi = sw.iv_lo, sw.iv_hi
    n_live = 0
    for row in range(height):
        r = c * height + row
        if not fallback[r]:
            if q_dead[row] >= n_cells:  # stops beyond the path's exit: inconsistent
                fallback[r] = True
                continue
            rows[n_live] = row
            n_live += 1
    for q in range(n_cells + 1):
        cnt[q] = 0
    for a in range(n_live):
        cnt[q_dead[rows[a]] + 1] += 1
    for q in range(n_cells):
        cnt[q + 1] += cnt[q]
    for a in range(n_live):
        row = rows[a]
        order[cnt[q_dead[row]]] = row
        cnt[q_dead[row]] += 1
    n_iv = 0
    a = 0
    while a < n_live:
        iv_lo[n_iv] = rows[a]
        while a + 1 < n_live and rows[a + 1] == rows[a] + 1:
            a += 1
        iv_hi[n_iv] = rows[a]
        n_iv += 1
        a += 1
    return n_live, n_iv
