"""Compiled inner loops of the occupancy map: ray integration, log-odds updates, blocked counts.

All arrays are flat over the grid (index ``(i * ny + j) * nz + k``). The log-odds model is
FUEL's (``plan_env/sdf_map``): a voxel seen for the first time starts at ``logit(p_occ)``,
then takes ``logit(p_hit)`` or ``logit(p_miss)``, clamped to ``[logit(p_min), logit(p_max)]``;
it is occupied when above ``logit(p_occ)``, else free.

The ray walk's start (``ray_setup``) is inlined from ``sensing/raycast.py``: numba's cache does
not notice edits there, so delete ``mapping/__pycache__`` after changing it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from opal_explore.sensing.raycast import ray_setup

UNKNOWN = 0
FREE = 1
OCCUPIED = 2


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def ball_shift(blocked, v, delta, run_di, run_dj, run_h, run_flat, radius, nx, ny, nz):
    """Add ``delta`` (±1) to ``blocked`` over the clearance ball around voxel ``v``, clipped to
    the box. The ball is stored as z-runs (``k - h .. k + h`` at offset ``(di, dj)``), which are
    contiguous in memory."""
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


@njit(cache=True, nogil=True, inline="always")
def set_voxel(v, new_logodds, new_state, logodds, state, blocked, run_di, run_dj, run_h, run_flat,
              radius, nx, ny, nz, box):
    """Write one voxel's log-odds and state, keep ``blocked`` consistent, grow ``box``.

    Returns +1 if the voxel became known, -1 if it became unknown, else 0.
    """
    old = state[v]
    logodds[v] = new_logodds
    state[v] = new_state
    if new_state == FREE and old != FREE:
        ball_shift(blocked, v, -1, run_di, run_dj, run_h, run_flat, radius, nx, ny, nz)
    elif old == FREE and new_state != FREE:
        ball_shift(blocked, v, 1, run_di, run_dj, run_h, run_flat, radius, nx, ny, nz)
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


@njit(cache=True, nogil=True)
def fuel_update(known, lo, hit, l_hit, l_miss, l_min, l_max, l_occ):
    """FUEL's log-odds update of one voxel: ``(new log-odds, new state)``; a voxel seen for the
    first time starts at ``l_occ``."""
    if not known:
        lo = l_occ
    lo = min(max(lo + (l_hit if hit else l_miss), l_min), l_max)
    return lo, (OCCUPIED if lo > l_occ else FREE)


@njit(cache=True, nogil=True)
def integrate_frame(gx, gy, gz, cos_yaw, sin_yaw, unit_dirs, ray_norms, depth, inv_res,
                    s_max, s_hit_max, nx, ny, nz, stamp, base, touched,
                    l_hit, l_miss, l_min, l_max, l_occ, logodds, state, blocked,
                    run_di, run_dj, run_h, run_flat, radius, newly, box):
    """Integrate one depth frame; returns ``(n_touched, n_newly_known)``.

    Per ray: misses in every voxel the DDA leaves before the end point, a hit in the voxel that
    holds it (depth > 0, ray length up to ``s_hit_max``); without a return (0, negative, NaN),
    misses in every voxel entered before ``s_max``. Each voxel is updated once: its first touch
    this frame sets ``stamp`` to ``base`` (miss) or ``base + 1`` (hit) and records it in
    ``touched``; a later hit upgrades a miss. The updates are then applied in touch order
    (skipping those that change nothing), ``newly`` receiving the voxels that were unknown.
    """
    cap = touched.shape[0]
    hit_stamp = base + 1
    n_t = 0
    for r in range(unit_dirs.shape[0]):
        bx, by, bz = unit_dirs[r, 0], unit_dirs[r, 1], unit_dirs[r, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        dz = bz
        d = depth[r]
        hit = False
        s_end = s_max
        if d > 0.0:
            s_len = d * ray_norms[r] * inv_res
            if s_len <= s_hit_max:
                hit = True
                s_end = s_len
        (ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz,
         fsx, fsy, fsz, rx, ry, rz) = ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, 0.0)
        if not ok or s_in >= s_end:
            continue
        inside = True
        while True:  # misses in every voxel left before s_end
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
        st = stamp[flat]  # the voxel holding the end point: hit, or the last miss
        if st < base:
            if n_t < cap:
                stamp[flat] = hit_stamp if hit else base
                touched[n_t] = flat
                n_t += 1
        elif hit:
            stamp[flat] = hit_stamp
    n_new = 0
    for t in range(n_t):
        v = touched[t]
        known = state[v] != UNKNOWN
        lo, new_state = fuel_update(known, float(logodds[v]), stamp[v] == hit_stamp,
                                    l_hit, l_miss, l_min, l_max, l_occ)
        if known and np.float32(lo) == logodds[v]:
            continue  # a miss at l_min or a hit at l_max changes nothing: keep it out of box
        set_voxel(v, lo, new_state, logodds, state, blocked, run_di, run_dj, run_h, run_flat,
                  radius, nx, ny, nz, box)
        if not known:
            newly[n_new] = v
            n_new += 1
    return n_t, n_new


@njit(cache=True, nogil=True)
def miss_voxels(flat, l_miss, l_min, l_max, l_occ, logodds, state, blocked,
                run_di, run_dj, run_h, run_flat, radius, nx, ny, nz, newly, box):
    """A miss update of each (distinct) voxel, forced free if it stays above ``l_occ``."""
    n_new = 0
    for t in range(flat.shape[0]):
        v = flat[t]
        was_unknown = state[v] == UNKNOWN
        lo = l_occ if was_unknown else float(logodds[v])
        lo = min(max(lo + l_miss, l_min), l_max)
        if lo > l_occ:
            lo = min(max(l_occ + l_miss, l_min), l_max)
        set_voxel(v, lo, FREE, logodds, state, blocked, run_di, run_dj, run_h, run_flat,
                  radius, nx, ny, nz, box)
        if was_unknown:
            newly[n_new] = v
            n_new += 1
    return n_new


@njit(cache=True, nogil=True)
def force_states(flat, states, l_free, l_occupied, logodds, state, blocked,
                 run_di, run_dj, run_h, run_flat, radius, nx, ny, nz, newly, box):
    """Set each voxel's state (log-odds 0, ``l_free`` or ``l_occupied``); returns
    ``(n_newly, n_known_delta)``."""
    n_new = 0
    delta = 0
    for t in range(flat.shape[0]):
        v = flat[t]
        s = states[t]
        lo = 0.0 if s == UNKNOWN else (l_free if s == FREE else l_occupied)
        change = set_voxel(v, lo, s, logodds, state, blocked, run_di, run_dj, run_h, run_flat,
                           radius, nx, ny, nz, box)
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
