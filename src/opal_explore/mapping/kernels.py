"""Compiled inner loops of the occupancy map: ray integration, log-odds updates, blocked counts.

All arrays are flat over the grid (index ``(i * ny + j) * nz + k``). The log-odds model is
FUEL's (``plan_env/sdf_map``): a voxel seen for the first time starts at ``logit(p_occ)``,
then takes ``logit(p_hit)`` or ``logit(p_miss)``, clamped to ``[logit(p_min), logit(p_max)]``;
it is occupied when above ``logit(p_occ)``, else free.

The map travels into the kernels as two named tuples: :class:`MapArrays` (its arrays and one
call's outputs) and :class:`MapModel` (the sensor model's log-odds and the grid). Kernels are
compiled without numba's reference counting (``_nrt=False``: they allocate nothing; scratch
space comes from the caller). The ray walks and column sweeps come from ``raywalk.py``, which
the renderer shares; numba inlines only the per-voxel update chain (:func:`apply_update`,
:func:`set_voxel`, :func:`fuel_update`, :func:`miss_is_noop`) itself, LLVM the rest.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from opal_explore.raywalk import (  # noqa: F401 (MARK_*: the map's mark bits)
    MARK_HIT,
    MARK_KEEP,
    MARK_SATURATED,
    MARK_TOUCHED,
    STOPS_COMPUTE,
    STOPS_REUSE,
    cell_k,
    column_ok,
    column_path,
    column_stops,
    order_rows,
    ray_end,
    ray_setup,
    row_range,
    start_rays,
    touch,
)

UNKNOWN = 0
FREE = 1
OCCUPIED = 2


class MapArrays(NamedTuple):
    """The map's arrays (flat over the grid) and one kernel call's outputs."""

    logodds: np.ndarray  # float32
    state: np.ndarray  # uint8: UNKNOWN, FREE, OCCUPIED
    blocked: np.ndarray  # non-FREE voxels in each clearance ball
    mark: np.ndarray  # uint8 MARK_* bits
    run_di: np.ndarray  # the clearance ball as z-runs: offsets (di, dj), half-length h,
    run_dj: np.ndarray
    run_h: np.ndarray
    run_flat: np.ndarray  # and flat offset of each run's centre
    box: np.ndarray  # int64 (6,): i, j, k lows then highs of every voxel changed (out)
    newly: np.ndarray  # int64: voxels that became known (out)


class MapModel(NamedTuple):
    """The sensor model's log-odds (FUEL's), the clearance ball's radius (voxels), the grid, and
    how many observations one update stands for (``weight``: 1 for a frame; a turn's panorama
    casts each ray once for the frames that would have seen it, ``sim.sensor.TurnSensor``)."""

    l_hit: float
    l_miss: float
    l_min: float
    l_max: float
    l_occ: float
    radius: int
    nx: int
    ny: int
    nz: int
    weight: float


@njit(cache=True, nogil=True, _nrt=False)
def unflat(v, ny, nz):
    """Voxel indices (i, j, k) of flat index ``v``, by float reciprocal plus an exact fix-up
    (64-bit integer division is the slowest instruction in these loops)."""
    nyz = ny * nz
    i = int(v * (1.0 / nyz))
    if i * nyz > v:
        i -= 1
    elif (i + 1) * nyz <= v:
        i += 1
    rem = v - i * nyz
    j = int(rem * (1.0 / nz))
    if j * nz > rem:
        j -= 1
    elif (j + 1) * nz <= rem:
        j += 1
    return i, j, rem - j * nz


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def ball_shift(v, delta, ma, mm):
    """Add ``delta`` (±1) to ``blocked`` over the clearance ball around voxel ``v``, clipped to
    the box. The ball is stored as z-runs (``k - h .. k + h`` at offset ``(di, dj)``), which are
    contiguous in memory."""
    blocked, run_di, run_dj, run_h, run_flat = ma.blocked, ma.run_di, ma.run_dj, ma.run_h, ma.run_flat
    radius, nx, ny, nz = mm.radius, mm.nx, mm.ny, mm.nz
    i, j, k = unflat(v, ny, nz)
    if radius <= i < nx - radius and radius <= j < ny - radius and radius <= k < nz - radius:
        for r in range(run_flat.shape[0]):
            h = run_h[r]
            base = v + run_flat[r]
            for w in range(base - h, base + h + 1):
                blocked[w] = blocked[w] + delta
    else:
        for r in range(run_flat.shape[0]):
            ii = i + run_di[r]
            jj = j + run_dj[r]
            if 0 <= ii < nx and 0 <= jj < ny:
                h = run_h[r]
                base = (ii * ny + jj) * nz
                for w in range(base + max(k - h, 0), base + min(k + h, nz - 1) + 1):
                    blocked[w] = blocked[w] + delta


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def ball_shift_runs(shifts, n_s, ma, mm):
    """:func:`ball_shift` of each voxel of ``shifts[:n_s]`` (entries ``2 * v + 1`` for +1,
    ``2 * v`` for -1). A run of k-consecutive voxels ``k0 .. k0 + L - 1`` of one grid column
    (away from the box's x/y sides) with one sign shifts every ball z-run at once: voxel
    ``k0 + w`` of the shifted column gets the number of run voxels within ``h`` of it. The
    counts come out the same as voxel by voxel (modulo the count type, as the ±1 steps)."""
    blocked, run_h, run_flat = ma.blocked, ma.run_h, ma.run_flat
    radius, nx, ny, nz = mm.radius, mm.nx, mm.ny, mm.nz
    nyz = ny * nz
    a = 0
    while a < n_s:
        e = shifts[a]
        step = 2 if a + 1 < n_s and shifts[a + 1] == e + 2 else -2
        b = a
        while b + 1 < n_s and shifts[b + 1] == shifts[b] + step:
            b += 1
        v_first = e >> 1
        delta = 1 if e & 1 else -1
        i, j, k = unflat(v_first, ny, nz)
        if step > 0:  # ascending k from v_first, within its column
            n = min(b - a + 1, nz - k)
            v0 = v_first
        else:  # descending k from v_first
            n = min(b - a + 1, k + 1)
            v0 = v_first - (n - 1)
        a += n
        if not (radius <= i < nx - radius and radius <= j < ny - radius) or n == 1:
            for w in range(n):
                ball_shift(v0 + w, delta, ma, mm)
            continue
        k0 = v0 - i * nyz - j * nz
        for r in range(run_flat.shape[0]):
            h = run_h[r]
            base = v0 + run_flat[r]
            for w in range(max(-h, -k0), min(n - 1 + h, nz - 1 - k0) + 1):
                cnt = min(n - 1, w + h) - max(0, w - h) + 1
                blocked[base + w] = blocked[base + w] + delta * cnt


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def miss_is_noop(lo32, new_state, mm):
    """Whether a miss would leave a voxel of log-odds ``lo32`` (float32) and state ``new_state``
    unchanged: the very test :func:`integrate_frame` applies before writing an update (in
    practice, a FREE voxel at ``logit(p_min)``)."""
    l_miss, l_min, l_max = mm.l_miss, mm.l_min, mm.l_max
    if new_state == UNKNOWN:
        return False
    return np.float32(min(max(float(lo32) + l_miss, l_min), l_max)) == lo32


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def set_voxel(v, new_logodds, new_state, ma, mm, shift):
    """Write one voxel's log-odds and state, keep ``blocked`` (unless not ``shift``: the caller
    then shifts the balls itself) and ``mark`` consistent, grow ``box``.

    Returns +1 if the voxel became known, -1 if it became unknown, else 0.
    """
    logodds, state, mark, box = ma.logodds, ma.state, ma.mark, ma.box
    ny, nz = mm.ny, mm.nz
    old = state[v]
    lo32 = np.float32(new_logodds)
    logodds[v] = lo32
    state[v] = new_state
    mark[v] = MARK_SATURATED if miss_is_noop(lo32, new_state, mm) else 0
    if shift and (new_state == FREE) != (old == FREE):
        ball_shift(v, np.int64(-1 if new_state == FREE else 1), ma, mm)
    i, j, k = unflat(v, ny, nz)
    box[0] = min(box[0], i)
    box[1] = min(box[1], j)
    box[2] = min(box[2], k)
    box[3] = max(box[3], i)
    box[4] = max(box[4], j)
    box[5] = max(box[5], k)
    if old == UNKNOWN and new_state != UNKNOWN:
        return 1
    if old != UNKNOWN and new_state == UNKNOWN:
        return -1
    return 0


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def fuel_update(known, lo, hit, mm):
    """FUEL's log-odds update of one voxel: ``(new log-odds, new state)``; a voxel seen for the
    first time starts at ``l_occ``. ``mm.weight`` updates of one kind at once: clamped once,
    as clamping after each of them would (they all move the same way)."""
    l_hit, l_miss, l_min, l_max, l_occ = mm.l_hit, mm.l_miss, mm.l_min, mm.l_max, mm.l_occ
    if not known:
        lo = l_occ
    lo = min(max(lo + (l_hit if hit else l_miss) * mm.weight, l_min), l_max)
    return lo, (OCCUPIED if lo > l_occ else FREE)


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def apply_update(v, hit, ma, mm, shift):
    """FUEL's update of voxel ``v`` (a hit or a miss), written unless it changes nothing (a miss
    at ``l_min``, a hit at ``l_max``: such voxels stay out of ``box``). Returns whether ``v``
    was unknown (it is known after the update). ``shift``: see :func:`set_voxel`."""
    logodds, state, mark = ma.logodds, ma.state, ma.mark
    known = state[v] != UNKNOWN
    lo, new_state = fuel_update(known, float(logodds[v]), hit, mm)
    if known and np.float32(lo) == logodds[v]:
        mark[v] &= MARK_KEEP
        return False
    set_voxel(v, lo, new_state, ma, mm, shift)
    return not known


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def walk_ray(g, d, s_end, hit, shape, mark, touched, n_t):
    """The plain walk of one ray (misses up to ``s_end``, the end voxel a hit when ``hit``),
    recording the voxels it touches; returns the new ``n_t``."""
    gx, gy, gz = g
    dx, dy, dz = d
    nx, ny, nz = shape
    (ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz,
     fsx, fsy, fsz, rx, ry, rz) = ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, 0.0)
    if not ok or s_in >= s_end:
        return n_t
    while True:
        if min(tmx, min(tmy, tmz)) > s_end:
            break
        n_t = touch(flat, np.bool_(False), mark, touched, n_t)
        if tmx < tmy:
            if tmx < tmz:
                tmx += tdx
                flat += fsx
                rx -= 1
                if rx < 0:
                    return n_t
            else:
                tmz += tdz
                flat += fsz
                rz -= 1
                if rz < 0:
                    return n_t
        elif tmy < tmz:
            tmy += tdy
            flat += fsy
            ry -= 1
            if ry < 0:
                return n_t
        else:
            tmz += tdz
            flat += fsz
            rz -= 1
            if rz < 0:
                return n_t
    return touch(flat, hit, mark, touched, n_t)


# one kernel, long: its column sweep mirrors sensing/raycast.sweep_rays line for line (tests/test_sweep_equivalence.py)
@njit(cache=True, nogil=True, _nrt=False)
def integrate_frame(g, yaw, depth, cam, sw, flags, touched, ma, mm):
    """Integrate one depth frame; returns ``(n_touched, n_newly_known)``, ``newly[:n]`` the
    voxels that were unknown, in no particular order.

    Per ray: misses in every voxel the walk leaves before the end point, a hit in the voxel
    that holds it (depth > 0, ray length up to ``s_hit_max``); without a return (0, negative,
    NaN), misses in every voxel entered before ``s_max``. Each voxel is updated once, a hit
    winning over misses; misses of MARK_SATURATED voxels change nothing and are skipped. The
    result is :func:`integrate_frame_plain`'s bit for bit (``tests/test_sweep_equivalence.py``).

    Each image column is swept along its path (the column sweeps of ``sensing/raycast.py``):
    in each cell, the voxels its rows visit are the span between the top and the bottom row's
    k range, for each run of rows that cross the cell; a row is handled on its own only in the
    cell where it stops. The clearance balls of voxels entering or leaving FREE are shifted
    after all updates, a run of k-consecutive voxels at once (:func:`ball_shift_runs`).

    From grid coordinates ``g`` at ``yaw = (cos, sin)``; ``cam = (ray_norms, slope_step,
    height, width, inv_res, s_max, s_hit_max)`` (``depth`` and ``ray_norms`` in the camera's
    order). ``sw``: :class:`~opal_explore.raywalk.SweepArrays` (the body rays in the sweep's
    order). ``flags = (fresh, rendered)``: ``dirs, tm0, td, ad`` already hold this pose's rays
    (the renderer computed them); ``stop_*, hit_*`` hold the renderer's stops and hits of this
    pose (``column_stops`` then reuses them), and ``ent_k`` the k index at which a ray enters
    cell ``ent_q`` of its path. ``ma``, ``mm``: the map (:class:`MapArrays`, :class:`MapModel`).
    """
    gx, gy, gz = g
    cos_yaw, sin_yaw = yaw
    ray_norms, slope_step, height, width, inv_res, s_max, s_hit_max = cam
    fresh, rendered = flags
    nx, ny, nz = mm.nx, mm.ny, mm.nz
    mark = ma.mark
    rays, dirs, tm0, td, s_end, hit, fallback = (sw.rays, sw.dirs, sw.tm0, sw.td, sw.s_end, sw.hit,
                                                 sw.fallback)
    c_i, c_j, x_ax, x_n, q_dead, k_last, kind = (sw.c_i, sw.c_j, sw.x_ax, sw.x_n, sw.q_dead,
                                                 sw.k_last, sw.kind)
    order, kin, kout, kq = sw.order, sw.kin, sw.kout, sw.kq
    iv_lo, iv_hi, nv_lo, nv_hi, ent_q, ent_k = (sw.iv_lo, sw.iv_hi, sw.nv_lo, sw.nv_hi, sw.ent_q,
                                                sw.ent_k)
    n_rays = rays.shape[1]
    n_t = np.int64(0)  # not a literal: a call typed with Literal[int](0) compiles twice
    n_cols = width
    if n_rays != height * width:  # not an image: the camera's order, no sweeps
        height, width, n_cols = 1, n_rays, 0
    for row in range(height):  # per-ray arrays column by column (see start_rays)
        for c in range(width):
            rp = row * width + c
            r = c * height + row
            s_end[r], hit[r] = ray_end(depth[rp], ray_norms[rp], inv_res, s_max, s_hit_max)
            fallback[r] = False
    if not fresh:
        start_rays(gx, gy, gz, cos_yaw, sin_yaw, sw)
    if not (0.0 < gx < nx and 0.0 < gy < ny and 0.0 < gz < nz) or n_cols == 0:
        for r in range(n_rays):
            fallback[r] = True
        n_cols = 0
    i0 = int(math.floor(gx))
    j0 = int(math.floor(gy))
    k0 = int(math.floor(gz))
    mode = STOPS_REUSE if rendered else STOPS_COMPUTE
    for c in range(n_cols):
        ok = slope_step[c] >= 0.0 and column_ok(c, height, cos_yaw, sin_yaw, sw)
        q_top = -1
        if ok:
            ok, q_top = column_stops(c, height, i0, j0, k0, nx, ny, nz, sw, mode, s_max)
        n_cells = 0
        if ok and q_top >= 0:
            n_cells = column_path(c, height, i0, j0, nx, ny, q_top, sw)
            ok = n_cells > 0
        if not ok:
            for row in range(height):
                fallback[c * height + row] = True
            continue
        n_live, n_iv = order_rows(c, height, n_cells, sw)
        for row in range(height):
            kq[row] = -2
        rep = c * height + height // 2
        lam_rep = math.sqrt(dirs[0, rep] ** 2 + dirs[1, rep] ** 2)
        pos = 0
        for q in range(q_top + 1):
            base = (c_i[q] * ny + c_j[q]) * nz
            p0 = pos
            while pos < n_live and q_dead[order[pos]] == q:
                pos += 1
            # rows that stop here leave the runs (both lists ascending: merge)
            if pos > p0:
                n_nv = 0
                p = p0
                for a in range(n_iv):
                    lo, hi = iv_lo[a], iv_hi[a]
                    while p < pos and order[p] < lo:
                        p += 1
                    cur = lo
                    while p < pos and order[p] <= hi:
                        if order[p] > cur:
                            nv_lo[n_nv] = cur
                            nv_hi[n_nv] = order[p] - 1
                            n_nv += 1
                        cur = order[p] + 1
                        p += 1
                    if cur <= hi:
                        nv_lo[n_nv] = cur
                        nv_hi[n_nv] = hi
                        n_nv += 1
                for a in range(n_nv):
                    iv_lo[a] = nv_lo[a]
                    iv_hi[a] = nv_hi[a]
                n_iv = n_nv
            # rows crossing the whole cell: the span of each run, voxel by voxel
            single = False
            if n_iv > 0:
                h_out = (tm0[x_ax[q], rep] + x_n[q] * td[x_ax[q], rep]) * lam_rep
                single = slope_step[c] * h_out >= 1.0 - 1e-6
            a = 0
            while a < n_iv:
                lo, hi = iv_lo[a], iv_hi[a]
                if not row_range(lo, q, c, height, k0, sw):  # undecidable top row: to the plain walk
                    fallback[c * height + lo] = True
                    if lo == hi:
                        for b in range(a, n_iv - 1):
                            iv_lo[b] = iv_lo[b + 1]
                            iv_hi[b] = iv_hi[b + 1]
                        n_iv -= 1
                    else:
                        iv_lo[a] = lo + 1
                    continue
                if not row_range(hi, q, c, height, k0, sw):
                    fallback[c * height + hi] = True
                    iv_hi[a] = hi - 1
                    continue
                if single and lo < hi:  # rows more than a voxel apart here: one by one
                    for row in range(lo, hi + 1):
                        r = c * height + row
                        if not row_range(row, q, c, height, k0, sw):
                            fallback[r] = True
                            continue
                        k1, k2 = kin[row], kout[row]
                        for kk in range(min(k1, k2), max(k1, k2) + 1):
                            n_t = touch(base + kk, np.bool_(False), mark, touched, n_t)
                    a += 1
                    continue
                for kk in range(min(kin[hi], kout[hi]), max(kin[lo], kout[lo]) + 1):
                    n_t = touch(base + kk, np.bool_(False), mark, touched, n_t)
                a += 1
            # rows that stop here: their own range, and the end voxel
            for p in range(p0, pos):
                row = order[p]
                r = c * height + row
                if fallback[r]:
                    continue
                if kq[row] == q - 1 and q > 0:
                    k1, ok1 = kout[row], True
                elif rendered and ent_q[r] == q:  # the renderer's entry into this cell
                    k1, ok1 = ent_k[r], True
                else:
                    k1, ok1 = cell_k(r, q, tm0, td, sw.ad, k0, sw.szs[row], sw.e_ax, sw.e_n)
                if not ok1:
                    fallback[r] = True
                    continue
                k2 = k_last[row]
                sz = 1 if k2 >= k1 else -1
                for kk in range(k1, k2 + sz, sz):
                    n_t = touch(base + kk, kk == k2 and kind[row] == 0 and hit[r], mark,
                                touched, n_t)
    for row in range(height):  # in the camera's order
        for c in range(width):
            r = c * height + row
            if fallback[r]:
                n_t = walk_ray(g, (dirs[0, r], dirs[1, r], dirs[2, r]), s_end[r], hit[r],
                               (nx, ny, nz), mark, touched, n_t)
    n_new = apply_touched(touched, n_t, ma, mm)
    return n_t, n_new


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def apply_touched(touched, n_t, ma, mm):
    """Apply the frame's record ``touched[:n_t]`` (a hit where ``mark`` says so, else a miss),
    then shift the clearance balls of the voxels that entered or left FREE, a run of
    k-consecutive voxels at once (:func:`ball_shift_runs`). Returns the number of voxels that
    were unknown, ``newly[:n]``; ``touched`` is scratch afterwards."""
    state, mark, newly = ma.state, ma.mark, ma.newly
    n_new = 0
    n_s = np.int64(0)  # voxels entering or leaving FREE, kept in touched[:n_s] (n_s <= t)
    for t in range(n_t):
        v = touched[t]
        was_free = state[v] == FREE
        if apply_update(v, mark[v] & MARK_HIT != 0, ma, mm, np.bool_(False)):
            newly[n_new] = v
            n_new += 1
        if (state[v] == FREE) != was_free:
            touched[n_s] = 2 * v + (1 if was_free else 0)
            n_s += 1
    ball_shift_runs(touched, n_s, ma, mm)
    return n_new


@njit(cache=True, nogil=True, _nrt=False)
def finish_swept_frame(g, dirs, depth, cam, fallback, ifb, touched, n_t, ma, mm):
    """The end of a frame that :func:`~opal_explore.sensing.raycast.sweep_rays` rendered and
    swept into the map (``integrate``): its rays left to the plain walk (``fallback`` or
    ``ifb``, sweep order; ``depth`` and ``ray_norms`` in the camera's, ``cam = (ray_norms,
    height, width, inv_res, s_max, s_hit_max)``) are walked from grid coordinates ``g``, then the
    record ``touched[:n_t]`` is applied. Returns ``(n_touched, n_newly_known)`` as
    :func:`integrate_frame` does for the same depth frame."""
    ray_norms, height, width, inv_res, s_max, s_hit_max = cam
    mark = ma.mark
    if dirs.shape[1] != height * width:  # not an image: the camera's order
        height, width = 1, dirs.shape[1]
    for row in range(height):
        for c in range(width):
            r = c * height + row
            if fallback[r] or ifb[r]:
                rp = row * width + c
                s_end, hit = ray_end(depth[rp], ray_norms[rp], inv_res, s_max, s_hit_max)
                n_t = walk_ray(g, (dirs[0, r], dirs[1, r], dirs[2, r]), s_end, hit,
                               (mm.nx, mm.ny, mm.nz), mark, touched, n_t)
    n_new = apply_touched(touched, n_t, ma, mm)
    return n_t, n_new


@njit(cache=True, nogil=True, _nrt=False)
def integrate_frame_plain(g, yaw, unit_dirs, depth, cam, stamp, base, touched, ma, mm):
    """Reference of :func:`integrate_frame` (tests), ``cam = (ray_norms, inv_res, s_max,
    s_hit_max)``: every voxel of every ray walked and
    recorded in touch order, first touches tracked by ``stamp`` (``base`` a miss, ``base + 1``
    a hit); ``newly`` comes out in touch order (:func:`integrate_frame` gives the same set)."""
    gx, gy, gz = g
    cos_yaw, sin_yaw = yaw
    ray_norms, inv_res, s_max, s_hit_max = cam
    nx, ny, nz = mm.nx, mm.ny, mm.nz
    newly = ma.newly
    cap = touched.shape[0]
    hit_stamp = base + 1
    n_t = np.int64(0)  # not a literal: a call typed with Literal[int](0) compiles twice
    for r in range(unit_dirs.shape[0]):
        bx, by, bz = unit_dirs[r, 0], unit_dirs[r, 1], unit_dirs[r, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        dz = bz
        s_end, hit = ray_end(depth[r], ray_norms[r], inv_res, s_max, s_hit_max)
        (ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz,
         fsx, fsy, fsz, rx, ry, rz) = ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, 0.0)
        if not ok or s_in >= s_end:
            continue
        inside = True
        while True:
            if min(tmx, min(tmy, tmz)) > s_end:
                break
            if stamp[flat] < base and n_t < cap:
                stamp[flat] = base
                touched[n_t] = flat
                n_t += 1
            if tmx < tmy:
                if tmx < tmz:
                    tmx += tdx
                    flat += fsx
                    rx -= 1
                    if rx < 0:
                        inside = False
                        break
                else:
                    tmz += tdz
                    flat += fsz
                    rz -= 1
                    if rz < 0:
                        inside = False
                        break
            elif tmy < tmz:
                tmy += tdy
                flat += fsy
                ry -= 1
                if ry < 0:
                    inside = False
                    break
            else:
                tmz += tdz
                flat += fsz
                rz -= 1
                if rz < 0:
                    inside = False
                    break
        if not inside:
            continue
        if stamp[flat] < base:
            if n_t < cap:
                stamp[flat] = hit_stamp if hit else base
                touched[n_t] = flat
                n_t += 1
        elif hit:
            stamp[flat] = hit_stamp
    n_new = 0
    for t in range(n_t):
        v = touched[t]
        if apply_update(v, stamp[v] == hit_stamp, ma, mm, np.bool_(True)):
            newly[n_new] = v
            n_new += 1
    return n_t, n_new


@njit(cache=True, nogil=True, _nrt=False)
def miss_voxels(flat, ma, mm):
    """A miss update of each (distinct) voxel, forced free if it stays above ``l_occ``."""
    logodds, state, newly = ma.logodds, ma.state, ma.newly
    l_miss, l_min, l_max, l_occ = mm.l_miss, mm.l_min, mm.l_max, mm.l_occ
    n_new = 0
    for t in range(flat.shape[0]):
        v = flat[t]
        was_unknown = state[v] == UNKNOWN
        lo = l_occ if was_unknown else float(logodds[v])
        lo = min(max(lo + l_miss, l_min), l_max)
        if lo > l_occ:
            lo = min(max(l_occ + l_miss, l_min), l_max)
        set_voxel(v, lo, np.int64(FREE), ma, mm, np.bool_(True))
        if was_unknown:
            newly[n_new] = v
            n_new += 1
    return n_new


@njit(cache=True, nogil=True, _nrt=False)
def force_states(flat, states, l_free, l_occupied, ma, mm):
    """Set each voxel's state (log-odds 0, ``l_free`` or ``l_occupied``); returns
    ``(n_newly, n_known_delta)``."""
    newly = ma.newly
    n_new = 0
    delta = 0
    for t in range(flat.shape[0]):
        v = flat[t]
        s = states[t]
        lo = 0.0 if s == UNKNOWN else (l_free if s == FREE else l_occupied)
        change = set_voxel(v, lo, np.int64(s), ma, mm, np.bool_(True))
        delta += change
        if change > 0:
            newly[n_new] = v
            n_new += 1
    return n_new, delta


@njit(cache=True, nogil=True)
def recount_blocked(state, off_i, off_j, off_k, nx, ny, nz, out):
    """Brute-force ``blocked`` from scratch (tests; the map keeps it incrementally)."""
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                c = 0
                for o in range(off_i.shape[0]):
                    ii = i + off_i[o]
                    jj = j + off_j[o]
                    kk = k + off_k[o]
                    if not (0 <= ii < nx and 0 <= jj < ny and 0 <= kk < nz):
                        c += 1
                    elif state[(ii * ny + jj) * nz + kk] != FREE:
                        c += 1
                out[(i * ny + j) * nz + k] = c
