"""Mesh voxelisation: every voxel that a triangle passes through is occupied.

Each triangle visits the voxel columns of its bounding box along its dominant normal axis; in
each column only the few voxels its plane crosses are tested with the exact triangle/box
overlap test (separating axes, Akenine-Moeller 2001). The occupied layer of a surface is
therefore 6-separating: no ray or 6-connected path leaks through a one-voxel-thin wall, and a
4 cm table top is solid. Voxels are enlarged by a tiny epsilon, so that a surface lying exactly
on the box boundary lands in the boundary voxel. Triangles outside the box are ignored.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from opal_explore.grid import GridSpec

EPS_VOXEL = 1e-4  # voxel enlargement in voxel units: surfaces on a face or the box boundary count


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _axis_separates(ax: float, ay: float, az: float, v0, v1, v2, h: float) -> bool:
    """True when the axis (ax, ay, az) separates the triangle (vertices ``v0, v1, v2``, xyz
    tuples) from the box [-h, h]^3."""
    x0, y0, z0 = v0
    x1, y1, z1 = v1
    x2, y2, z2 = v2
    p0 = ax * x0 + ay * y0 + az * z0
    p1 = ax * x1 + ay * y1 + az * z1
    p2 = ax * x2 + ay * y2 + az * z2
    r = h * (abs(ax) + abs(ay) + abs(az))
    return min(p0, min(p1, p2)) > r or max(p0, max(p1, p2)) < -r


@njit(cache=True, nogil=True)
def tri_box_overlap(cx: float, cy: float, cz: float, h: float, a, b, c) -> bool:
    """Exact overlap of the triangle (a, b, c) with the cube of half-size h around (cx, cy, cz)."""
    x0, y0, z0 = a[0] - cx, a[1] - cy, a[2] - cz
    x1, y1, z1 = b[0] - cx, b[1] - cy, b[2] - cz
    x2, y2, z2 = c[0] - cx, c[1] - cy, c[2] - cz
    # the box's face normals
    if min(x0, min(x1, x2)) > h or max(x0, max(x1, x2)) < -h:
        return False
    if min(y0, min(y1, y2)) > h or max(y0, max(y1, y2)) < -h:
        return False
    if min(z0, min(z1, z2)) > h or max(z0, max(z1, z2)) < -h:
        return False
    # the triangle's normal
    ux, uy, uz = x1 - x0, y1 - y0, z1 - z0
    wx, wy, wz = x2 - x1, y2 - y1, z2 - z1
    nx = uy * wz - uz * wy
    ny = uz * wx - ux * wz
    nz = ux * wy - uy * wx
    if abs(nx * x0 + ny * y0 + nz * z0) > h * (abs(nx) + abs(ny) + abs(nz)):
        return False
    # the nine edge x box-axis cross products
    v0, v1, v2 = (x0, y0, z0), (x1, y1, z1), (x2, y2, z2)
    for i in range(3):
        if i == 0:
            ex, ey, ez = ux, uy, uz
        elif i == 1:
            ex, ey, ez = wx, wy, wz
        else:
            ex, ey, ez = x0 - x2, y0 - y2, z0 - z2
        if _axis_separates(0.0, -ez, ey, v0, v1, v2, h):
            return False
        if _axis_separates(ez, 0.0, -ex, v0, v1, v2, h):
            return False
        if _axis_separates(-ey, ex, 0.0, v0, v1, v2, h):
            return False
    return True


@njit(cache=True, nogil=True)
def _rasterize_triangles(tris, face_rgb, has_rgb: bool, nx: int, ny: int, nz: int,
                         occ, rgb) -> None:
    """Mark every voxel touched by a triangle; ``tris`` (T, 3, 3) are in voxel units."""
    eps = EPS_VOXEL
    h = 0.5 + eps
    n_cells = np.array([nx, ny, nz])
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    idx = np.empty(3, np.int64)
    nv = np.empty(3)
    for t in range(tris.shape[0]):
        a = tris[t, 0]
        b = tris[t, 1]
        c = tris[t, 2]
        skip = False
        for q in range(3):
            vmin = min(a[q], min(b[q], c[q]))
            vmax = max(a[q], max(b[q], c[q]))
            lo_q = int(np.floor(vmin - eps))
            hi_q = int(np.floor(vmax + eps))
            if hi_q < 0 or lo_q > n_cells[q] - 1:
                skip = True
                break
            lo[q] = max(lo_q, 0)
            hi[q] = min(hi_q, n_cells[q] - 1)
        if skip:
            continue
        e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        nv[0] = e1y * e2z - e1z * e2y
        nv[1] = e1z * e2x - e1x * e2z
        nv[2] = e1x * e2y - e1y * e2x
        d = 0
        for q in range(1, 3):
            if abs(nv[q]) > abs(nv[d]):
                d = q
        scale = e1x * e1x + e1y * e1y + e1z * e1z + e2x * e2x + e2y * e2y + e2z * e2z
        if abs(nv[d]) <= 1e-12 * scale:
            continue  # degenerate: no area
        pa = (d + 1) % 3
        pb = (d + 2) % 3
        offset = nv[0] * a[0] + nv[1] * a[1] + nv[2] * a[2]
        sa = nv[pa] / nv[d]
        sb = nv[pb] / nv[d]
        base = offset / nv[d]
        for ia in range(lo[pa], hi[pa] + 1):
            xa0 = ia - eps
            xa1 = ia + 1 + eps
            for ib in range(lo[pb], hi[pb] + 1):
                xb0 = ib - eps
                xb1 = ib + 1 + eps
                # the plane's dominant coordinate over the column's four corners
                d00 = base - sa * xa0 - sb * xb0
                d01 = base - sa * xa0 - sb * xb1
                d10 = base - sa * xa1 - sb * xb0
                d11 = base - sa * xa1 - sb * xb1
                dmin = min(min(d00, d01), min(d10, d11))
                dmax = max(max(d00, d01), max(d10, d11))
                k_lo = max(lo[d], int(np.floor(dmin - eps)))
                k_hi = min(hi[d], int(np.floor(dmax + eps)))
                idx[pa] = ia
                idx[pb] = ib
                for kd in range(k_lo, k_hi + 1):
                    idx[d] = kd
                    if tri_box_overlap(idx[0] + 0.5, idx[1] + 0.5, idx[2] + 0.5, h, a, b, c):
                        f = (idx[0] * ny + idx[1]) * nz + idx[2]
                        occ[f] = 1
                        if has_rgb:
                            rgb[f, 0] = face_rgb[t, 0]
                            rgb[f, 1] = face_rgb[t, 1]
                            rgb[f, 2] = face_rgb[t, 2]


def voxelize_triangles(triangles: np.ndarray, grid: GridSpec,
                       face_colors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Occupancy (bool, grid.shape) of world-frame triangles (T, 3, 3), and colours if given.

    A voxel touched by several coloured triangles takes the colour of the last one.
    """
    tris = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    tris_u = np.ascontiguousarray((tris - grid.origin_array) / grid.resolution)
    nx, ny, nz = grid.shape
    occ = np.zeros(grid.size, dtype=np.uint8)
    has_rgb = face_colors is not None
    if has_rgb:
        face_rgb = np.ascontiguousarray(np.asarray(face_colors)[:, :3], dtype=np.uint8)
        rgb = np.zeros((grid.size, 3), dtype=np.uint8)
    else:
        face_rgb = np.zeros((1, 3), dtype=np.uint8)
        rgb = np.zeros((1, 3), dtype=np.uint8)
    _rasterize_triangles(tris_u, face_rgb, has_rgb, nx, ny, nz, occ, rgb)
    occupied = occ.astype(bool).reshape(grid.shape)
    colors = rgb.reshape(*grid.shape, 3) if has_rgb else None
    return occupied, colors
