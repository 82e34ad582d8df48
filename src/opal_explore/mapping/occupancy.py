"""The robot's belief: a log-odds occupancy voxel map with incremental clearance counts.

``state`` is UNKNOWN until a voxel is first updated, then FREE or OCCUPIED by FUEL's log-odds
model (see ``kernels.py``). ``blocked`` counts, for every voxel, the voxels of its clearance ball
(``map.clearance_m``, Euclidean between centres) that are not FREE, voxels outside the box
included; it changes by ±1 over a ball whenever a voxel enters or leaves FREE, so planners read
clearance without inflating the map. A voxel is traversable when FREE, ``blocked == 0`` and in
the flight band (the box shrunk by the clearance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opal_explore.camera import CameraModel
from opal_explore.config import MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping import kernels
from opal_explore.mapping.kernels import FREE, OCCUPIED, UNKNOWN, MapArrays, MapModel
from opal_explore.raywalk import HIT_INSET_VOX, HIT_RANGE_MARGIN_VOX, grid_coords, sweep_work

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyMap", "Update", "clearance_ball", "logit"]

# A frame's record holds at most this many voxels per ray beyond sqrt(3) per voxel unit of its
# reach (a walk crosses at most |dx| + |dy| + |dz| <= sqrt(3) voxels per unit, plus its start
# voxel and one per axis where it starts and ends). Not a setting: an array capacity.
RAY_RECORD_SLACK = 5


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass
class Update:
    """What one map change touched: the frontier finder and the recorder read it."""

    box_lo: np.ndarray | None  # (3,) int64 inclusive voxel index box of every voxel whose
    box_hi: np.ndarray | None  # log-odds or state changed; None when nothing changed
    newly_known: np.ndarray  # int64 flat indices that went from unknown to known, in no order
    n_known: int  # known voxels in the map after the change


def clearance_ball(clearance_m: float, resolution_m: float) -> np.ndarray:
    """Integer offsets (M, 3) of the voxels whose centres lie within ``clearance_m`` of a centre."""
    r = int(math.floor(clearance_m / resolution_m + 1e-9))
    ax = np.arange(-r, r + 1)
    o = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    d2 = (o.astype(np.float64) ** 2).sum(axis=1) * resolution_m**2
    return o[d2 <= clearance_m**2 + 1e-9 * resolution_m**2].astype(np.int64)


def ball_runs(ball: np.ndarray) -> np.ndarray:
    """The ball's offsets as z-runs (R, 3) ``(di, dj, h)``: offsets ``(di, dj, -h..h)``."""
    pairs, inverse = np.unique(ball[:, :2], axis=0, return_inverse=True)
    h = np.zeros(len(pairs), dtype=np.int64)
    np.maximum.at(h, inverse.reshape(-1), np.abs(ball[:, 2]))
    runs = np.column_stack([pairs, h]).astype(np.int64)
    n = (2 * runs[:, 2] + 1).sum()
    if n != len(ball):  # a Euclidean ball is convex along z, so its columns are contiguous runs
        raise AssertionError("clearance ball is not a union of z-runs")
    return runs


class OccupancyMap:
    """Log-odds voxel map over ``grid`` with FUEL's sensor model from ``map_cfg``."""

    def __init__(self, grid: GridSpec, map_cfg: MapConfig):
        for name in ("p_hit", "p_miss", "p_min", "p_max", "p_occ"):
            p = getattr(map_cfg, name)
            if not 0.0 < p < 1.0:
                raise OpalInputError(f"setting map.{name} must lie in (0, 1), got {p!r}")
        if not map_cfg.p_miss < 0.5 < map_cfg.p_hit:
            raise OpalInputError("settings need map.p_miss < 0.5 < map.p_hit")
        if not map_cfg.p_min < map_cfg.p_occ < map_cfg.p_max:
            raise OpalInputError("settings need map.p_min < map.p_occ < map.p_max")
        if not map_cfg.clearance_m >= 0.0:
            raise OpalInputError(f"setting map.clearance_m must not be negative, got {map_cfg.clearance_m!r}")
        self.grid = grid
        self.cfg = map_cfg
        self.shape = tuple(int(n) for n in grid.shape)
        size = grid.size
        self.l_hit = logit(map_cfg.p_hit)
        self.l_miss = logit(map_cfg.p_miss)
        self.l_min = logit(map_cfg.p_min)
        self.l_max = logit(map_cfg.p_max)
        self.l_occ = logit(map_cfg.p_occ)

        self.logodds = np.zeros(size, dtype=np.float32)
        self.state = np.zeros(size, dtype=np.uint8)
        self.n_known = 0

        ball = clearance_ball(map_cfg.clearance_m, grid.resolution)
        nx, ny, nz = self.shape
        self.ball_offsets = ball  # (M, 3) int64
        self._off_i = np.ascontiguousarray(ball[:, 0])
        self._off_j = np.ascontiguousarray(ball[:, 1])
        self._off_k = np.ascontiguousarray(ball[:, 2])
        runs = ball_runs(ball)  # (R, 3): di, dj, half-length h of each z-run
        self._run_di = np.ascontiguousarray(runs[:, 0])
        self._run_dj = np.ascontiguousarray(runs[:, 1])
        self._run_h = np.ascontiguousarray(runs[:, 2])
        self._run_flat = (runs[:, 0] * ny + runs[:, 1]) * nz
        self._radius = int(np.abs(ball).max()) if len(ball) else 0
        self.model = MapModel(self.l_hit, self.l_miss, self.l_min, self.l_max, self.l_occ,
                              self._radius, nx, ny, nz, 1.0)
        self.ball_size = len(ball)
        # the contract's uint8 holds balls up to 255 voxels (clearance < 4 voxels); wider balls
        # need uint16 so that a count never wraps
        self.blocked = np.full(size, len(ball), dtype=np.uint8 if len(ball) <= 255 else np.uint16)

        c = map_cfg.clearance_m / grid.resolution
        n = np.asarray(self.shape, dtype=np.int64)
        self.band_lo = np.full(3, math.ceil(c - 0.5 - 1e-9), dtype=np.int64)
        self.band_hi = n - 1 - self.band_lo  # centres inside [origin + c, upper - c]

        # kernels.MARK_* bits per voxel: misses change nothing where MARK_SATURATED is set
        self._mark = np.zeros(size, dtype=np.uint8)
        # touched and newly-known voxels of one frame (frame_buffers), for one camera
        self._buffers: tuple[np.ndarray, np.ndarray] = (np.empty(0, dtype=np.int64),) * 2

    # ------------------------------------------------------------------ queries

    def traversable_flat(self, flat):
        """Whether voxels (flat index or int array) are FREE, clear (``blocked == 0``) and in
        the flight band; a scalar gives a bool."""
        f = np.asarray(flat, dtype=np.int64)
        _, ny, nz = self.shape
        i = f // (ny * nz)
        j = (f // nz) % ny
        k = f % nz
        lo, hi = self.band_lo, self.band_hi
        ok = ((self.state[f] == FREE) & (self.blocked[f] == 0)
              & (i >= lo[0]) & (i <= hi[0]) & (j >= lo[1]) & (j <= hi[1]) & (k >= lo[2]) & (k <= hi[2]))
        return bool(ok) if ok.ndim == 0 else ok

    def traversable_mask(self) -> np.ndarray:
        """bool ``grid.shape``: every traversable voxel."""
        m = ((self.state == FREE) & (self.blocked == 0)).reshape(self.shape)
        band = np.zeros(self.shape, dtype=bool)
        lo, hi = self.band_lo, self.band_hi
        band[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = True
        return m & band

    def known_mask(self) -> np.ndarray:
        """bool ``grid.shape``: voxels that are free or occupied."""
        return (self.state != UNKNOWN).reshape(self.shape)

    def state_at(self, xyz) -> np.ndarray:
        """States (N,) of world points; outside the box counts as UNKNOWN."""
        idx = self.grid.index_of(xyz)
        inside = self.grid.in_range(idx)
        out = np.full(len(idx), UNKNOWN, dtype=np.uint8)
        out[inside] = self.state[self.grid.flat(idx[inside])]
        return out

    # ------------------------------------------------------------------ updates

    def arrays(self, box: np.ndarray, newly: np.ndarray) -> MapArrays:
        """The map's arrays for a kernel call that writes ``box`` and ``newly``."""
        return MapArrays(self.logodds, self.state, self.blocked, self._mark, self._run_di,
                         self._run_dj, self._run_h, self._run_flat, box, newly)

    def _update(self, box: np.ndarray, newly: np.ndarray) -> Update:
        if box[0] > box[3]:
            return Update(None, None, newly, self.n_known)
        return Update(box[:3].copy(), box[3:].copy(), newly, self.n_known)

    _EMPTY_BOX = np.array([np.iinfo(np.int64).max] * 3 + [-1] * 3, dtype=np.int64)

    @staticmethod
    def _empty_box() -> np.ndarray:
        return OccupancyMap._EMPTY_BOX.copy()

    def integrate(self, camera: CameraModel, pose: Pose, depth: np.ndarray) -> Update:
        """Fuse one depth frame taken from ``pose`` (camera at the body origin).

        Misses along each ray, a hit in the end voxel; a ray without return (0) clears up to
        ``max_range_m``; a depth whose ray is longer than the range (beyond the inset a rendered
        depth carries) also counts as no return. Rays stop at the box boundary. The update's
        ``newly_known`` is the set of voxels that became known, in no particular order.
        """
        d = np.asarray(depth)
        if d.size != camera.n_rays:
            raise OpalInputError(f"depth frame has {d.size} pixels, camera expects "
                                 f"{camera.height_px}x{camera.width_px}")
        d = np.ascontiguousarray(d.reshape(-1), dtype=np.float32)
        res = self.grid.resolution
        s_max = camera.max_range_m / res
        touched, newly = self._frame_arrays(camera)
        g = grid_coords(self.grid, pose)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        w = sweep_work(camera, self.shape)
        fresh = w.start(g, c, s)
        rendered = w.rendered(s_max)
        box = self._empty_box()
        cam = (camera.ray_norms, camera.column_slope_step, camera.height_px, camera.width_px,
               1.0 / res, s_max, self.s_hit_max(camera))
        _, n_new = kernels.integrate_frame(
            g, (c, s), d, cam, w.arrays, (fresh, rendered),
            touched, self.arrays(box, newly), self.model)
        self.n_known += int(n_new)
        return self._update(box, newly[:n_new].copy())

    def set_update_weight(self, weight: float) -> None:
        """How many observations each later update stands for (1: a frame's; see
        ``kernels.MapModel``): a turn's panorama casts once what its frames saw several times."""
        self.model = self.model._replace(weight=float(weight))

    def s_hit_max(self, camera: CameraModel) -> float:
        """Longest ray (voxel units) whose depth still counts as a hit: the range plus the inset
        a rendered depth carries (:data:`HIT_INSET_VOX`) and a margin for its float32 rounding
        (:data:`HIT_RANGE_MARGIN_VOX`)."""
        return camera.max_range_m / self.grid.resolution + HIT_INSET_VOX + HIT_RANGE_MARGIN_VOX

    def _frame_arrays(self, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
        """``(touched, newly)`` scratch of one frame, sized for ``camera``."""
        s_max = camera.max_range_m / self.grid.resolution
        per_ray = RAY_RECORD_SLACK + int(math.ceil(math.sqrt(3.0) * (s_max + 1.0)))
        cap = min(self.grid.size, camera.n_rays * per_ray)
        if self._buffers[0].shape[0] < cap:  # kept while large enough: cameras of a turn's
            self._buffers = (np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64))  # sectors
        return self._buffers

    def frame_buffers(self, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
        """``(mark, touched)``: the per-voxel mark bits and the record of one frame's touches,
        sized for ``camera`` (the fused sweep of ``sim.sensor.render_into_map`` fills
        them; :meth:`finish_swept` applies them)."""
        return self._mark, self._frame_arrays(camera)[0]

    def finish_swept(self, camera: CameraModel, pose: Pose, depth: np.ndarray, n_touched: int
                     ) -> Update:
        """The end of :func:`~opal_explore.sim.sensor.render_into_map`: walk the rays the
        sweep left over, apply the frame's record, return the update :meth:`integrate` gives
        for ``depth``."""
        res = self.grid.resolution
        g = grid_coords(self.grid, pose)
        w = sweep_work(camera, self.shape)
        if not w.is_pose(g, math.cos(pose.yaw), math.sin(pose.yaw)):
            raise RuntimeError("finish_swept: the camera's last sweep was taken from another pose")
        touched, newly = self._frame_arrays(camera)
        box = self._empty_box()
        cam = (camera.ray_norms, camera.height_px, camera.width_px, 1.0 / res,
               camera.max_range_m / res, self.s_hit_max(camera))
        _, n_new = kernels.finish_swept_frame(
            g, w.dirs, depth.reshape(-1), cam, w.fallback,
            w.ifb, touched, n_touched, self.arrays(box, newly), self.model)
        self.n_known += int(n_new)
        return self._update(box, newly[:n_new].copy())

    def mark_free_sphere(self, center, radius_m: float) -> Update:
        """Take-off bubble: a miss update of every voxel whose centre lies within ``radius_m`` of
        ``center``, forced FREE (the drone stands there)."""
        flat = self.sphere_voxels(center, radius_m)
        box = self._empty_box()
        newly = np.empty(len(flat), dtype=np.int64)
        n_new = kernels.miss_voxels(flat, self.arrays(box, newly), self.model)
        self.n_known += int(n_new)
        return self._update(box, newly[:n_new].copy())

    def set_states(self, flat, states) -> Update:
        """Force voxel states (tests and tools), keeping ``blocked`` and the known count right.

        ``states`` is one value or one per voxel, each UNKNOWN, FREE or OCCUPIED; log-odds are
        set to 0, ``logit(p_min)`` or ``logit(p_max)``.
        """
        f = np.asarray(flat, dtype=np.int64).reshape(-1)
        s = np.broadcast_to(np.asarray(states), f.shape) if np.ndim(states) == 0 else np.asarray(states).reshape(-1)
        if s.shape != f.shape:
            raise OpalInputError(f"set_states: {f.size} voxels but {s.size} states")
        if f.size and (f.min() < 0 or f.max() >= self.grid.size):
            raise OpalInputError(f"set_states: flat index out of the grid (size {self.grid.size})")
        if not np.isin(s, (UNKNOWN, FREE, OCCUPIED)).all():
            raise OpalInputError("set_states: states must be UNKNOWN (0), FREE (1) or OCCUPIED (2)")
        box = self._empty_box()
        newly = np.empty(len(f), dtype=np.int64)
        n_new, delta = kernels.force_states(f, np.ascontiguousarray(s, dtype=np.uint8), self.l_min,
                                            self.l_max, self.arrays(box, newly), self.model)
        self.n_known += int(delta)
        known_now = newly[:n_new]
        known_now = np.unique(known_now[self.state[known_now] != UNKNOWN])
        return self._update(box, known_now)

    # ------------------------------------------------------------------ helpers

    def sphere_voxels(self, center, radius_m: float) -> np.ndarray:
        """Flat indices (sorted) of in-box voxels whose centres lie within ``radius_m``."""
        c = np.asarray(center, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(c)) and math.isfinite(radius_m) and radius_m >= 0.0):
            raise OpalInputError(f"free sphere: bad centre {c.tolist()} or radius {radius_m!r}")
        res = self.grid.resolution
        lo = np.maximum(self.grid.index_of(c - radius_m)[0], 0)
        hi = np.minimum(self.grid.index_of(c + radius_m)[0], np.asarray(self.shape) - 1)
        if np.any(hi < lo):
            return np.zeros(0, dtype=np.int64)
        axes = [np.arange(lo[a], hi[a] + 1) for a in range(3)]
        idx = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        centres = self.grid.origin_array + (idx + 0.5) * res
        idx = idx[((centres - c) ** 2).sum(axis=1) <= radius_m**2 + 1e-12]
        return np.sort(self.grid.flat(idx)) if len(idx) else np.zeros(0, dtype=np.int64)

    def recount_blocked(self) -> np.ndarray:
        """``blocked`` recomputed from scratch (tests; equal to ``blocked`` at all times)."""
        out = np.zeros_like(self.blocked)
        nx, ny, nz = self.shape
        kernels.recount_blocked(self.state, self._off_i, self._off_j, self._off_k, nx, ny, nz, out)
        return out
