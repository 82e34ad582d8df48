"""Which voxels a path may hold: the rule every search and line-of-sight check of the planner shares.

A voxel is *enterable* when it is traversable (FREE, ``blocked == 0`` and in the flight band), or
when it lies in the *escape zone* of the search's start: FREE voxels within ``escape_radius_m`` of
it with no OCCUPIED voxel among their 26 neighbours (so that the drone's body never touches a
known obstacle there), so that a drone that drifted into the clearance margin can leave it. The
start voxel itself is always allowed. The escape zone exists only for a start that is not
traversable itself (:func:`escape_r2`).

Kernels take the map as the tuple :func:`map_space` returns: ``(state, blocked, nx, ny, nz,
band_lo, band_hi)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from opal_explore.errors import OpalInputError
from opal_explore.mapping.occupancy import FREE, OCCUPIED


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def escape_voxel(state, nx, ny, nz, i, j, k):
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


@njit(cache=True, nogil=True, _nrt=False, forceinline=True, no_cpython_wrapper=True)
def enterable(space, v, i, j, k, si, sj, sk, esc_r2):
    """The voxel ``v`` = (i, j, k) is FREE and traversable, or in the escape zone around
    (si, sj, sk) (the start itself is not special here: the searches seed it)."""
    state, blocked, nx, ny, nz, band_lo, band_hi = space
    if state[v] != FREE:
        return False
    if (blocked[v] == 0 and band_lo[0] <= i <= band_hi[0] and band_lo[1] <= j <= band_hi[1]
            and band_lo[2] <= k <= band_hi[2]):
        return True
    ei = i - si
    ej = j - sj
    ek = k - sk
    return ei * ei + ej * ej + ek * ek <= esc_r2 and escape_voxel(state, nx, ny, nz, i, j, k)


@njit(cache=True, nogil=True, _nrt=False, no_cpython_wrapper=True)
def voxel_ok(space, i, j, k, si, sj, sk, esc_r2):
    """Traversable, or a FREE voxel of the escape zone around (si, sj, sk), or the start.
    (i, j, k) must lie in the grid."""
    if i == si and j == sj and k == sk:
        return True
    ny, nz = space[3], space[4]
    return enterable(space, (i * ny + j) * nz + k, i, j, k, si, sj, sk, esc_r2)


@njit(cache=True, nogil=True)
def _escape_voxels(state, nx, ny, nz, flat, out):
    for t in range(flat.shape[0]):
        v = flat[t]
        k = v % nz
        j = (v // nz) % ny
        i = v // (ny * nz)
        out[t] = escape_voxel(state, nx, ny, nz, i, j, k)


def escape_voxels(omap, flat) -> np.ndarray:
    """Bool per flat voxel index: may the escape zone hold it (FREE, no OCCUPIED neighbour)."""
    f = np.ascontiguousarray(np.asarray(flat, dtype=np.int64).reshape(-1))
    out = np.zeros(f.shape[0], dtype=np.bool_)
    nx, ny, nz = omap.grid.shape
    _escape_voxels(omap.state, nx, ny, nz, f, out)
    return out


def map_space(omap) -> tuple:
    """The map as the kernels read it: ``(state, blocked, nx, ny, nz, band_lo, band_hi)``."""
    nx, ny, nz = omap.grid.shape
    band_lo = np.asarray(omap.band_lo, dtype=np.int64).reshape(3)
    band_hi = np.asarray(omap.band_hi, dtype=np.int64).reshape(3)
    return omap.state, omap.blocked, nx, ny, nz, band_lo, band_hi


def escape_r2(escape_radius_m: float, res: float, omap=None, centre_flat: int | None = None) -> float:
    """Squared escape radius in voxels. The escape zone exists only for a start that is not
    traversable itself (a drone that drifted inside the clearance): from a traversable start a
    path must stay in traversable space, or it could cut along a wall through the zone."""
    if not (escape_radius_m >= 0 and math.isfinite(escape_radius_m)):
        raise OpalInputError(f"escape_radius_m must be a non-negative number, got {escape_radius_m!r}")
    if omap is not None and centre_flat is not None and bool(omap.traversable_flat(int(centre_flat))):
        return -1.0
    return (escape_radius_m / res) ** 2 + 1e-9


def allowed(omap, start: int, flat: np.ndarray, esc_r2: float) -> np.ndarray:
    """Which flat voxels a search from ``start`` may enter (traversable, escape zone, start)."""
    grid = omap.grid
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
