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
empty runs in one step and walk voxel by voxel only near surfaces. The hit found is the same
as a plain walk's (``tests/test_sensing.py`` pins this).

Parameters along a ray are in voxel units (``s = t / resolution``, t the Euclidean length in
metres) and grid coordinates (``g = (p - origin) / resolution``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.sensing.camera import CameraModel
from opal_explore.world.scene import Scene

BIG = 1.0e30  # "never" for a DDA axis the ray does not move along

# A rendered depth lies this far (voxel units) inside the hit voxel, past its entry face, or at
# half the ray's chord through the voxel if that is shorter. The map then finds the end point
# strictly inside the hit voxel despite float32 depth rounding (≈ 1e-6 voxel at 5 m), instead
# of on the shared face, where rounding would pick either voxel.
HIT_INSET_VOX = 0.01

CODE_OCCUPIED = 255  # ray_code of an occupied voxel
# Jumping restarts the walk (about as costly as four voxel steps), so it is only worth it for
# long free runs.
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
    if dx > 0.0:
        tmx, tdx, fsx, rx = (i + 1 - gx) / dx, 1.0 / dx, nyz, nx - 1 - i
    elif dx < 0.0:
        tmx, tdx, fsx, rx = (i - gx) / dx, -1.0 / dx, -nyz, i
    else:
        tmx, tdx, fsx, rx = BIG, BIG, 0, 0
    if dy > 0.0:
        tmy, tdy, fsy, ry = (j + 1 - gy) / dy, 1.0 / dy, nz, ny - 1 - j
    elif dy < 0.0:
        tmy, tdy, fsy, ry = (j - gy) / dy, -1.0 / dy, -nz, j
    else:
        tmy, tdy, fsy, ry = BIG, BIG, 0, 0
    if dz > 0.0:
        tmz, tdz, fsz, rz = (k + 1 - gz) / dz, 1.0 / dz, 1, nz - 1 - k
    elif dz < 0.0:
        tmz, tdz, fsz, rz = (k - gz) / dz, -1.0 / dz, -1, k
    else:
        tmz, tdz, fsz, rz = BIG, BIG, 0, 0
    return ok, s_lo, flat, tmx, tmy, tmz, tdx, tdy, tdz, fsx, fsy, fsz, rx, ry, rz


@njit(cache=True, nogil=True)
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
    s_free = 0.0
    if 0.0 <= gx < nx and 0.0 <= gy < ny and 0.0 <= gz < nz:
        c0 = code[(int(gx) * ny + int(gy)) * nz + int(gz)]
        if c0 != CODE_OCCUPIED:
            s_free = float(c0)
    for r in range(unit_dirs.shape[0]):
        bx, by, bz = unit_dirs[r, 0], unit_dirs[r, 1], unit_dirs[r, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        dz = bz
        s_hit_out[r] = 0.0
        flat_out[r] = -1
        face_out[r] = 3
        s_start = s_free
        while True:  # one walk, restarted after each jump
            (ok, s_in, flat, tmx, tmy, tmz, tdx, tdy, tdz,
             fsx, fsy, fsz, rx, ry, rz) = ray_setup(gx, gy, gz, dx, dy, dz, nx, ny, nz, s_start)
            if not ok or s_in > s_max:
                break
            face = 3
            jump = False
            while True:
                cv = code[flat]
                if cv == CODE_OCCUPIED:
                    s_exit = min(tmx, min(tmy, tmz))
                    if s_in >= s_min:
                        s_hit_out[r] = s_in + min(HIT_INSET_VOX, 0.5 * (s_exit - s_in))
                        flat_out[r] = flat
                        face_out[r] = face
                    break
                if cv >= JUMP_MIN_VOX:
                    s_start = s_in + cv
                    jump = True
                    break
                if tmx < tmy:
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
            if not jump or s_start > s_max:
                break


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


def _cast(scene: Scene, pose: Pose, unit_dirs: np.ndarray, min_range_m: float,
          max_range_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run :func:`cast_rays` for one pose; returns (s_hit, flat, face) per ray."""
    grid = scene.grid
    code = ray_code(scene)
    res = grid.resolution
    g = (np.array([pose.x, pose.y, pose.z], dtype=np.float64) - grid.origin_array) / res
    n = unit_dirs.shape[0]
    s_hit = np.empty(n, dtype=np.float64)
    flat = np.empty(n, dtype=np.int64)
    face = np.empty(n, dtype=np.int8)
    nx, ny, nz = grid.shape
    cast_rays(code, nx, ny, nz, g[0], g[1], g[2], math.cos(pose.yaw), math.sin(pose.yaw),
              unit_dirs, min_range_m / res, max_range_m / res, s_hit, flat, face)
    return s_hit, flat, face


def render_depth(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) float32 z-depth in metres of the first occupied voxel along each pixel's ray.

    0.0 where nothing is hit within ``max_range_m`` of ray length, the ray leaves the box
    first, or the hit is nearer than ``min_range_m``. The depth point lies just inside the hit
    voxel (see :data:`HIT_INSET_VOX`).
    """
    s_hit, _, _ = _cast(scene, pose, camera.unit_dirs, camera.min_range_m, camera.max_range_m)
    depth = s_hit * (scene.grid.resolution / camera.ray_norms)
    return depth.astype(np.float32).reshape(camera.height_px, camera.width_px)


def render_hits(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """(H, W) int64 flat index of the voxel each depth pixel hits, -1 where depth is 0."""
    _, flat, _ = _cast(scene, pose, camera.unit_dirs, camera.min_range_m, camera.max_range_m)
    return flat.reshape(camera.height_px, camera.width_px)


def render_rgb(scene: Scene, camera: CameraModel, pose: Pose) -> np.ndarray:
    """uint8 (rgb_height_px, rgb_width_px, 3) image of the scene's voxel colours.

    The RGB camera shares the depth camera's mount and field of view but sees to the box
    boundary (no range limit). Faces are shaded by their axis so that geometry reads in a flat
    colour; voxels without colour are neutral grey, pixels that hit nothing a dark background.
    """
    grid = scene.grid
    far_m = float(np.linalg.norm(grid.upper - grid.origin_array)) + grid.resolution
    _, flat, face = _cast(scene, pose, camera.rgb_unit_dirs, 0.0, far_m)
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
