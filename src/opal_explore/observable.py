"""The observable set: what the drone's camera can see from the poses it can reach.

Coverage, the coverage-distance AUC and the oracle all divide by this set (DESIGN.md).

A yardstick of evaluation, not ground truth itself: it reads the Scene and judges it with the
map's traversable rule and the planner's search, so it stands above ``mapping`` and ``planning``
and below the simulator (the mission's coverage divides by it) and the oracle (which plans on
it; no other strategy may import it).

Definition ``camera-reach``, version :data:`VERSION`:

1. *Reachable positions*: ground-truth free voxels that keep the planner's clearance (the
   ``map.clearance_m`` ball of ``mapping.occupancy.clearance_ball``, inside the flight band:
   exactly the map's *traversable* rule with every voxel known), 26-connected to the start as
   the planner connects them (its escape zone around a start inside the clearance included).
2. *Sampled poses*: one reachable voxel centre per cube of ``observable.pose_spacing_m`` (the
   one nearest the cube's centre), so that a corridor narrower than the lattice still gets
   poses.
3. *Every yaw*: the union over all yaws of a level pinhole camera's frusta is the elevation
   band ``|elevation| <= vfov/2`` in every azimuth (its centre column sweeps it), so each pose
   casts a panorama of rays every ``observable.ray_step_deg`` in azimuth and elevation, to
   ``camera.max_range_m``. The set follows the sensor (``config.sensor_field``): the spinning
   mount carries the camera (the same band); a LiDAR's band is ``|elevation| <=
   sensor.lidar_vfov_deg/2`` to ``sensor.lidar_max_range_m`` (its beams' elevations filled in:
   the drone's motion moves them over the band).
4. A voxel is observable when such a ray enters it: the free voxels the ray crosses and the
   occupied voxel it stops in, which is what the robot's map marks known.

The old definition (``flood6``, version 0: free voxels 6-connected to the starts plus the
occupied voxels touching them) is :func:`flood_observable_set`; on a scan with holes it leaks
through gaps too small to fly. Results are cached under the user cache folder
(``world/cache.py``), keyed by the scene's voxels, the settings and :data:`VERSION`; a file of
another version is recomputed, never reused. One file holds one reachable component, so every
start in it shares the set.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy import ndimage

from opal_explore.config import Config, sensor_field, usable_cpus
from opal_explore.errors import OpalInputError
from opal_explore.io import cache_savez
from opal_explore.mapping.occupancy import FREE, OCCUPIED, OccupancyMap
from opal_explore.planning.search import GridPlanner
from opal_explore.raywalk import BIG
from opal_explore.world.cache import cache_dir
from opal_explore.world.scene import Scene

if TYPE_CHECKING:
    from collections.abc import Callable

DEFINITION = "camera-reach"
VERSION = 1  # bump whenever what counts as observable changes: older caches are recomputed
LEGACY_DEFINITION = "flood6"
LEGACY_VERSION = 0

SIX = ndimage.generate_binary_structure(3, 1)
PANORAMA_CHUNK = 32  # poses per work item of the panorama threads: not a setting, the set is the same for any
#                     size (each pose's panorama is its own); it only balances the threads' work
MAX_RAY_STEP_DEG = 45.0  # the coarsest ray step a panorama takes (8 azimuths): a bound on the ray-step settings,
#                          not a setting itself


# ---------------------------------------------------------------------------------------------
# numba kernel: panoramas of voxel walks
# ---------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _ray_walk(occ, nx, ny, nz, gx, gy, gz, dx, dy, dz, s_max, stamp, tag, out, n):
    """One ray's voxel walk (Amanatides-Woo) from ``(gx, gy, gz)`` (grid coordinates, inside the
    box) along the unit ``(dx, dy, dz)`` until it enters an occupied voxel (``occ`` flat uint8),
    leaves the box, or its parameter exceeds ``s_max`` (voxel units). Each voxel entered that
    ``stamp`` (int32 flat) does not hold ``tag`` yet is stamped and written to ``out[n], out[n
    + 1], ...``; returns the new ``n``. The one home of the walk of both kernels below."""
    i, j, k = int(math.floor(gx)), int(math.floor(gy)), int(math.floor(gz))
    si = 1 if dx > 0 else -1
    sj = 1 if dy > 0 else -1
    sk = 1 if dz > 0 else -1
    tdx = abs(1.0 / dx) if dx != 0.0 else BIG
    tdy = abs(1.0 / dy) if dy != 0.0 else BIG
    tdz = abs(1.0 / dz) if dz != 0.0 else BIG
    tmx = ((i + 1 - gx) if dx > 0 else (gx - i)) * tdx if dx != 0.0 else BIG
    tmy = ((j + 1 - gy) if dy > 0 else (gy - j)) * tdy if dy != 0.0 else BIG
    tmz = ((k + 1 - gz) if dz > 0 else (gz - k)) * tdz if dz != 0.0 else BIG
    while True:
        v = (i * ny + j) * nz + k
        if stamp[v] != tag:
            stamp[v] = tag
            out[n] = v
            n += 1
        if occ[v] != 0:
            break
        if tmx < tmy and tmx < tmz:
            s = tmx
            tmx += tdx
            i += si
            if i < 0 or i >= nx:
                break
        elif tmy < tmz:
            s = tmy
            tmy += tdy
            j += sj
            if j < 0 or j >= ny:
                break
        else:
            s = tmz
            tmz += tdz
            k += sk
            if k < 0 or k >= nz:
                break
        if s > s_max:
            break
    return n


@njit(cache=True, nogil=True)
def _inside(shape, gx, gy, gz) -> bool:
    """Whether grid coordinates ``(gx, gy, gz)`` lie in a voxel of the box."""
    i0, j0, k0 = int(math.floor(gx)), int(math.floor(gy)), int(math.floor(gz))
    return 0 <= i0 < shape[0] and 0 <= j0 < shape[1] and 0 <= k0 < shape[2]


@njit(cache=True, nogil=True)
def panorama_walk(occ, shape, pos_g, dirs, s_max, stamp, stamp_base, seen, write_seen,
                  covered, gains):
    """Walk every unit ray ``dirs`` (R, 3) from every pose ``pos_g`` (P, 3, grid coordinates)
    (``_ray_walk``: to the first occupied voxel, out of the box or past ``s_max`` voxel units).
    Every voxel entered counts once per pose (``stamp`` int32 flat, pose p stamps
    ``stamp_base + p``): ``gains[p]`` counts those with ``covered == 0`` (all of them when
    ``covered`` has one element); with ``write_seen`` they are set to 1 in ``seen``."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    no_cover = covered.shape[0] == 1  # a one-voxel ``covered``: nothing is covered
    buf = np.empty(3 * (int(s_max) + 2) + 3, dtype=np.int64)  # one ray's new voxels (at most 3 per unit)
    for p in range(pos_g.shape[0]):
        tag = stamp_base + p
        gx, gy, gz = pos_g[p, 0], pos_g[p, 1], pos_g[p, 2]
        if not _inside(shape, gx, gy, gz):
            gains[p] = 0
            continue
        n = 0
        for r in range(dirs.shape[0]):
            m = _ray_walk(occ, nx, ny, nz, gx, gy, gz, dirs[r, 0], dirs[r, 1], dirs[r, 2], s_max, stamp, tag, buf, 0)
            for q in range(m):
                v = buf[q]
                if no_cover or covered[v] == 0:
                    n += 1
                if write_seen:
                    seen[v] = 1
        gains[p] = n


@njit(cache=True, nogil=True)
def sight_walk(occ, shape, pos_g, yaws, dirs, s_max, stamp, tag, out):
    """The union of the voxels that the rays ``dirs`` (R, 3, at yaw 0) enter from every pose
    ``pos_g`` (F, 3, grid coordinates) turned by its yaw ``yaws`` (F,): the voxel walk of
    ``_ray_walk``. Writes them once each (``stamp`` == ``tag``) as flat indices into ``out``
    and returns how many (the oracle's sight of a pan or of a leg's frames, strategies/oracle.py)."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    n = 0
    for p in range(pos_g.shape[0]):
        gx, gy, gz = pos_g[p, 0], pos_g[p, 1], pos_g[p, 2]
        if not _inside(shape, gx, gy, gz):
            continue
        cy, sy = math.cos(yaws[p]), math.sin(yaws[p])
        for r in range(dirs.shape[0]):
            dx = cy * dirs[r, 0] - sy * dirs[r, 1]
            dy = sy * dirs[r, 0] + cy * dirs[r, 1]
            n = _ray_walk(occ, nx, ny, nz, gx, gy, gz, dx, dy, dirs[r, 2], s_max, stamp, tag, out, n)
    return n


# ---------------------------------------------------------------------------------------------
# the pieces of the definition
# ---------------------------------------------------------------------------------------------


def panorama_dirs(vfov_deg: float, step_deg: float) -> np.ndarray:
    """Unit rays (R, 3) every ``step_deg`` in azimuth (all 360 degrees) and in elevation
    (``-vfov/2 .. vfov/2``, both ends included): the union of a level camera's frusta over
    every yaw."""
    if not (math.isfinite(step_deg) and 0.0 < step_deg <= MAX_RAY_STEP_DEG):
        raise OpalInputError(f"setting observable.ray_step_deg must lie in (0, {MAX_RAY_STEP_DEG:g}], got {step_deg!r}")
    half = math.radians(vfov_deg) / 2.0
    n_el = max(2, int(math.ceil(2.0 * half / math.radians(step_deg))) + 1)
    n_az = int(math.ceil(360.0 / step_deg))  # at least 8 (MAX_RAY_STEP_DEG)
    el = np.linspace(-half, half, n_el)
    az = np.arange(n_az) * (2.0 * math.pi / n_az)
    ee, aa = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1)
    return np.ascontiguousarray(d.reshape(-1, 3))


def truth_map(scene: Scene, cfg: Config) -> OccupancyMap:
    """An OccupancyMap that knows the whole ground truth (every voxel FREE or OCCUPIED): its
    traversable voxels are the free space that keeps the planner's clearance. Kept in
    ``scene.cache``. The oracle plans on it; no other strategy may."""
    key = ("truth_map", cfg.map.clearance_m, cfg.map.resolution_m)
    cached = scene.cache.get(key)
    if cached is not None and cached[0] is scene.occupied:
        return cached[1]
    omap = OccupancyMap(scene.grid, cfg.map)
    states = np.where(scene.occupied.ravel(), OCCUPIED, FREE).astype(np.uint8)
    omap.set_states(np.arange(scene.grid.size, dtype=np.int64), states)
    scene.cache[key] = (scene.occupied, omap)
    return omap


def reachable_voxels(scene: Scene, cfg: Config, start_xyz) -> np.ndarray:
    """bool (grid.shape): traversable ground-truth voxels the planner reaches from the start."""
    start = _check_start(scene, start_xyz)
    omap = truth_map(scene, cfg)
    trav = np.flatnonzero(omap.traversable_mask().ravel())
    if trav.size == 0:
        raise OpalInputError(f"scene {scene.name}: no position keeps the {cfg.map.clearance_m} m "
                             "clearance: the drone can fly nowhere")
    field = GridPlanner(scene.grid).distance_field(omap, start,
                                                   escape_radius_m=cfg.planner.escape_radius_m)
    out = np.zeros(scene.grid.size, dtype=bool)
    out[trav[field.reached(trav)]] = True
    if not out.any():
        raise OpalInputError(
            f"scene {scene.name}: start {_xyz(start)} is boxed in: no position with "
            f"{cfg.map.clearance_m} m clearance is reachable from it")
    return out.reshape(scene.grid.shape)


def sample_poses(reachable: np.ndarray, grid, spacing_m: float) -> np.ndarray:
    """World xyz (P, 3): per cube of ``spacing_m`` the reachable voxel centre nearest its centre."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise OpalInputError(f"setting observable.pose_spacing_m must be positive, got {spacing_m!r}")
    b = max(1, int(round(spacing_m / grid.resolution)))
    idx = np.argwhere(reachable)
    if len(idx) == 0:
        return np.zeros((0, 3))
    block = idx // b
    d2 = (((idx % b) + 0.5 - 0.5 * b) ** 2).sum(axis=1)
    bid = np.ravel_multi_index(block.T, tuple(int(n) for n in block.max(axis=0) + 1))
    order = np.lexsort((d2, bid))
    first = np.ones(len(order), dtype=bool)
    first[1:] = bid[order][1:] != bid[order][:-1]
    return grid.center_of(idx[order[first]])


class Panoramas:
    """The panoramic renders of sampled poses over one scene: the observable set's sensor and
    the oracle's (``gains`` of a pose against what is already covered)."""

    def __init__(self, scene: Scene, cfg: Config):
        self.grid = scene.grid
        self.occ = np.ascontiguousarray(scene.occupied.ravel().astype(np.uint8))
        self.shape = np.asarray(scene.grid.shape, dtype=np.int64)
        vfov_deg, range_m = sensor_field(cfg)  # the camera's, or the LiDAR's (sensor.kind)
        self.dirs = panorama_dirs(vfov_deg, cfg.observable.ray_step_deg)
        self.s_max = range_m / scene.grid.resolution
        self._stamps: dict[int, np.ndarray] = {}
        self._base = 1
        self._lock = threading.Lock()

    def _grid_coords(self, positions: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        return np.ascontiguousarray((p - self.grid.origin_array) / self.grid.resolution)

    def _stamp(self) -> np.ndarray:
        tid = threading.get_ident()
        with self._lock:
            if tid not in self._stamps:
                self._stamps[tid] = np.zeros(self.grid.size, dtype=np.int32)
            return self._stamps[tid]

    def _tags(self, n: int) -> int:
        with self._lock:
            if self._base + n >= 2**31 - 1:
                for s in self._stamps.values():
                    s[:] = 0
                self._base = 1
            base = self._base
            self._base += n
            return base

    def render(self, positions: np.ndarray, seen: np.ndarray | None = None,
               covered: np.ndarray | None = None) -> np.ndarray:
        """Per pose, the number of voxels its panorama sees that ``covered`` (uint8 flat) does
        not hold; the seen voxels are set to 1 in ``seen`` (uint8 flat) when given."""
        g = self._grid_coords(positions)
        gains = np.zeros(len(g), dtype=np.int64)
        zero = np.zeros(1, dtype=np.uint8) if covered is None else covered
        out = np.zeros(1, dtype=np.uint8) if seen is None else seen
        panorama_walk(self.occ, self.shape, g, self.dirs, self.s_max, self._stamp(),
                      self._tags(len(g)), out, seen is not None, zero, gains)
        return gains

    def render_parallel(self, positions: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """:meth:`render` of many poses on one thread per usable CPU (``config.usable_cpus``; the
        kernel releases the GIL)."""
        g = self._grid_coords(positions)
        gains = np.zeros(len(g), dtype=np.int64)
        zero = np.zeros(1, dtype=np.uint8)

        def work(lo: int) -> None:
            hi = min(lo + PANORAMA_CHUNK, len(g))
            part = np.zeros(hi - lo, dtype=np.int64)
            panorama_walk(self.occ, self.shape, g[lo:hi], self.dirs, self.s_max, self._stamp(),
                          self._tags(hi - lo), seen, True, zero, part)
            gains[lo:hi] = part

        with ThreadPoolExecutor(usable_cpus()) as pool:
            list(pool.map(work, range(0, len(g), PANORAMA_CHUNK)))
        return gains


# ---------------------------------------------------------------------------------------------
# the observable set, cached
# ---------------------------------------------------------------------------------------------


@dataclass
class ObservableSet:
    """One reachable component's observable set and how it was computed."""

    mask: np.ndarray  # bool (grid.shape): observable voxels
    reachable: np.ndarray  # bool (grid.shape): reachable positions (voxel centres)
    positions: np.ndarray  # (P, 3) world xyz of the sampled poses
    gains: np.ndarray  # (P,) voxels each pose's panorama sees
    compute_s: float  # wall time of the computation (not of a cache load)
    from_cache: bool
    key: str
    path: Path | None  # the cache file, when written or read
    settings: dict

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    definition: str = DEFINITION
    version: int = VERSION


def settings_of(cfg: Config) -> dict:
    """Everything the set depends on besides the scene's voxels and the start."""
    vfov_deg, range_m = sensor_field(cfg)
    return {"definition": DEFINITION, "version": VERSION,
            "clearance_m": cfg.map.clearance_m, "resolution_m": cfg.map.resolution_m,
            "escape_radius_m": cfg.planner.escape_radius_m,
            "vfov_deg": vfov_deg, "max_range_m": range_m,
            "pose_spacing_m": cfg.observable.pose_spacing_m,
            "ray_step_deg": cfg.observable.ray_step_deg, "connectivity": 26}


def scene_digest(scene: Scene) -> str:
    """sha256 of the scene's grid and voxels (what the set depends on in the scene)."""
    h = hashlib.sha256()
    g = scene.grid
    h.update(np.asarray(g.origin, dtype="<f8").tobytes())
    h.update(np.float64(g.resolution).astype("<f8").tobytes())
    h.update(np.asarray(g.shape, dtype="<i8").tobytes())
    h.update(np.packbits(np.asarray(scene.occupied, dtype=bool).ravel()).tobytes())
    return h.hexdigest()


def _cache_key(scene: Scene, cfg: Config) -> str:
    h = hashlib.sha256()
    h.update(scene_digest(scene).encode())
    h.update(json.dumps(settings_of(cfg), sort_keys=True).encode())
    return h.hexdigest()[:40]


def _folder() -> Path:
    return cache_dir() / "observable"


def _xyz(p) -> str:
    """A position for a message: ``(x, y, z)`` in plain numbers, 2 decimals."""
    return "(" + ", ".join(f"{float(v):.2f}" for v in np.asarray(p, dtype=float).reshape(-1)) + ")"


def _check_start(scene: Scene, start_xyz) -> np.ndarray:
    p = np.asarray(start_xyz, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OpalInputError(f"start must be 3 finite numbers, got {start_xyz!r}")
    if not scene.grid.in_range(scene.grid.index_of(p))[0]:
        raise OpalInputError(f"scene {scene.name}: start {_xyz(p)} lies outside its box")
    return p


def _contains(entry: ObservableSet, starts: np.ndarray, start_flat: int) -> bool:
    return bool(entry.reachable.ravel()[start_flat]) or start_flat in set(starts.tolist())


def _load(path: Path, key: str, shape: tuple[int, int, int]) -> tuple[ObservableSet, np.ndarray] | None:
    """A cache file, or None when unreadable, of another key or of another definition version."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if (str(z["key"]) != key or str(z["definition"]) != DEFINITION
                    or int(z["version"]) != VERSION):
                return None
            n = shape[0] * shape[1] * shape[2]
            if tuple(int(v) for v in z["shape"]) != tuple(shape):
                return None
            mask = np.unpackbits(z["mask_bits"], count=n).astype(bool).reshape(shape)
            reach = np.unpackbits(z["reachable_bits"], count=n).astype(bool).reshape(shape)
            entry = ObservableSet(mask, reach, np.asarray(z["positions"], dtype=np.float64),
                                  np.asarray(z["gains"], dtype=np.int64), float(z["compute_s"]),
                                  True, key, path, json.loads(str(z["settings"])), DEFINITION, VERSION)
            return entry, np.asarray(z["start_flats"], dtype=np.int64)
    except Exception:  # noqa: BLE001 - a damaged file means "recompute"
        return None


def _save(entry: ObservableSet, starts: np.ndarray) -> Path | None:
    folder = _folder()
    n = len(list(folder.glob(f"{entry.key}-*.npz"))) if folder.is_dir() else 0
    return cache_savez(
        folder / f"{entry.key}-{n}.npz", key=np.str_(entry.key), definition=np.str_(DEFINITION),
        version=np.int64(VERSION), shape=np.asarray(entry.mask.shape, dtype=np.int64),
        mask_bits=np.packbits(entry.mask.ravel()), reachable_bits=np.packbits(entry.reachable.ravel()),
        positions=entry.positions, gains=entry.gains, start_flats=starts,
        compute_s=np.float64(entry.compute_s), settings=np.str_(json.dumps(entry.settings)))


def compute_observable(scene: Scene, cfg: Config, start_xyz,
                       say: Callable[[str], None] | None = None) -> ObservableSet:
    """The observable set of the start's reachable component, computed (about a minute on a
    40 x 40 x 4 m building, see benchmarks/oracle.py) or loaded from the cache. ``say`` hears
    one line before a computation and one after it (nothing when the set is cached)."""
    start = _check_start(scene, start_xyz)
    key = _cache_key(scene, cfg)
    start_flat = int(scene.grid.flat(scene.grid.index_of(start))[0])
    memo: list[tuple[ObservableSet, np.ndarray]] = scene.cache.setdefault(("observable", key), [])
    for entry, starts in memo:
        if _contains(entry, starts, start_flat):
            return entry
    shape = tuple(int(n) for n in scene.grid.shape)
    for path in sorted(_folder().glob(f"{key}-*.npz")) if _folder().is_dir() else []:
        loaded = _load(path, key, shape)
        if loaded is not None and _contains(loaded[0], loaded[1], start_flat):
            memo.append(loaded)
            return loaded[0]
    t0 = time.perf_counter()
    reach = reachable_voxels(scene, cfg, start)
    for entry, starts in memo:  # a start outside the clearance, in a component already known
        if np.array_equal(entry.reachable, reach):
            memo.remove((entry, starts))
            starts = np.append(starts, start_flat)
            memo.append((entry, starts))
            _save(entry, starts)
            return entry
    positions = sample_poses(reach, scene.grid, cfg.observable.pose_spacing_m)
    if say is not None:
        say(f"observable set of {scene.name}: rendering {len(positions)} panoramas from the start's "
            f"region (first use of this scene and settings; cached in {_folder()})")
    seen = np.zeros(scene.grid.size, dtype=np.uint8)
    gains = Panoramas(scene, cfg).render_parallel(positions, seen)
    mask = seen.astype(bool).reshape(shape)
    if say is not None:
        say(f"observable set of {scene.name}: {int(mask.sum())} voxels in {time.perf_counter() - t0:.1f} s")
    entry = ObservableSet(mask, reach, positions, gains, time.perf_counter() - t0, False, key,
                          None, settings_of(cfg), DEFINITION, VERSION)
    starts = np.array([start_flat], dtype=np.int64)
    entry.path = _save(entry, starts)
    memo.append((entry, starts))
    return entry


def observable_set(scene: Scene, cfg: Config | None = None, start_xyz=None) -> np.ndarray:
    """bool (grid.shape): the observable set (``camera-reach``) of the start's component; the
    start defaults to the scene's first start, the settings to the defaults."""
    if start_xyz is None:
        if len(scene.starts) == 0:
            raise OpalInputError(f"scene {scene.name} has no starts: the observable set is undefined")
        start_xyz = np.asarray(scene.starts, dtype=np.float64).reshape(-1, 3)[0]
    return compute_observable(scene, cfg or Config(), start_xyz).mask


def flood_observable_set(scene: Scene) -> np.ndarray:
    """The old definition (``flood6``, version 0): free voxels 6-connected to the scene's starts
    plus the occupied voxels touching them. Kept for comparison (docs/decisions.md)."""
    starts = np.asarray(scene.starts, dtype=np.float64).reshape(-1, 3)
    key = "observable-flood6:" + hashlib.sha1(starts.tobytes()).hexdigest()
    if key in scene.cache:
        return scene.cache[key]
    if len(starts) == 0:
        raise OpalInputError(f"scene {scene.name} has no starts: the observable set is undefined")
    idx = scene.grid.index_of(starts)
    idx = np.minimum(np.maximum(idx, 0), np.asarray(scene.grid.shape) - 1)
    free = ~scene.occupied
    labels, n_labels = ndimage.label(free, structure=SIX)
    lut = np.zeros(n_labels + 1, dtype=bool)
    lut[labels[tuple(idx.T)]] = True
    lut[0] = False  # a start inside an obstacle reaches nothing
    reached = lut[labels]
    touching = ndimage.binary_dilation(reached, structure=SIX) & scene.occupied
    observable = reached | touching
    scene.cache[key] = observable
    return observable
