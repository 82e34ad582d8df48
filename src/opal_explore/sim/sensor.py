"""The simulator's depth sensor: a frame rendered from the ground truth and integrated into the
robot's map in one column sweep.

The scene is what the camera sees, the map the robot's belief; this is the one place that holds
both. :func:`render_into_map` gives the same depth frame and the same map update as
``render_depth`` followed by ``OccupancyMap.integrate``, bit for bit
(``tests/test_sweep_equivalence.py``), in about three quarters of their time: the renderer's
sweep records the map's voxels as it goes, and the map walks only the rays the sweep could not
decide (docs/decisions.md, "One sweep senses a frame").

:class:`TurnSensor` senses the frames of a turn in place (a pan, a look-around) as the cylinder
they cover together: every frame adds only the columns of the cylinder that no frame of the turn
has covered yet, so each ray of the panorama is cast once instead of a pixel column about ten
times (docs/decisions.md, "A pan senses its panorama").

Beyond the pinhole camera (``sensor.kind``, issue 20; docs/pan-study.md): :func:`mount_yaw` is the
spinning mount's angle at a motion time (the camera's yaw is the body's plus it), and
:class:`LidarSensor` senses a 360-degree LiDAR scan as the sectors of
:class:`~opal_explore.camera.LidarModel`, each through :func:`render_into_map` (the same ray caster
and map integration as a camera frame).
"""

from __future__ import annotations

import math

import numpy as np

from opal_explore.camera import CameraModel, CylinderSector, LidarModel
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose, wrap_angle
from opal_explore.mapping.occupancy import OccupancyMap, Update
from opal_explore.sensing.raycast import cast_pose
from opal_explore.world.scene import Scene


def render_into_map(scene: Scene, camera: CameraModel | CylinderSector, pose: Pose,
                    omap: OccupancyMap) -> tuple[np.ndarray, Update]:
    """The depth frame ``(H, W)`` float32 seen from ``pose``, integrated into ``omap``; returns
    ``(depth, update)``. The map must lie on the scene's grid. ``camera`` may be a sector of a
    turn's cylinder (:class:`TurnSensor`)."""
    grid, mg = scene.grid, omap.grid
    if mg is not grid and (tuple(mg.shape) != tuple(grid.shape) or mg.resolution != grid.resolution
            or not np.array_equal(mg.origin_array, grid.origin_array)):
        raise OpalInputError(f"the map's grid ({tuple(mg.shape)} voxels of {mg.resolution} m "
                             f"at {mg.origin_array.tolist()}) is not the scene's")
    mark, touched = omap.frame_buffers(camera)
    _, _, _, depth, n_t = cast_pose(scene, pose, camera.unit_dirs, camera.min_range_m,
                                camera.max_range_m, camera,
                                record=(mark, touched, omap.s_hit_max(camera)))
    return depth, omap.finish_swept(camera, pose, depth, n_t)


CENTRE_TOL_M = 1e-6  # a turn's frames lie this close to its first (a trajectory's samples differ in the last bits)


def turn_weight(camera: CameraModel, yaw_rate_dps: float, rate_hz: float) -> float:
    """How many frames of a turn at ``yaw_rate_dps`` see one azimuth: the frame's width in
    bearing over the turn between two frames."""
    return 2.0 * camera.edge_bearing_rad() / (math.radians(yaw_rate_dps) / rate_hz)


def merge_updates(updates: list[Update], n_known: int) -> Update:
    """One :class:`Update` for several applied one after the other (boxes joined)."""
    boxes = [(u.box_lo, u.box_hi) for u in updates if u.box_lo is not None]
    newly = [u.newly_known for u in updates if len(u.newly_known)]
    return Update(np.min([b[0] for b in boxes], axis=0) if boxes else None,
                  np.max([b[1] for b in boxes], axis=0) if boxes else None,
                  np.concatenate(newly) if newly else np.zeros(0, dtype=np.int64), n_known)


class TurnSensor:
    """The depth frames of one turn in place, sensed as the cylinder they cover around its centre.

    A frame at yaw ``psi`` sees the bearings ``psi ± camera.edge_bearing_rad()``; the cylinder's
    columns lie ``camera.panorama_step_rad(col_oversample)`` apart in azimuth (a pinhole's centre
    step over ``col_oversample``), its rows are the image's, ``row_oversample`` times as dense,
    over the same vertical field of view, to the same range. :meth:`sense` renders and integrates
    (``render_into_map``, the same map rules) the columns of the frame that no earlier frame of
    the turn covered, at most the whole circle once; :meth:`reset` starts a new turn. A frame away
    from the turn's centre is not the turn's: ``sense`` returns None and the caller senses it as a
    frame. Each update counts ``weight`` times (the frames that would have seen the voxel: a
    frame updates a voxel once, a pan's frames about ten times). Deterministic: what is cast
    depends on the poses alone."""

    def __init__(self, camera: CameraModel, col_oversample: int, row_oversample: int,
                 weight: float = 1.0):
        self.camera = camera
        self.weight = float(weight)  # observations each update stands for (OccupancyMap.set_update_weight)
        self.row_oversample = int(row_oversample)
        self.step = camera.panorama_step_rad(int(col_oversample))
        self.n_full = int(round(2.0 * math.pi / self.step))
        self.half = int(math.floor(camera.edge_bearing_rad() / self.step + 1e-9))
        self.max_chunk = int(math.floor(0.5 * math.pi / self.step + 1e-9))  # columns a sector
        self._sectors: dict[int, CylinderSector] = {}
        self.rays_cast = 0  # rays cast by this sensor (all turns)
        self.reset()

    def reset(self) -> None:
        """A new turn starts: nothing of it is covered yet."""
        self._centre: tuple[float, float, float] | None = None
        self._yaw0 = 0.0  # yaw of the turn's first frame: column 0 faces it
        self._yaw_last = 0.0
        self._turned = 0.0  # unwrapped yaw since the first frame
        self._lo, self._hi = 0, -1  # columns covered (inclusive, relative to yaw0)

    def _sector(self, n: int) -> CylinderSector:
        sec = self._sectors.get(n)
        if sec is None:
            sec = self._sectors[n] = CylinderSector(self.camera, n, self.step, self.row_oversample)
        return sec

    def sense(self, scene: Scene, pose: Pose, omap: OccupancyMap) -> Update | None:
        """Integrate what the frame at ``pose`` adds to the turn's cylinder; None (nothing
        done) when ``pose`` is not at the turn's centre."""
        xyz = (pose.x, pose.y, pose.z)
        if self._centre is None:
            self._centre, self._yaw0, self._yaw_last = xyz, pose.yaw, pose.yaw
        elif max(abs(a - b) for a, b in zip(xyz, self._centre, strict=True)) > CENTRE_TOL_M:
            return None
        self._turned += wrap_angle(pose.yaw - self._yaw_last)
        self._yaw_last = pose.yaw
        mid = self._turned / self.step
        lo = int(math.ceil(mid - self.half - 1e-9))
        hi = int(math.floor(mid + self.half + 1e-9))
        spans = []
        if self._hi < self._lo:
            spans.append((lo, hi))
            self._lo, self._hi = lo, hi
        else:
            room = self.n_full - (self._hi - self._lo + 1)  # columns of the circle still uncovered
            if hi > self._hi and room > 0:
                top = min(hi, self._hi + room)
                spans.append((self._hi + 1, top))
                room -= top - self._hi
                self._hi = top
            if lo < self._lo and room > 0:
                bottom = max(lo, self._lo - room)
                spans.append((bottom, self._lo - 1))
                self._lo = bottom
        updates = []
        omap.set_update_weight(self.weight)
        try:
            for a, b in spans:
                while a <= b:
                    e = min(b, a + self.max_chunk - 1)
                    sec = self._sector(e - a + 1)
                    yaw = self._yaw0 + 0.5 * (a + e) * self.step
                    _, upd = render_into_map(scene, sec, Pose(pose.x, pose.y, pose.z, yaw), omap)
                    self.rays_cast += sec.n_rays
                    updates.append(upd)
                    a = e + 1
        finally:
            omap.set_update_weight(1.0)
        return merge_updates(updates, omap.n_known)


def mount_yaw(motion_s: float, mount_rate_dps: float) -> float:
    """The spinning mount's angle (rad, in [-pi, pi)) relative to the body after ``motion_s``
    seconds of motion (flight and pans; the mission's motion clock, so a run is reproducible):
    it turns at ``mount_rate_dps`` counter-clockwise from 0 at take-off, whatever the body does."""
    return float(wrap_angle(math.radians(mount_rate_dps) * motion_s))


class LidarSensor:
    """One 360-degree scan of a :class:`~opal_explore.camera.LidarModel` from a pose: its sectors
    rendered and integrated one after the other (each an ordinary frame of the fused sweep), the
    updates merged. Each update counts once (a scan sees a voxel once, as a frame does)."""

    def __init__(self, lidar: LidarModel):
        self.lidar = lidar
        self.rays_cast = 0

    def sense(self, scene: Scene, pose: Pose, omap: OccupancyMap) -> tuple[list[np.ndarray], Update]:
        """Integrate the scan at ``pose`` into ``omap``: ``(depths of the sectors, update)``."""
        depths, updates = [], []
        for sec, yaw in zip(self.lidar.sectors, self.lidar.sector_yaws(pose.yaw), strict=True):
            depth, upd = render_into_map(scene, sec, Pose(pose.x, pose.y, pose.z, yaw), omap)
            self.rays_cast += sec.n_rays
            depths.append(depth)
            updates.append(upd)
        return depths, merge_updates(updates, omap.n_known)
