"""Start positions: sampled in the main free region with clearance, or given and checked.

The *main free region* is the largest 6-connected component of ground-truth free voxels inside
the flight band (the box shrunk by the planning clearance, ``map.clearance_m``). A start is a
voxel centre of that region with no occupied voxel centre and no box face within
``clearance_m``, about ``height_above_floor_m`` above the occupied voxel below it (the box
bottom when there is none), so that it works on every storey of a building. The paper keeps 25
valid starts a map.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from opal_explore.config import MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.world.scene import Scene

SIX = ndimage.generate_binary_structure(3, 1)  # 6-connectivity
N_STARTS = 25  # the paper keeps 25 valid starts a map (a sweep's run r starts at start r mod 25)


def clearance_field(scene: Scene) -> np.ndarray:
    """float32 (grid.shape): distance from each voxel centre to the nearest occupied voxel centre, m."""
    if "clearance_m" not in scene.cache:
        occ = scene.occupied
        if occ.any():
            edt = ndimage.distance_transform_edt(~occ, sampling=scene.grid.resolution)
            scene.cache["clearance_m"] = edt.astype(np.float32)
        else:
            scene.cache["clearance_m"] = np.full(occ.shape, np.inf, dtype=np.float32)
    return scene.cache["clearance_m"]


def _axis_box_distance(n: int, res: float) -> np.ndarray:
    c = (np.arange(n) + 0.5) * res
    return np.minimum(c, n * res - c)


def box_distance(scene: Scene) -> np.ndarray:
    """float32 (grid.shape): distance from each voxel centre to the nearest box face, m."""
    if "box_distance_m" not in scene.cache:
        nx, ny, nz = scene.grid.shape
        r = scene.grid.resolution
        dx = _axis_box_distance(nx, r)[:, None, None]
        dy = _axis_box_distance(ny, r)[None, :, None]
        dz = _axis_box_distance(nz, r)[None, None, :]
        scene.cache["box_distance_m"] = np.minimum(np.minimum(dx, dy), dz).astype(np.float32)
    return scene.cache["box_distance_m"]


def main_free_region(scene: Scene, band_margin_m: float | None = None) -> np.ndarray:
    """bool (grid.shape): the largest 6-connected free component inside the flight band."""
    margin = MapConfig().clearance_m if band_margin_m is None else float(band_margin_m)
    key = f"main_free_region:{margin:.6f}"
    if key not in scene.cache:
        band = box_distance(scene) >= margin - 1e-9
        free = band & ~scene.occupied
        labels, n = ndimage.label(free, structure=SIX)
        region = np.zeros(free.shape, dtype=bool)
        if n > 0:
            sizes = np.bincount(labels.ravel())
            sizes[0] = 0
            region = labels == int(np.argmax(sizes))
        scene.cache[key] = region
    return scene.cache[key]


def height_above_floor(scene: Scene) -> np.ndarray:
    """float32 (grid.shape): height of each voxel centre above the occupied voxel below it, m."""
    if "height_above_floor_m" not in scene.cache:
        nz = scene.grid.shape[2]
        k = np.arange(nz, dtype=np.int32)
        last = np.where(scene.occupied, k[None, None, :], -1)
        last = np.maximum.accumulate(last, axis=2)
        scene.cache["height_above_floor_m"] = ((k[None, None, :] - last - 0.5)
                                               * scene.grid.resolution).astype(np.float32)
    return scene.cache["height_above_floor_m"]


def start_candidates(scene: Scene, clearance_m: float = 0.5) -> np.ndarray:
    """bool (grid.shape): voxels of the main free region with ``clearance_m`` from obstacles and box."""
    tol = 1e-6
    return (main_free_region(scene) & (clearance_field(scene) >= clearance_m - tol)
            & (box_distance(scene) >= clearance_m - tol))


def sample_starts(scene: Scene, n: int, seed: int, clearance_m: float = 0.5,
                  height_above_floor_m: float = 1.0, exclude: np.ndarray | None = None) -> np.ndarray:
    """``n`` distinct seeded start positions (n, 3): voxel centres of the main free region.

    Voxels at ``height_above_floor_m`` (to the voxel) are drawn first; when a scene has fewer
    of them, the nearest heights fill up. ``exclude`` (K, 3) are positions whose voxels are
    not drawn (the listed starts).
    """
    if n <= 0:
        return np.zeros((0, 3))
    cand = start_candidates(scene, clearance_m)
    if exclude is not None and len(exclude):
        idx = scene.grid.index_of(exclude)
        ok = scene.grid.in_range(idx)
        cand = cand.copy()
        cand[tuple(idx[ok].T)] = False
    flat = np.flatnonzero(cand.ravel())
    if len(flat) < n:
        raise OpalInputError(
            f"scene {scene.name}: only {len(flat)} free positions with {clearance_m} m clearance "
            f"in the main free region, {n} starts requested")
    res = scene.grid.resolution
    target = (math.floor(height_above_floor_m / res + 1e-9) + 0.5) * res
    dev = np.abs(height_above_floor(scene).ravel()[flat] - target)
    rng = np.random.default_rng(seed)
    order = np.lexsort((rng.random(len(flat)), np.round(dev / res).astype(np.int64)))
    level = flat[order[dev[order] < 0.5 * res]]
    if len(level) >= n:
        chosen = rng.choice(level, size=n, replace=False)
    else:
        chosen = flat[order[:n]]
    return scene.grid.center_of(scene.grid.unflat(chosen))


def local_clearance(scene: Scene, ijk: tuple[int, int, int], radius_m: float) -> float:
    """Distance (m) from voxel ``ijk``'s centre to the nearest occupied voxel centre, searched
    within ``radius_m`` (inf beyond); uses the scene's clearance field when it is computed."""
    if "clearance_m" in scene.cache:
        return float(scene.cache["clearance_m"][ijk])
    r = int(math.ceil(radius_m / scene.grid.resolution)) + 1
    lo = [max(0, c - r) for c in ijk]
    hi = [min(n, c + r + 1) for c, n in zip(ijk, scene.grid.shape, strict=True)]
    crop = scene.occupied[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    occ = np.argwhere(crop)
    if len(occ) == 0:
        return math.inf
    d = (occ + np.asarray(lo) - np.asarray(ijk)) * scene.grid.resolution
    dist = float(np.sqrt((d * d).sum(axis=1)).min())
    return dist if dist <= radius_m + scene.grid.resolution else math.inf


def _fmt(p: np.ndarray) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"


def validate_start(scene: Scene, xyz, clearance_m: float = 0.5) -> np.ndarray:
    """The start as float (3,), or OpalInputError when it is outside the bounds, in or too
    close to an obstacle or a box face, or not connected to the main free region."""
    try:
        p = np.asarray(xyz, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise OpalInputError(f"start must be three numbers x, y, z, got {xyz!r}") from exc
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OpalInputError(f"start must be three finite numbers x, y, z, got {xyz!r}")
    lo, hi = scene.bounds_min, scene.bounds_max
    if np.any(p < lo) or np.any(p > hi):
        raise OpalInputError(f"start {_fmt(p)} is outside the bounds {_fmt(lo)} - {_fmt(hi)} "
                             f"of scene {scene.name}")
    idx = np.minimum(scene.grid.index_of(p)[0], np.asarray(scene.grid.shape) - 1)
    ijk = tuple(int(v) for v in idx)
    if scene.occupied[ijk]:
        raise OpalInputError(f"start {_fmt(p)} is inside an obstacle")
    d = local_clearance(scene, ijk, clearance_m)
    if d < clearance_m - 1e-6:
        raise OpalInputError(f"start {_fmt(p)} is {d:.2f} m from an obstacle, needs {clearance_m:g} m")
    b = float(box_distance(scene)[ijk])
    if b < clearance_m - 1e-6:
        raise OpalInputError(f"start {_fmt(p)} is {b:.2f} m from the box boundary, needs {clearance_m:g} m")
    if not main_free_region(scene)[ijk]:
        raise OpalInputError(f"start {_fmt(p)} is not connected to the main free region of scene "
                             f"{scene.name} (a closed-off pocket)")
    return p


def scene_starts(scene: Scene, n: int = N_STARTS, seed: int = 0, clearance_m: float = 0.5) -> np.ndarray:
    """(n, 3): the scene's listed starts first, then sampled ones up to ``n``."""
    listed = np.asarray(scene.starts, dtype=np.float64).reshape(-1, 3)[:n]
    extra = sample_starts(scene, n - len(listed), seed, clearance_m, exclude=listed)
    return np.concatenate([listed, extra]) if len(extra) else listed.copy()


def resolve_start(scene: Scene, clearance_m: float, start_index: int | None = None,
                  start_xyz=None) -> tuple[np.ndarray, int | None]:
    """The start position and its label: an explicit xyz (an index given with it is kept as the
    start's label, as sweeps do), or index ``start_index`` of the scene's start list (listed
    starts first, then seeded samples; default 0), validated against the ground truth with the
    drone's ``clearance_m`` (``vehicle.body_radius_m``)."""
    if start_xyz is not None:
        start, index = np.asarray(start_xyz, dtype=float), start_index
    else:
        index = 0 if start_index is None else int(start_index)
        if index < 0:
            raise OpalInputError(f"start index {index}: must be 0 or more")
        start = np.asarray(scene_starts(scene, n=max(N_STARTS, index + 1), seed=0)[index], dtype=float)
    validate_start(scene, start, clearance_m=clearance_m)
    return start, index
