"""Depth and RGB frames rendered from the ground-truth Scene by voxel raycasting.

Every ray walks the voxel grid with the Amanatides–Woo DDA ("A fast voxel traversal algorithm
for ray tracing", 1987) on flat indices. :func:`ray_setup` is shared with the map integration
(``mapping/kernels.py``), so that the renderer and the map walk the very same voxels with the
very same parameters: a depth rendered here ends inside the voxel that the map then marks as hit.
(numba's cache does not see edits of a function inlined from another file: after changing
``ray_setup``, delete ``mapping/__pycache__``.)

The renderer skips free space exactly: :func:`ray_code` stores, per free voxel, how far a ray
may jump from it without entering an occupied voxel (from a chessboard distance transform of
the scene, computed once per scene), so rays leave the camera's free surroundings and long
empty runs in one step and walk voxel by voxel only near surfaces. The hit found, and its
parameter, are a plain walk's to the last bit (``tests/test_sensing.py`` pins this).

Parameters along a ray are in voxel units (``s = t / resolution``, t the Euclidean length in
metres) and grid coordinates (``g = (p - origin) / resolution``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.sensing.camera import CameraModel
from opal_explore.world.scene import Scene

if TYPE_CHECKING:
    from opal_explore.mapping.occupancy import OccupancyMap, Update

BIG = 1.0e30  # "never" for a DDA axis the ray does not move along

# A rendered depth lies this far (voxel units) inside the hit voxel, past its entry face, or at
# half the ray's chord through the voxel if that is shorter. The map then finds the end point
# strictly inside the hit voxel despite float32 depth rounding (≈ 1e-6 voxel at 5 m), instead
# of on the shared face, where rounding would pick either voxel.
HIT_INSET_VOX = 0.01

CODE_OCCUPIED = 255  # ray_code of an occupied voxel
# A jump still steps through the walk's events (axis by axis, without looking at voxels), so it
# is only worth it for long free runs.
JUMP_MIN_VOX = 6

BACKGROUND_RGB = (24, 24, 32)  # where an RGB ray hits nothing before leaving the box
NEUTRAL_RGB = (150, 150, 150)  # voxels without a colour
FACE_SHADE = (0.78, 0.90, 1.0, 1.0)  # entered across an x, y, z face, or inside the first voxel


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def cast_one(code, nx, ny, nz, gx, gy, gz, dx, dy, dz, s_min, s_max, jumps):
    """The first occupied voxel along one unit ray (see :func:`cast_rays`), jumping over free
    space only when ``jumps``: returns ``(s_hit, flat, face)``, ``flat = -1`` without a hit.

    A jump of ``cv`` voxel units from ``s_in`` processes, axis by axis, every event of the walk
    up to ``s_in + cv`` with the walk's own accumulated parameters: it lands in the very state
    the voxel-by-voxel walk reaches there (re-starting the walk at the jump's end instead
    would round differently and, where a ray passes through a voxel edge, pick the other
    voxel). On a tie the walk processes z, then y, then x: the last one names the face."""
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
def cast_rays(code, nx, ny, nz, gx, gy, gz, cos_yaw, sin_yaw, unit_dirs, s_min, s_max,
              s_hit_out, flat_out, face_out):
    """First occupied voxel along each body-frame unit ray, yawed and started at ``g``.

    ``code`` is :func:`ray_code` of the scene: the walk jumps over free space it guarantees
    (from the camera's own voxel, and wherever it promises at least :data:`JUMP_MIN_VOX`),
    and steps voxel by voxel elsewhere. Writes per ray the hit parameter (voxel units, inset
    past the entry face, see :data:`HIT_INSET_VOX`), the hit voxel's flat index and the axis
    of the face it was entered through (3 = the walk started in it); ``flat_out = -1`` where no
    occupied voxel is entered at a parameter in ``[s_min, s_max]`` before the ray leaves the box.
    """
    for r in range(unit_dirs.shape[0]):
        bx, by, bz = unit_dirs[r, 0], unit_dirs[r, 1], unit_dirs[r, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        s, f, fc = cast_one(code, nx, ny, nz, gx, gy, gz, dx, dy, bz, s_min, s_max, True)
        s_hit_out[r] = s
        flat_out[r] = f
        face_out[r] = fc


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

# The map integration's record of one frame (``mapping/kernels.py``) lives here, because the
# fused sweep (:func:`sweep_rays` with ``integrate``) records the map's touches as it renders.
# ``mark`` bits, one byte per map voxel. MARK_SATURATED is kept between frames: a miss would
# change nothing (``miss_is_noop``), so the integration does not record the voxel. The other
# two live only while a frame is integrated and are cleared when its updates are applied.
MARK_SATURATED = 1
MARK_TOUCHED = 2
MARK_HIT = 4
MARK_KEEP = MARK_SATURATED


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def ray_end(d, norm, inv_res, s_max, s_hit_max):
    """Where the map integration ends a ray of depth ``d`` (metres, its pixel's ray of norm
    ``norm``): ``(s_end, hit)`` in voxel units. A depth > 0 whose ray is no longer than
    ``s_hit_max`` ends in a hit; anything else (0, negative, NaN, too long) clears to ``s_max``."""
    if d > 0.0:
        s_len = d * norm * inv_res
        if s_len <= s_hit_max:
            return s_len, True
    return s_max, False


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def start_rays(gx, gy, gz, cos_yaw, sin_yaw, rays, dirs, tm0, td, ad):
    """World direction of every ray (its yawed body ray) and the start of its walk from inside
    the box: first event parameter ``tm0``, step ``td`` and ``|d|`` per axis — the values of
    :func:`ray_setup` (``|1 / d|`` is its ``-1 / d`` exactly). Arrays ``(3, n)`` in the sweep's
    ray order (:class:`SweepWork`), written without branches so that the loop vectorises."""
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


@njit(cache=True, nogil=True, inline="always")
def column_ok(c, height, cos_yaw, sin_yaw, rays, dirs):
    """Whether the rows of image column ``c`` share their horizontal direction closely enough
    (relative rounding of their x and y components far below :data:`EPS_REL`) for one path."""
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


@njit(cache=True, nogil=True, inline="always")
def column_stops(c, height, i0, j0, k0, nx, ny, nz, dirs, tm0, td, ad, s_end, fallback,
                 q_dead, k_last, kind, szs, mode, s_ref, stop_q, stop_k, stop_kind, hit_q, hit_k,
                 hit_lo, hit_hi):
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
            cx, okx = count_events(tzx, rzb == 0, True, tm0[0, r], td[0, r], ad[0, r])
            cy, oky = count_events(tzx, rzb == 0, True, tm0[1, r], td[1, r], ad[1, r])
            q = cx + cy
            kl = nz - 1 if sz > 0 else 0
            ok = okx and oky
            kd = 1
        elif xy_out:
            cz, ok = count_events(txy, exit_n == 0, False, tm0[2, r], td[2, r], ad[2, r])
            if exit_ax == 0:
                co, oko = count_events(txy, exit_n == 0, False, tm0[1, r], td[1, r], ad[1, r])
                q = rxb + co
            else:
                co, oko = count_events(txy, exit_n == 0, True, tm0[0, r], td[0, r], ad[0, r])
                q = ryb + co
            ok = ok and oko
            kl = k0 + sz * cz
            kd = 1
        else:
            cx, okx = count_events(se, True, False, tm0[0, r], td[0, r], ad[0, r])
            cy, oky = count_events(se, True, False, tm0[1, r], td[1, r], ad[1, r])
            cz, okz = count_events(se, True, False, tm0[2, r], td[2, r], ad[2, r])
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


@njit(cache=True, nogil=True, inline="always")
def column_path(c, height, i0, j0, nx, ny, dirs, tm0, td, q_top, c_i, c_j, e_ax, e_n,
                x_ax, x_n):
    """The path of image column ``c``: grid columns ``(c_i, c_j)`` of cells 0..q_top, each with
    the xy event that enters it (axis ``e_ax``, -1 for the camera's cell; index ``e_n``) and the
    one that leaves it (``x_ax``, -1 if none; ``x_n``), in the order of the middle row, with a
    margin that makes it every row's order. Returns the number of cells (fewer than q_top + 1
    if the path leaves the box first), or -1 if an order cannot be decided."""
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


@njit(cache=True, nogil=True, inline="always")
def cell_k(r, q, tm0, td, ad, k0, sz, c_ax, c_n):
    """The k index of ray ``r`` at an xy event of its column's path, and whether it is certain:
    right after it enters cell ``q`` (``c_ax, c_n`` the entry events) or right before it leaves
    it (the exit events). z events at or before that parameter come first."""
    ax = c_ax[q]
    if ax < 0:  # cell 0 has no entry event: the walk starts in the camera's voxel
        return k0, True
    n = c_n[q]
    t = tm0[ax, r] + n * td[ax, r]
    kc, ok = count_events(t, n == 0, False, tm0[2, r], td[2, r], ad[2, r])
    return k0 + sz * kc, ok


@njit(cache=True, nogil=True, inline="always")
def row_range(row, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout, kq):
    """k range of a row crossing cell ``q`` into ``kin, kout``, and whether it is certain. A
    certain range is remembered (``kq[row] = q``): leaving cell q - 1 is entering cell q."""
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


@njit(cache=True, nogil=True, inline="always")
def trim_run(lo, hi, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout, kq,
             walk):
    """The run of rows ``lo..hi`` in cell ``q`` without its end rows whose k range is
    undecidable (those go to ``walk``, a per-ray flag of the plain walk): the new ``(lo, hi)``,
    ``lo > hi`` if none is left."""
    while lo <= hi and not row_range(lo, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax,
                                     x_n, kin, kout, kq):
        walk[c * height + lo] = True
        lo += 1
    while hi > lo and not row_range(hi, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax,
                                    x_n, kin, kout, kq):
        walk[c * height + hi] = True
        hi -= 1
    return lo, hi


@njit(cache=True, nogil=True, inline="always")
def hit_in_cell(code, base, r, q, k1, k2, tm0, td, e_ax, e_n, x_ax, x_n, k0, s_min):
    """The first occupied voxel of ray ``r`` in cell ``q`` of its path, from k index ``k1``
    (where it enters) to ``k2``: ``(found, certain, s_hit, flat, face)``. Without an occupied
    voxel ``found`` is false; a hit nearer than ``s_min`` is found with ``flat = -1``.
    Also returns the hit voxel's entry and exit parameters ``(s_in, s_exit)``."""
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


@njit(cache=True, nogil=True, inline="always")
def sweep_run(code, base, q, lo, hi, c, height, width, tm0, td, ad, k0, szs, e_ax, e_n, x_ax,
              x_n, s_min, kin, kout, kq, done, fallback, out, nv_lo, nv_hi, n_nv, win):
    """Rows ``lo..hi`` (consecutive, less than a voxel apart, crossing cell ``q`` of image
    column ``c``): record the rows that hit something in the cell and append the runs of rows
    that go on to ``nv_lo, nv_hi``; returns the new number of runs. Undecidable rows go to the
    plain walk (``fallback``). ``out``: :func:`sweep_rays`' ``s_hit_out, flat_out, face_out``
    and ``hit_q, hit_k, hit_lo, hit_hi, ent_q, ent_k, ifb`` (a call takes at most 30 arguments
    in numba).

    Only rows near an occupied voxel of the span are looked at one by one: for each run of
    occupied voxels, from the first row whose range may reach it to the last, and beyond them
    to a row that certainly does not (the rows farther out then do not either).
    """
    s_hit_out, flat_out, face_out, hit_q, hit_k, hit_lo, hit_hi, ent_q, ent_k, ifb = out
    lo, hi = trim_run(lo, hi, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout,
                      kq, fallback)
    if lo > hi:
        return n_nv
    k_top = max(kin[lo], kout[lo])  # the span of the run's k ranges
    k_bot = min(kin[hi], kout[hi])
    n_win = 0  # windows of rows to look at, top to bottom
    kk = k_top
    while kk >= k_bot:
        if code[base + kk] != CODE_OCCUPIED:
            kk -= 1
            continue
        b = kk  # a run of occupied voxels, b down to a
        while kk >= k_bot and code[base + kk] == CODE_OCCUPIED:
            kk -= 1
        a = kk + 1
        if a == k_bot and b < k_top:  # the bottom rows reach it: walk up from hi
            w1 = hi
            w0 = hi
            while w0 >= lo:
                if (row_range(w0, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                              kout, kq) and min(kin[w0], kout[w0]) > b):
                    break
                w0 -= 1
            w0 += 1
        elif b == k_top and a > k_bot:  # the top rows reach it: walk down from lo
            w0 = lo
            w1 = lo
            while w1 <= hi:
                if (row_range(w1, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                              kout, kq) and max(kin[w1], kout[w1]) < a):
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
                row_range(mid, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout,
                          kq)
                if min(kin[mid], kout[mid]) <= b:
                    y = mid
                else:
                    x = mid + 1
            w0 = x - 1
            while w0 >= lo:
                if (row_range(w0, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                              kout, kq) and min(kin[w0], kout[w0]) > b):
                    break
                w0 -= 1
            w0 += 1
            x, y = max(w0, lo), hi  # the last row whose range reaches up to a
            while x < y:
                mid = (x + y + 1) // 2
                row_range(mid, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout,
                          kq)
                if max(kin[mid], kout[mid]) >= a:
                    x = mid
                else:
                    y = mid - 1
            w1 = max(x, w0) + 1
            while w1 <= hi:
                if (row_range(w1, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                              kout, kq) and max(kin[w1], kout[w1]) < a):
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
            if not row_range(row, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                             kout, kq):
                fallback[r] = True
                stop = True
            else:
                found, certain, s, f, fc, s_lo, s_hi = hit_in_cell(
                    code, base, r, q, kin[row], kout[row], tm0, td, e_ax, e_n, x_ax, x_n, k0,
                    s_min)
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


@njit(cache=True, nogil=True, inline="always")
def order_rows(c, height, n_cells, fallback, q_dead, rows, order, cnt, iv_lo, iv_hi):
    """The live rows of image column ``c`` (``rows``, ascending), the same ordered by the cell
    they stop in (``order``; ascending within a cell), and as runs of consecutive rows
    (``iv_lo, iv_hi``). Rows stopping beyond the path go to ``fallback``. Returns
    ``(n_live, n_runs)``."""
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


@njit(cache=True, nogil=True, inline="always")
def touch_run(lo, hi, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout, kq,
              single, base, ifb, mark, touched, n_t):
    """Record the misses of rows ``lo..hi`` of image column ``c``, which cross the whole cell
    ``q`` (grid column ``base``): the span between the top row's and the bottom row's k range
    (adjacent rows overlap), or each row's own range where rows are more than a voxel apart
    (``single``). Rows whose range is undecidable go to ``ifb``. Returns the new ``n_t``."""
    lo, hi = trim_run(lo, hi, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin, kout,
                      kq, ifb)
    if lo > hi:
        return n_t
    if single and lo < hi:
        for row in range(lo, hi + 1):
            if not row_range(row, q, c, height, tm0, td, ad, k0, szs, e_ax, e_n, x_ax, x_n, kin,
                             kout, kq):
                ifb[c * height + row] = True
                continue
            for kk in range(min(kin[row], kout[row]), max(kin[row], kout[row]) + 1):
                n_t = touch(base + kk, False, mark, touched, n_t)
        return n_t
    for kk in range(min(kin[hi], kout[hi]), max(kin[lo], kout[lo]) + 1):
        n_t = touch(base + kk, False, mark, touched, n_t)
    return n_t


@njit(cache=True, nogil=True, _nrt=False)
def sweep_rays(code, nx, ny, nz, gx, gy, gz, cos_yaw, sin_yaw, rays, slope_step, height,
               width, s_min, s_max, fresh, dirs, tm0, td, ad, s_end, fallback, c_i, c_j, e_ax,
               e_n, x_ax, x_n, cnt, q_dead, k_last, kind, szs, order, rows, done, kin, kout, kq,
               iv_lo, iv_hi, nv_lo, nv_hi, win, stop_q, stop_k, stop_kind, hit_q, hit_k, hit_lo,
               hit_hi, ent_q, ent_k, s_hit_out, flat_out, face_out, ray_norms, depth_scale,
               depth_out, integrate, inv_res, s_hit_max, mark, touched, ifb):
    """:func:`cast_rays` by column sweeps: the plain walk's hit voxel and face for every ray,
    its parameter within 1e-12 (see the section's comment). ``rays``: the camera's body rays in
    the sweep's order, the outputs in the camera's (:class:`SweepWork`). ``fresh``: ``dirs, tm0,
    td, ad`` already hold this pose's rays (:func:`start_rays`). Each ray's stop at ``s_max``
    (``stop_*``) and the cell, k index, entry and exit parameter of the voxel the sweep hits
    (``hit_*``, ``hit_q = -1`` if none) are kept for the map integration of this pose
    (:func:`column_stops`), and so is the k index at which each ray enters the cell it stops
    in (``ent_k`` of cell ``ent_q``, -1 if unknown); the other arrays are scratch space (:class:`SweepWork`).
    ``depth_out``: the frame's z-depth in metres, float32: ``s_hit * depth_scale`` (the
    resolution over each pixel's ray norm ``ray_norms``, camera order).

    With ``integrate``, the sweep also records the map integration of that depth frame
    (:func:`~opal_explore.mapping.kernels.integrate_frame`'s touches, into ``mark`` and
    ``touched``) and returns their number: in each cell, the span of every run of rows that go
    on; at the end of each column, each row's own voxels in the cell it stops in, the hit voxel
    a hit when the depth, read back as the map reads it (:func:`ray_end`), ends certainly
    inside it. Rays it cannot decide go to ``ifb``: :func:`~opal_explore.mapping.kernels.
    finish_swept_frame` walks them (and the renderer's ``fallback``) and applies the record."""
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
    n_t = 0
    n_cols = width
    if n_rays != height * width:  # not an image: the camera's order, no sweeps
        height, width, n_cols = 1, n_rays, 0
    if not fresh:
        start_rays(gx, gy, gz, cos_yaw, sin_yaw, rays, dirs, tm0, td, ad)
    if not (0.0 < gx < nx and 0.0 < gy < ny and 0.0 < gz < nz) or n_cols == 0:
        for r in range(n_rays):
            fallback[r] = True
        n_cols = 0
    i0 = int(math.floor(gx))
    j0 = int(math.floor(gy))
    k0 = int(math.floor(gz))
    out = (s_hit_out, flat_out, face_out, hit_q, hit_k, hit_lo, hit_hi, ent_q, ent_k, ifb)
    for c in range(n_cols):
        ok = slope_step[c] >= 0.0 and column_ok(c, height, cos_yaw, sin_yaw, rays, dirs)
        q_top = -1
        if ok:
            ok, q_top = column_stops(c, height, i0, j0, k0, nx, ny, nz, dirs, tm0, td, ad,
                                     s_end, fallback, q_dead, k_last, kind, szs, STOPS_STORE,
                                     s_max, stop_q, stop_k, stop_kind, hit_q, hit_k, hit_lo,
                                     hit_hi)
        n_cells = 0
        if ok and q_top >= 0:
            n_cells = column_path(c, height, i0, j0, nx, ny, dirs, tm0, td, q_top, c_i,
                                  c_j, e_ax, e_n, x_ax, x_n)
            ok = n_cells > 0
        if not ok:
            for row in range(height):
                fallback[c * height + row] = True
            continue
        n_live, n_iv = order_rows(c, height, n_cells, fallback, q_dead, rows, order, cnt,
                                  iv_lo, iv_hi)
        for row in range(height):
            done[row] = False
            kq[row] = -2
        rep = c * height + height // 2
        lam_rep = math.sqrt(dirs[0, rep] ** 2 + dirs[1, rep] ** 2)
        pos = 0
        for q in range(q_top + 1):
            base = (c_i[q] * ny + c_j[q]) * nz
            p0 = pos
            while pos < n_live and q_dead[order[pos]] == q:
                pos += 1
            # rows crossing the whole cell, in runs without the rows that stop here
            single = False
            if n_iv > 0:
                h_out = (tm0[x_ax[q], rep] + x_n[q] * td[x_ax[q], rep]) * lam_rep
                single = slope_step[c] * h_out >= 1.0 - 1e-6
            n_nv = 0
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
                    if end >= cur:
                        if single:  # rows more than a voxel apart here: a run each
                            for row in range(cur, end + 1):
                                n_nv = sweep_run(code, base, q, row, row, c, height, width, tm0,
                                                 td, ad, k0, szs, e_ax, e_n, x_ax, x_n, s_min,
                                                 kin, kout, kq, done, fallback, out, nv_lo,
                                                 nv_hi, n_nv, win)
                        else:
                            n_nv = sweep_run(code, base, q, cur, end, c, height, width, tm0, td,
                                             ad, k0, szs, e_ax, e_n, x_ax, x_n, s_min, kin, kout,
                                             kq, done, fallback, out, nv_lo, nv_hi, n_nv, win)
                    cur = nxt
            for a in range(n_nv):
                iv_lo[a] = nv_lo[a]
                iv_hi[a] = nv_hi[a]
            n_iv = n_nv
            if integrate:  # the map: rows that go on cross the whole cell
                for a in range(n_iv):
                    n_t = touch_run(iv_lo[a], iv_hi[a], q, c, height, tm0, td, ad, k0, szs, e_ax,
                                    e_n, x_ax, x_n, kin, kout, kq, single, base, ifb, mark,
                                    touched, n_t)
            # rows that stop in this cell: their own range
            for p in range(p0, pos):
                row = order[p]
                r = c * height + row
                if fallback[r] or done[row]:
                    continue
                if kq[row] == q - 1 and q > 0:
                    k1, ok1 = kout[row], True
                else:
                    k1, ok1 = cell_k(r, q, tm0, td, ad, k0, szs[row], e_ax, e_n)
                if not ok1:
                    fallback[r] = True
                    continue
                ent_q[r] = q
                ent_k[r] = k1
                found, certain, s, f, fc, s_lo, s_hi = hit_in_cell(
                    code, base, r, q, k1, k_last[row], tm0, td, e_ax, e_n, x_ax, x_n, k0, s_min)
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
                for kk in range(k1, k2 + sz, sz):
                    n_t = touch(base + kk, is_hit and kk == k2, mark, touched, n_t)
    for row in range(height):  # the rest by the plain walk (its jumps change no bit of it)
        for c in range(width):
            r = c * height + row
            if fallback[r]:
                s, f, fc = cast_one(code, nx, ny, nz, gx, gy, gz, dirs[0, r], dirs[1, r],
                                    dirs[2, r], s_min, s_max, True)
                rp = row * width + c
                s_hit_out[rp] = s
                flat_out[rp] = f
                face_out[rp] = fc
    for r in range(n_rays):  # the camera's order
        depth_out[r] = np.float32(s_hit_out[r] * depth_scale[r])
    return n_t


class SweepWork:
    """Scratch arrays of the column sweeps for one camera and grid shape, reused every frame
    (one frame at a time), and the walk starts of the rays of the last pose, shared by the
    renderer and the map integration of that pose.

    The per-ray arrays hold the rays in the order the sweeps read them, column by column (the
    camera's ray ``row * width + c`` at ``c * height + row``); ``rays, dirs, tm0, td, ad`` are
    ``(3, n)``. The kernels write their results back in the camera's order."""

    def __init__(self, unit_dirs: np.ndarray, height: int, width: int,
                 shape: tuple[int, int, int]):
        nx, ny, _ = shape
        n_rays = unit_dirs.shape[0]
        if n_rays == height * width:  # else the camera's order (no sweeps)
            unit_dirs = unit_dirs.reshape(height, width, 3).transpose(1, 0, 2).reshape(-1, 3)
        self.rays = np.ascontiguousarray(unit_dirs.T, dtype=np.float64)  # body-frame unit rays
        self.dirs = np.empty((3, n_rays))
        self.tm0 = np.empty((3, n_rays))
        self.td = np.empty((3, n_rays))
        self.ad = np.empty((3, n_rays))
        self.s_end = np.empty(n_rays)
        self.hit = np.zeros(n_rays, dtype=np.bool_)
        self.fallback = np.zeros(n_rays, dtype=np.bool_)
        self.ifb = np.zeros(n_rays, dtype=np.bool_)  # rays the fused sweep leaves to the map's walk
        n_path = nx + ny + 3
        self.path = tuple(np.empty(n_path, dtype=np.int64) for _ in range(7))
        self.rows = tuple(np.empty(height + 2, dtype=np.int64) for _ in range(13))
        self.done = np.zeros(height + 2, dtype=np.bool_)
        self.win = np.empty((height + 2, 2), dtype=np.int64)
        # the renderer's stops and hits (sweep_rays), for the integration of the same pose
        self.stops = (np.empty(n_rays, dtype=np.int64), np.empty(n_rays, dtype=np.int64),
                      np.empty(n_rays, dtype=np.int64), np.full(n_rays, -1, dtype=np.int64),
                      np.empty(n_rays, dtype=np.int64), np.empty(n_rays), np.empty(n_rays),
                      np.full(n_rays, -1, dtype=np.int64), np.empty(n_rays, dtype=np.int64))
        self._scale_res: float | None = None
        self._scale = np.empty(0)
        self.pose_key: tuple[float, ...] | None = None
        self.stops_key: tuple[float, ...] | None = None  # pose and s_max of the stops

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
        """Whether ``stops`` hold the renderer's stops and hits for the last pose and
        ``s_max`` (voxel units), see :func:`column_stops`."""
        return self.pose_key is not None and self.stops_key == self.pose_key + (s_max,)


def sweep_work(camera: CameraModel, shape) -> SweepWork:
    """The camera's :class:`SweepWork` for grids of ``shape`` (made on first use)."""
    shape = tuple(int(n) for n in shape)
    works = camera.__dict__.setdefault("_sweep_work", {})
    work = works.get(shape)
    if work is None:
        work = SweepWork(camera.unit_dirs, camera.height_px, camera.width_px, shape)
        works.clear()
        works[shape] = work
    return work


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


_NO_MAP = (np.zeros(1, dtype=np.uint8), np.zeros(1, dtype=np.int64))  # sweeps without a map


def _cast(scene: Scene, pose: Pose, unit_dirs: np.ndarray, min_range_m: float,
          max_range_m: float, camera: CameraModel | None = None, into: OccupancyMap | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, int]:
    """First hits of ``unit_dirs`` from one pose: ``(s_hit, flat, face, depth, n_touched)`` per
    ray. With the ``camera`` whose depth rays these are, by column sweeps (:func:`sweep_rays`;
    ``depth`` the (H, W) frame), recording the integration of the frame ``into`` a map if given
    (``n_touched``); else by walks with jumps (:func:`cast_rays`; no depth)."""
    grid = scene.grid
    code = ray_code(scene)
    res = grid.resolution
    g = (np.array([pose.x, pose.y, pose.z], dtype=np.float64) - grid.origin_array) / res
    n = unit_dirs.shape[0]
    s_hit = np.empty(n, dtype=np.float64)
    flat = np.empty(n, dtype=np.int64)
    face = np.empty(n, dtype=np.int8)
    nx, ny, nz = grid.shape
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    if camera is None:
        cast_rays(code, nx, ny, nz, g[0], g[1], g[2], c, s, unit_dirs, min_range_m / res,
                  max_range_m / res, s_hit, flat, face)
        return s_hit, flat, face, None, 0
    w = sweep_work(camera, grid.shape)
    fresh = w.start(g, c, s)
    depth = np.empty((camera.height_px, camera.width_px), dtype=np.float32)
    if into is None:
        mark, touched = _NO_MAP
        s_hit_max = 0.0
    else:
        mg = into.grid
        if (tuple(mg.shape) != tuple(grid.shape) or mg.resolution != res
                or not np.array_equal(mg.origin_array, grid.origin_array)):
            raise OpalInputError(f"the map's grid ({tuple(mg.shape)} voxels of {mg.resolution} m "
                                 f"at {mg.origin_array.tolist()}) is not the scene's")
        mark, touched = into.frame_buffers(camera)
        s_hit_max = into.s_hit_max(camera)
    n_t = sweep_rays(code, nx, ny, nz, g[0], g[1], g[2], c, s, w.rays, camera.column_slope_step,
                     camera.height_px, camera.width_px, min_range_m / res, max_range_m / res,
                     fresh, w.dirs, w.tm0, w.td, w.ad, w.s_end, w.fallback, *w.path,
                     *w.rows[:6], w.done, *w.rows[6:], w.win, *w.stops, s_hit, flat, face,
                     camera.ray_norms, w.depth_scale(res, camera.ray_norms), depth.reshape(-1),
                     into is not None, 1.0 / res,
                     s_hit_max, mark, touched, w.ifb)
    w.stops_key = w.pose_key + (max_range_m / res,)
    return s_hit, flat, face, depth, int(n_t)


def render_depth(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) float32 z-depth in metres of the first occupied voxel along each pixel's ray.

    0.0 where nothing is hit within ``max_range_m`` of ray length, the ray leaves the box
    first, or the hit is nearer than ``min_range_m``. The depth point lies just inside the hit
    voxel (see :data:`HIT_INSET_VOX`).
    """
    return _cast(scene, pose, camera.unit_dirs, camera.min_range_m, camera.max_range_m,
                 camera)[3]


def render_into_map(scene: Scene, camera: CameraModel, pose: Pose, omap: OccupancyMap
                    ) -> tuple[np.ndarray, Update]:
    """``render_depth(scene, camera, pose)`` integrated into ``omap`` (``omap.integrate(camera,
    pose, depth)``) in one pass: the same depth frame and the same map update, bit for bit
    (``tests/test_sweep_equivalence.py``), in about three quarters of the time of the two
    calls, because the map's voxels are recorded while the renderer sweeps. The simulator's sensor: the
    scene is the ground truth the camera sees, the map the robot's belief."""
    _, _, _, depth, n_t = _cast(scene, pose, camera.unit_dirs, camera.min_range_m,
                                camera.max_range_m, camera, into=omap)
    return depth, omap.finish_swept(camera, pose, depth, n_t)


def render_hits(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) int64 flat index of the voxel each depth pixel hits, -1 where depth is 0."""
    _, flat, _, _, _ = _cast(scene, pose, camera.unit_dirs, camera.min_range_m,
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
    _, flat, face, _, _ = _cast(scene, pose, camera.rgb_unit_dirs, 0.0, far_m)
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
