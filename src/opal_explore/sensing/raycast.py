"""Depth and RGB frames rendered from the ground-truth Scene by voxel raycasting.

Every ray walks the voxel grid with the DDA of ``raywalk.py`` (shared with the map
integration, so that a depth rendered here ends inside the voxel that the map then marks as
hit). The renderer skips free space exactly: :func:`ray_code` stores, per free voxel, how far a
ray may jump from it without entering an occupied voxel (from a chessboard distance transform
of the scene, computed once per scene), so rays leave the camera's free surroundings and long
empty runs in one step and walk voxel by voxel only near surfaces. The hit found, and its
parameter, are a plain walk's to the last bit (``tests/test_sensing.py`` pins this).

Depth frames are rendered by column sweeps (:func:`sweep_rays`, see ``raywalk.py``), which can
also record the map integration of the frame they render (the simulator's fused sensor,
``sim/sensor.py``). This module knows no map: it writes the map's touch record through
``raywalk.touch``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import leading_zeros
from scipy import ndimage

from opal_explore.camera import CameraModel
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.raywalk import (
    BIG,
    EPS_T,
    HIT_INSET_VOX,
    STOPS_STORE,
    cell_k,
    column_ok,
    column_path,
    column_stops,
    grid_coords,
    order_rows,
    ray_end,
    ray_setup,
    row_range,
    start_rays,
    sweep_work,
    touch,
    trim_run,
)
from opal_explore.world.scene import Scene

CODE_OCCUPIED = 255  # ray_code of an occupied voxel
# A jump still steps through the walk's events (axis by axis, without looking at voxels), so it
# is only worth it for long free runs. Not a setting: every value gives the same hits (a jump
# lands in the walk's own state; tests/test_sensing.py), it only trades speed.
JUMP_MIN_VOX = 6

# Grids up to this many voxels high also get their occupied voxels as one bit mask per grid column
# (:func:`ray_bits`), so that the sweeps find a span's occupied voxels without scanning it.
BITS_MAX_NZ = 64
U1 = np.uint64(1)

BACKGROUND_RGB = (24, 24, 32)  # where an RGB ray hits nothing before leaving the box
NEUTRAL_RGB = (150, 150, 150)  # voxels without a colour
FACE_SHADE = (0.78, 0.90, 1.0, 1.0)  # entered across an x, y, z face, or inside the first voxel


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def cast_one(code, shape, g, dx, dy, dz, s_min, s_max, jumps):
    """The first occupied voxel along one unit ray (see :func:`cast_rays`), jumping over free
    space only when ``jumps``: returns ``(s_hit, flat, face)``, ``flat = -1`` without a hit.

    A jump of ``cv`` voxel units from ``s_in`` processes, axis by axis, every event of the walk
    up to ``s_in + cv`` with the walk's own accumulated parameters: it lands in the very state
    the voxel-by-voxel walk reaches there (re-starting the walk at the jump's end instead
    would round differently and, where a ray passes through a voxel edge, pick the other
    voxel). On a tie the walk processes z, then y, then x: the last one names the face.
    ``shape = (nx, ny, nz)``, ``g = (gx, gy, gz)`` the start in grid coordinates."""
    nx, ny, nz = shape
    gx, gy, gz = g
    (ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz,
     fsx, fsy, fsz, rx, ry, rz) = ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, 0.0)
    if not ok or s_in > s_max:
        return 0.0, -1, 3
    face = 3
    while True:
        cv = code[flat]
        if cv == CODE_OCCUPIED:
            if s_in >= s_min:
                s_exit = min(tmx, min(tmy, tmz))
                return s_in + min(HIT_INSET_VOX, 0.5 * (s_exit - s_in)), flat, face
            return 0.0, -1, 3
        if jumps and cv >= JUMP_MIN_VOX:
            t = s_in + cv
            px, py, pz = -1.0, -1.0, -1.0  # the last event processed on each axis
            cx, cy, cz = 0, 0, 0
            while tmx <= t:
                px = tmx
                tmx += tdx
                cx += 1
            while tmy <= t:
                py = tmy
                tmy += tdy
                cy += 1
            while tmz <= t:
                pz = tmz
                tmz += tdz
                cz += 1
            rx -= cx
            ry -= cy
            rz -= cz
            if rx < 0 or ry < 0 or rz < 0:
                break
            flat += cx * fsx + cy * fsy + cz * fsz
            if cx > 0 and px >= py and px >= pz:
                s_in, face = px, 0
            elif cy > 0 and py >= pz:
                s_in, face = py, 1
            elif cz > 0:
                s_in, face = pz, 2
        elif tmx < tmy:
            if tmx < tmz:
                s_in = tmx
                tmx += tdx
                flat += fsx
                rx -= 1
                face = 0
                if rx < 0:
                    break
            else:
                s_in = tmz
                tmz += tdz
                flat += fsz
                rz -= 1
                face = 2
                if rz < 0:
                    break
        elif tmy < tmz:
            s_in = tmy
            tmy += tdy
            flat += fsy
            ry -= 1
            face = 1
            if ry < 0:
                break
        else:
            s_in = tmz
            tmz += tdz
            flat += fsz
            rz -= 1
            face = 2
            if rz < 0:
                break
        if s_in > s_max:
            break
    return 0.0, -1, 3



@njit(cache=True, nogil=True, _nrt=False)
def cast_rays(code, shape, g, yaw, unit_dirs, s_range, out):
    """First occupied voxel along each body-frame unit ray, yawed by ``yaw = (cos, sin)`` and
    started at grid coordinates ``g = (gx, gy, gz)`` on a grid of ``shape = (nx, ny, nz)``.

    ``code`` is :func:`ray_code` of the scene: the walk jumps over free space it guarantees
    (from the camera's own voxel, and wherever it promises at least :data:`JUMP_MIN_VOX`),
    and steps voxel by voxel elsewhere. Writes per ray the hit parameter (voxel units, inset
    past the entry face, see :data:`HIT_INSET_VOX`), the hit voxel's flat index and the axis
    of the face it was entered through (3 = the walk started in it); ``flat_out = -1`` where no
    occupied voxel is entered at a parameter in ``s_range = (s_min, s_max)`` before the ray
    leaves the box. ``out = (s_hit_out, flat_out, face_out)``.
    """
    cos_yaw, sin_yaw = yaw
    s_min, s_max = s_range
    s_hit_out, flat_out, face_out = out
    for r in range(unit_dirs.shape[0]):
        bx, by, bz = unit_dirs[r, 0], unit_dirs[r, 1], unit_dirs[r, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        s, f, fc = cast_one(code, shape, g, dx, dy, bz, s_min, s_max, True)
        s_hit_out[r] = s
        flat_out[r] = f
        face_out[r] = fc


# ---------------------------------------------------------------------------------------------
# Column sweeps of the renderer (the shared machinery and its contract: ``raywalk.py``).

@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def top_bit(m, lo, hi):
    """The highest set bit of ``m`` (uint64) from ``lo`` to ``hi`` (0 <= lo <= hi < 64), -1 if
    none."""
    y = m & (((U1 << np.uint64(hi)) - U1 + (U1 << np.uint64(hi))) & ~((U1 << np.uint64(lo)) - U1))
    if y == np.uint64(0):
        return np.int64(-1)
    return 63 - np.int64(leading_zeros(y))


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def occupied_run(code, bits, col, base, kk, k_bot):
    """The next run of occupied voxels of grid column ``col`` (flat start ``base``) at or below
    k index ``kk`` and down to ``k_bot``: ``(b, a)``, its top and bottom k, ``b = -1`` if none.
    From the column's bit mask (:func:`ray_bits`) when there is one, else by scanning ``code``."""
    if bits.shape[0] > 0:
        m = bits[col]
        b = top_bit(m, k_bot, kk)
        if b < 0:
            return np.int64(-1), np.int64(0)
        f = top_bit(~m, k_bot, b)  # the highest free voxel below the run
        return b, f + 1 if f >= 0 else k_bot
    while kk >= k_bot and code[base + kk] != CODE_OCCUPIED:
        kk -= 1
    if kk < k_bot:
        return np.int64(-1), np.int64(0)
    b = kk
    while kk >= k_bot and code[base + kk] == CODE_OCCUPIED:
        kk -= 1
    return b, kk + 1


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def hit_in_cell(code, base, r, q, k1, k2, k0, s_min, sw):
    """The first occupied voxel of ray ``r`` in cell ``q`` of its path, from k index ``k1``
    (where it enters) to ``k2``: ``(found, certain, s_hit, flat, face)``. Without an occupied
    voxel ``found`` is false; a hit nearer than ``s_min`` is found with ``flat = -1``.
    Also returns the hit voxel's entry and exit parameters ``(s_in, s_exit)``."""
    tm0, td, e_ax, e_n, x_ax, x_n = sw.tm0, sw.td, sw.e_ax, sw.e_n, sw.x_ax, sw.x_n
    sz = 1 if k2 >= k1 else -1
    kk = k1
    while code[base + kk] != CODE_OCCUPIED:
        if kk == k2:
            return False, True, 0.0, -1, 3, 0.0, 0.0
        kk += sz
    nz_ev = abs(kk - k0)  # z events before the hit voxel's exit
    if kk == k1:  # entered through the cell's xy face (or the walk starts in it)
        ax = e_ax[q]
        if ax < 0:
            s_in, face, exact = 0.0, 3, True
        else:
            s_in, face, exact = tm0[ax, r] + e_n[q] * td[ax, r], ax, e_n[q] == 0
    else:
        s_in, face, exact = tm0[2, r] + (nz_ev - 1) * td[2, r], 2, nz_ev == 1
    s_exit = tm0[2, r] + nz_ev * td[2, r] if td[2, r] < BIG else BIG
    if x_ax[q] >= 0:
        s_exit = min(s_exit, tm0[x_ax[q], r] + x_n[q] * td[x_ax[q], r])
    if not exact and abs(s_in - s_min) <= EPS_T:
        return True, False, 0.0, -1, 3, 0.0, 0.0
    if s_in < s_min:
        return True, True, 0.0, -1, 3, 0.0, 0.0
    return (True, True, s_in + min(HIT_INSET_VOX, 0.5 * (s_exit - s_in)), base + kk, face, s_in,
            s_exit)



# one kernel, long: the rows of one cell span share a dozen running indices that a split would pass back and forth
@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def sweep_run(code, bits, col, base, q, lo, hi, c, height, width, k0, s_min, sw, out, n_nv):
    """Rows ``lo..hi`` (consecutive, less than a voxel apart, crossing cell ``q`` of image
    column ``c``): record the rows that hit something in the cell and append the runs of rows
    that go on to ``nv_lo, nv_hi``; returns the new number of runs. Undecidable rows go to the
    plain walk (``fallback``). ``out``: :func:`sweep_rays`' ``s_hit_out, flat_out, face_out``;
    the hits also go to ``sw.hit_*, sw.ent_*``. ``bits``: :func:`ray_bits` of the scene, ``col``
    the cell's grid column (``base = col * nz``).

    Only rows near an occupied voxel of the span are looked at one by one: for each run of
    occupied voxels, from the first row whose range may reach it to the last, and beyond them
    to a row that certainly does not (the rows farther out then do not either).
    """
    s_hit_out, flat_out, face_out = out
    kin, kout, done, fallback = sw.kin, sw.kout, sw.done, sw.fallback
    nv_lo, nv_hi, win = sw.nv_lo, sw.nv_hi, sw.win
    hit_q, hit_k, hit_lo, hit_hi = sw.hit_q, sw.hit_k, sw.hit_lo, sw.hit_hi
    ent_q, ent_k, ifb = sw.ent_q, sw.ent_k, sw.ifb
    lo, hi = trim_run(lo, hi, q, c, height, k0, sw, fallback)
    if lo > hi:
        return n_nv
    k_top = max(kin[lo], kout[lo])  # the span of the run's k ranges
    k_bot = min(kin[hi], kout[hi])
    n_win = 0  # windows of rows to look at, top to bottom
    kk = k_top
    while kk >= k_bot:
        b, a = occupied_run(code, bits, col, base, kk, k_bot)  # a run of occupied voxels
        if b < 0:
            break
        kk = a - 1
        if a == k_bot and b < k_top:  # the bottom rows reach it: walk up from hi
            w1 = hi
            w0 = hi
            while w0 >= lo:
                if (row_range(w0, q, c, height, k0, sw) and min(kin[w0], kout[w0]) > b):
                    break
                w0 -= 1
            w0 += 1
        elif b == k_top and a > k_bot:  # the top rows reach it: walk down from lo
            w0 = lo
            w1 = lo
            while w1 <= hi:
                if (row_range(w1, q, c, height, k0, sw) and max(kin[w1], kout[w1]) < a):
                    break
                w1 += 1
            w1 -= 1
        elif a == k_bot:  # the whole span: every row
            w0 = lo
            w1 = hi
        else:  # inside the span: find the rows around it
            x, y = lo, hi  # the first row whose range reaches down to b
            while x < y:
                mid = (x + y) // 2
                row_range(mid, q, c, height, k0, sw)
                if min(kin[mid], kout[mid]) <= b:
                    y = mid
                else:
                    x = mid + 1
            w0 = x - 1
            while w0 >= lo:
                if (row_range(w0, q, c, height, k0, sw) and min(kin[w0], kout[w0]) > b):
                    break
                w0 -= 1
            w0 += 1
            x, y = max(w0, lo), hi  # the last row whose range reaches up to a
            while x < y:
                mid = (x + y + 1) // 2
                row_range(mid, q, c, height, k0, sw)
                if max(kin[mid], kout[mid]) >= a:
                    x = mid
                else:
                    y = mid - 1
            w1 = max(x, w0) + 1
            while w1 <= hi:
                if (row_range(w1, q, c, height, k0, sw) and max(kin[w1], kout[w1]) < a):
                    break
                w1 += 1
            w1 -= 1
        if n_win > 0 and w0 <= win[n_win - 1, 1] + 1:  # overlaps the window before
            win[n_win - 1, 1] = max(win[n_win - 1, 1], w1)
        elif w0 <= w1:
            win[n_win, 0] = w0
            win[n_win, 1] = w1
            n_win += 1
    start = lo  # first row of the current run of rows that go on
    for w in range(n_win):
        for row in range(max(win[w, 0], start), win[w, 1] + 1):
            r = c * height + row
            if not row_range(row, q, c, height, k0, sw):
                fallback[r] = True
                stop = True
            else:
                found, certain, s, f, fc, s_lo, s_hi = hit_in_cell(
                    code, base, r, q, kin[row], kout[row], k0, s_min, sw)
                stop = found or not certain
                if not certain:
                    fallback[r] = True
                elif found:
                    rp = row * width + c  # the camera's order
                    s_hit_out[rp] = s
                    flat_out[rp] = f
                    face_out[rp] = fc
                    done[row] = True
                    ent_q[r] = q
                    ent_k[r] = kin[row]
                    if f >= 0:
                        hit_q[r] = q
                        hit_k[r] = f - base
                        hit_lo[r] = s_lo
                        hit_hi[r] = s_hi
                    else:  # nearer than s_min: depth 0, which the map clears through
                        ifb[r] = True
            if stop:
                if row > start:
                    nv_lo[n_nv] = start
                    nv_hi[n_nv] = row - 1
                    n_nv += 1
                start = row + 1
    if start <= hi:
        nv_lo[n_nv] = start
        nv_hi[n_nv] = hi
        n_nv += 1
    return n_nv


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def touch_run(lo, hi, q, c, height, k0, single, base, sw, mark, touched, n_t):
    """Record the misses of rows ``lo..hi`` of image column ``c``, which cross the whole cell
    ``q`` (grid column ``base``): the span between the top row's and the bottom row's k range
    (adjacent rows overlap), or each row's own range where rows are more than a voxel apart
    (``single``). Rows whose range is undecidable go to ``ifb``. Returns the new ``n_t``."""
    kin, kout, ifb = sw.kin, sw.kout, sw.ifb
    lo, hi = trim_run(lo, hi, q, c, height, k0, sw, ifb)
    if lo > hi:
        return n_t
    if single and lo < hi:
        for row in range(lo, hi + 1):
            if not row_range(row, q, c, height, k0, sw):
                ifb[c * height + row] = True
                continue
            for kk in range(min(kin[row], kout[row]), max(kin[row], kout[row]) + 1):
                n_t = touch(base + kk, np.bool_(False), mark, touched, n_t)
        return n_t
    for kk in range(min(kin[hi], kout[hi]), max(kin[lo], kout[lo]) + 1):
        n_t = touch(base + kk, np.bool_(False), mark, touched, n_t)
    return n_t


# one kernel, long: the column loop keeps each column's walk state in registers (pieces returning it as tuples would not)
@njit(cache=True, nogil=True, _nrt=False)
def sweep_rays(code, bits, shape, g, yaw, cam, fresh, sw, out, rec):
    """:func:`cast_rays` by column sweeps: the plain walk's hit voxel and face for every ray,
    its parameter within 1e-12 (see the section's comment), from grid coordinates ``g = (gx,
    gy, gz)`` at ``yaw = (cos, sin)`` on a grid of ``shape = (nx, ny, nz)``; ``code`` and
    ``bits`` are :func:`ray_code` and :func:`ray_bits` of the scene.

    ``cam = (slope_step, height, width, s_min, s_max, ray_norms, depth_scale)``: the camera's
    column slopes, image size, range (voxel units), each pixel's ray norm and ``resolution /
    norm`` (camera order). ``sw``: :class:`~opal_explore.raywalk.SweepArrays` (the body rays in
    the sweep's order; ``fresh``: ``dirs, tm0, td, ad`` already hold this pose's rays). Each
    ray's stop at ``s_max`` (``stop_*``) and the cell, k index, entry and exit parameter of the
    voxel the sweep hits (``hit_*``, ``hit_q = -1`` if none) are kept there for the map
    integration of this pose (:func:`~opal_explore.raywalk.column_stops`), and so is the k index
    at which each ray enters the cell it stops in (``ent_k`` of cell ``ent_q``, -1 if unknown).
    ``out = (s_hit, flat, face, depth)``, camera order: the hit parameter, voxel and face, and
    the frame's z-depth in metres, float32 (``s_hit * depth_scale``).

    ``rec = (integrate, inv_res, s_hit_max, mark, touched)``: with ``integrate``, the sweep also
    records the map integration of that depth frame (:func:`~opal_explore.mapping.kernels.
    integrate_frame`'s touches, into ``mark`` and ``touched``) and returns their number: in each
    cell, the span of every run of rows that go on; at the end of each column, each row's own
    voxels in the cell it stops in, the hit voxel a hit when the depth, read back as the map
    reads it (:func:`~opal_explore.raywalk.ray_end`), ends certainly inside it. Rays it cannot
    decide go to ``ifb``: :func:`~opal_explore.mapping.kernels.finish_swept_frame` walks them
    (and the renderer's ``fallback``) and applies the record."""
    nx, ny, nz = shape
    gx, gy, gz = g
    cos_yaw, sin_yaw = yaw
    slope_step, height, width, s_min, s_max, ray_norms, depth_scale = cam
    s_hit_out, flat_out, face_out, depth_out = out
    integrate, inv_res, s_hit_max, mark, touched = rec
    rays, dirs, s_end, fallback, ifb = sw.rays, sw.dirs, sw.s_end, sw.fallback, sw.ifb
    c_i, c_j, x_ax, x_n, tm0, td = sw.c_i, sw.c_j, sw.x_ax, sw.x_n, sw.tm0, sw.td
    q_dead, k_last, order, done, kq, kout = sw.q_dead, sw.k_last, sw.order, sw.done, sw.kq, sw.kout
    iv_lo, iv_hi, nv_lo, nv_hi = sw.iv_lo, sw.iv_hi, sw.nv_lo, sw.nv_hi
    stop_q, hit_q, hit_k, hit_lo, hit_hi = sw.stop_q, sw.hit_q, sw.hit_k, sw.hit_lo, sw.hit_hi
    ent_q, ent_k = sw.ent_q, sw.ent_k
    n_rays = rays.shape[1]
    for r in range(n_rays):
        s_hit_out[r] = 0.0
        flat_out[r] = -1
        face_out[r] = 3
        s_end[r] = s_max
        fallback[r] = False
        stop_q[r] = -1
        hit_q[r] = -1
        ent_q[r] = -1
        ifb[r] = False
    n_t = np.int64(0)  # not a literal: a call typed with Literal[int](0) compiles twice
    n_cols = width
    if n_rays != height * width:  # not an image: the camera's order, no sweeps
        height, width, n_cols = 1, n_rays, 0
    if not fresh:
        start_rays(gx, gy, gz, cos_yaw, sin_yaw, sw)
    if not (0.0 < gx < nx and 0.0 < gy < ny and 0.0 < gz < nz) or n_cols == 0:
        for r in range(n_rays):
            fallback[r] = True
        n_cols = 0
    i0 = int(math.floor(gx))
    j0 = int(math.floor(gy))
    k0 = int(math.floor(gz))
    hits = (s_hit_out, flat_out, face_out)
    for c in range(n_cols):
        ok = slope_step[c] >= 0.0 and column_ok(c, height, cos_yaw, sin_yaw, sw)
        q_top = -1
        if ok:
            ok, q_top = column_stops(c, height, i0, j0, k0, nx, ny, nz, sw, np.int64(STOPS_STORE),
                                     s_max)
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
            done[row] = False
            kq[row] = -2
        rep = c * height + height // 2
        lam_rep = math.sqrt(dirs[0, rep] ** 2 + dirs[1, rep] ** 2)
        pos = 0
        for q in range(q_top + 1):
            col = c_i[q] * ny + c_j[q]
            base = col * nz
            p0 = pos
            while pos < n_live and q_dead[order[pos]] == q:
                pos += 1
            # rows crossing the whole cell, in runs without the rows that stop here
            single = False
            if n_iv > 0:
                h_out = (tm0[x_ax[q], rep] + x_n[q] * td[x_ax[q], rep]) * lam_rep
                single = slope_step[c] * h_out >= 1.0 - 1e-6
            n_nv = np.int64(0)
            p = p0
            for a in range(n_iv):
                lo, hi = iv_lo[a], iv_hi[a]
                while p < pos and order[p] < lo:
                    p += 1
                cur = lo
                while cur <= hi:
                    end = hi
                    nxt = hi + 1
                    if p < pos and order[p] <= hi:
                        end = order[p] - 1
                        nxt = order[p] + 1
                        p += 1
                    while cur <= end:  # rows more than a voxel apart here (single): a run each
                        last = cur if single else end
                        n_nv = sweep_run(code, bits, col, base, q, cur, last, c, height, width,
                                         k0, s_min, sw, hits, n_nv)
                        cur = last + 1
                    cur = nxt
            for a in range(n_nv):
                iv_lo[a] = nv_lo[a]
                iv_hi[a] = nv_hi[a]
            n_iv = n_nv
            if integrate:  # the map: rows that go on cross the whole cell
                for a in range(n_iv):
                    n_t = touch_run(iv_lo[a], iv_hi[a], q, c, height, k0, single, base, sw,
                                    mark, touched, n_t)
            # rows that stop in this cell: their own range
            for p in range(p0, pos):
                row = order[p]
                r = c * height + row
                if fallback[r] or done[row]:
                    continue
                if kq[row] == q - 1 and q > 0:
                    k1, ok1 = kout[row], True
                else:
                    k1, ok1 = cell_k(r, q, tm0, td, sw.ad, k0, sw.szs[row], sw.e_ax, sw.e_n)
                if not ok1:
                    fallback[r] = True
                    continue
                ent_q[r] = q
                ent_k[r] = k1
                found, certain, s, f, fc, s_lo, s_hi = hit_in_cell(
                    code, base, r, q, k1, k_last[row], k0, s_min, sw)
                if not certain:
                    fallback[r] = True
                elif found:
                    rp = row * width + c
                    s_hit_out[rp] = s
                    flat_out[rp] = f
                    face_out[rp] = fc
                    if f >= 0:
                        hit_q[r] = q
                        hit_k[r] = f - base
                        hit_lo[r] = s_lo
                        hit_hi[r] = s_hi
                    else:
                        ifb[r] = True
            if n_iv == 0:  # every row has stopped, hit or gone to the plain walk: no cell
                break  # beyond holds a row (half a frame's cells in an office)
        if integrate:  # the map: each row's voxels in the cell it stops in
            for row in range(height):
                r = c * height + row
                if fallback[r] or ifb[r]:
                    continue
                rp = row * width + c
                q = ent_q[r]
                is_hit = flat_out[rp] >= 0
                if is_hit:
                    k2 = hit_k[r]
                    d32 = np.float32(s_hit_out[rp] * depth_scale[rp])
                    se, ends = ray_end(d32, ray_norms[rp], inv_res, s_max, s_hit_max)
                    ok = ends and hit_lo[r] + EPS_T < se < hit_hi[r] - EPS_T
                else:  # no return: to its stop at s_max
                    k2 = k_last[row]
                    ok = q == q_dead[row]
                if q < 0 or not ok:
                    ifb[r] = True
                    continue
                base = (c_i[q] * ny + c_j[q]) * nz
                k1 = ent_k[r]
                sz = 1 if k2 >= k1 else -1
                kk = k1
                for _ in range(abs(k2 - k1) + 1):  # not range(k1, k2 + sz, sz): a division
                    n_t = touch(base + kk, is_hit and kk == k2, mark, touched, n_t)
                    kk += sz
    for row in range(height):  # the rest by the plain walk (its jumps change no bit of it)
        for c in range(width):
            r = c * height + row
            if fallback[r]:
                s, f, fc = cast_one(code, shape, g, dirs[0, r], dirs[1, r],
                                    dirs[2, r], s_min, s_max, True)
                rp = row * width + c
                s_hit_out[rp] = s
                flat_out[rp] = f
                face_out[rp] = fc
    for r in range(n_rays):  # the camera's order
        depth_out[r] = np.float32(s_hit_out[r] * depth_scale[r])
    return n_t


def ray_code(scene: Scene) -> np.ndarray:
    """Flat uint8 ray-walk code of the scene, kept in ``scene.cache`` (rebuilt if ``occupied``
    is replaced; call ``scene.cache.pop("sensing.ray_code")`` after editing it in place).

    255 marks an occupied voxel; a free voxel holds how far (voxel units) a ray may jump from
    anywhere in it without entering an occupied voxel: ``floor(c - sqrt(3))`` with ``c`` the
    chessboard distance to the nearest occupied voxel (a lower bound of the Euclidean distance
    between centres; ``sqrt(3)`` covers both cubes' half-diagonals).
    """
    cache = scene.cache
    cached = cache.get("sensing.ray_code")
    if cached is not None and cached[0] is scene.occupied:
        return cached[1]
    occ = np.asarray(scene.occupied, dtype=bool)
    if occ.shape != tuple(scene.grid.shape):
        raise OpalInputError(f"scene {scene.name!r}: occupied has shape {occ.shape}, grid {scene.grid.shape}")
    if occ.any():
        cheb = ndimage.distance_transform_cdt(~occ, metric="chessboard")
        code = np.clip(np.floor(cheb - math.sqrt(3.0)), 0, CODE_OCCUPIED - 1).astype(np.uint8)
        code[occ] = CODE_OCCUPIED
    else:
        code = np.full(occ.shape, CODE_OCCUPIED - 1, dtype=np.uint8)
    code = np.ascontiguousarray(code).reshape(-1)
    cache["sensing.ray_code"] = (scene.occupied, code)
    return code


def ray_bits(scene: Scene) -> np.ndarray:
    """Flat uint64 ``(nx * ny,)``: per grid column ``(i, j)`` of the scene its occupied voxels,
    bit k for voxel k, kept in ``scene.cache`` as :func:`ray_code` is. Empty for grids higher than
    :data:`BITS_MAX_NZ` voxels (the sweeps then scan :func:`ray_code`)."""
    cache = scene.cache
    cached = cache.get("sensing.ray_bits")
    if cached is not None and cached[0] is scene.occupied:
        return cached[1]
    nx, ny, nz = (int(n) for n in scene.grid.shape)
    bits = np.zeros(nx * ny if nz <= BITS_MAX_NZ else 0, dtype=np.uint64)
    if bits.size:
        occ = np.asarray(scene.occupied, dtype=bool).reshape(nx * ny, nz)
        for k in range(nz):  # a slice at a time: no (nx, ny, nz) uint64 temporary
            bits |= occ[:, k].astype(np.uint64) << np.uint64(k)
    cache["sensing.ray_bits"] = (scene.occupied, bits)
    return bits


_NO_RECORD = (np.zeros(1, dtype=np.uint8), np.zeros(1, dtype=np.int64), 0.0)  # sweeps alone


def cast_pose(scene: Scene, pose: Pose, unit_dirs: np.ndarray, min_range_m: float,
          max_range_m: float, camera: CameraModel | None = None,
          record: tuple[np.ndarray, np.ndarray, float] | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, int]:
    """First hits of ``unit_dirs`` from one pose: ``(s_hit, flat, face, depth, n_touched)`` per
    ray. With the ``camera`` whose depth rays these are, by column sweeps (:func:`sweep_rays`;
    ``depth`` the (H, W) frame), recording the map integration of the frame if ``record =
    (mark, touched, s_hit_max)`` is given (``n_touched``, see ``sim/sensor.py``); else by walks
    with jumps (:func:`cast_rays`; no depth)."""
    grid = scene.grid
    code = ray_code(scene)
    res = grid.resolution
    gt = grid_coords(grid, pose)
    n = unit_dirs.shape[0]
    s_hit = np.empty(n, dtype=np.float64)
    flat = np.empty(n, dtype=np.int64)
    face = np.empty(n, dtype=np.int8)
    shape = tuple(int(v) for v in grid.shape)
    yaw = (math.cos(pose.yaw), math.sin(pose.yaw))
    if camera is None:
        cast_rays(code, shape, gt, yaw, unit_dirs, (min_range_m / res, max_range_m / res),
                  (s_hit, flat, face))
        return s_hit, flat, face, None, 0
    w = sweep_work(camera, grid.shape)
    fresh = w.start(gt, *yaw)
    depth = np.empty((camera.height_px, camera.width_px), dtype=np.float32)
    mark, touched, s_hit_max = _NO_RECORD if record is None else record
    cam = (camera.column_slope_step, camera.height_px, camera.width_px, min_range_m / res,
           max_range_m / res, camera.ray_norms, w.depth_scale(res, camera.ray_norms))
    n_t = sweep_rays(code, ray_bits(scene), shape, gt, yaw, cam, fresh, w.arrays, (s_hit, flat, face, depth.reshape(-1)),
                     (record is not None, 1.0 / res, float(s_hit_max), mark, touched))
    w.stops_key = w.pose_key + (max_range_m / res,)
    return s_hit, flat, face, depth, int(n_t)


def render_depth(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) float32 z-depth in metres of the first occupied voxel along each pixel's ray.

    0.0 where nothing is hit within ``max_range_m`` of ray length, the ray leaves the box
    first, or the hit is nearer than ``min_range_m``. The depth point lies just inside the hit
    voxel (see :data:`HIT_INSET_VOX`).
    """
    return cast_pose(scene, pose, camera.unit_dirs, camera.min_range_m, camera.max_range_m,
                 camera)[3]


def render_hits(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) int64 flat index of the voxel each depth pixel hits, -1 where depth is 0."""
    _, flat, _, _, _ = cast_pose(scene, pose, camera.unit_dirs, camera.min_range_m,
                             camera.max_range_m, camera)
    return flat.reshape(camera.height_px, camera.width_px)


def render_rgb(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """uint8 (rgb_height_px, rgb_width_px, 3) image of the scene's voxel colours.

    The RGB camera shares the depth camera's mount and field of view but sees to the box
    boundary (no range limit). Faces are shaded by their axis so that geometry reads in a flat
    colour; voxels without colour are neutral grey, pixels that hit nothing a dark background.
    """
    grid = scene.grid
    far_m = float(np.linalg.norm(grid.upper - grid.origin_array)) + grid.resolution
    _, flat, face, _, _ = cast_pose(scene, pose, camera.rgb_unit_dirs, 0.0, far_m)
    hit = flat >= 0
    rgb = np.empty((flat.size, 3), dtype=np.float32)
    rgb[:] = BACKGROUND_RGB
    if scene.colors is None:
        base = np.broadcast_to(np.asarray(NEUTRAL_RGB, dtype=np.float32), (int(hit.sum()), 3))
    else:
        base = scene.colors.reshape(-1, 3)[flat[hit]].astype(np.float32)
    shade = np.asarray(FACE_SHADE, dtype=np.float32)[face[hit]]
    rgb[hit] = base * shade[:, None]
    out = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    return out.reshape(camera.rgb_height_px, camera.rgb_width_px, 3)
