"""Pinhole camera model of the forward depth camera (and the RGB camera on the same mount).

Body frame: x forward, y left, z up; the camera sits at the body origin and flies level. The ray
of pixel ``(r, c)`` is ``[1, -u, -v]`` with ``u = tan(hfov/2)·(2(c+0.5)/W − 1)`` and
``v = tan(vfov/2)·(2(r+0.5)/H − 1)`` (row 0 at the top), so a z-depth ``d`` is the point
``p + R(yaw)·ray·d``.

Both the renderer (``sensing``) and the map integration (``mapping``) cast these rays, so the
model sits below both, beside ``world``: the robot's map needs no ground truth to know its camera.

A turn in place sees, over its frames, a cylinder around one centre: :class:`CylinderSector` is
a slice of it (columns a fixed azimuth step apart, each column the rays of a pinhole's centre
column), with the attributes the column sweeps read, so that the renderer and the map sweep it
as they sweep a frame (``sim.sensor.TurnSensor``).
"""

from __future__ import annotations

import math

import numpy as np

from opal_explore.config import CameraConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose


def pinhole_rays(width_px: int, height_px: int, hfov_deg: float, vfov_deg: float) -> np.ndarray:
    """Body-frame rays ``[1, -u, -v]`` (H*W, 3) float64, row-major over the image."""
    tu = math.tan(math.radians(hfov_deg) / 2.0)
    tv = math.tan(math.radians(vfov_deg) / 2.0)
    u = tu * (2.0 * (np.arange(width_px) + 0.5) / width_px - 1.0)
    v = tv * (2.0 * (np.arange(height_px) + 0.5) / height_px - 1.0)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    rays = np.empty((height_px * width_px, 3), dtype=np.float64)
    rays[:, 0] = 1.0
    rays[:, 1] = -uu.ravel()
    rays[:, 2] = -vv.ravel()
    return rays


def column_slope_steps(unit_dirs: np.ndarray, height_px: int, width_px: int) -> np.ndarray:
    """(W,) per image column: the largest step of elevation slope (z over horizontal length)
    between consecutive rows, the basis of the column sweeps of ``raycast.py`` and the map
    integration; -1 where the column's rays do not share one vertical plane or do not look
    lower from row to row (the sweeps then walk those rays one by one)."""
    d = np.asarray(unit_dirs, dtype=np.float64).reshape(height_px, width_px, 3)
    horiz = np.hypot(d[..., 0], d[..., 1])
    slope = d[..., 2] / np.where(horiz > 0.0, horiz, np.nan)
    ratio = d[..., 1] / np.where(d[..., 0] != 0.0, d[..., 0], np.nan)
    same_plane = np.all(np.abs(ratio - ratio[height_px // 2]) <= 1e-12 * (1.0 + np.abs(ratio)), axis=0)
    same_plane &= np.all(d[..., 0] > 0.0, axis=0)  # every ray looks forward
    if height_px < 2:
        return np.full(width_px, -1.0)
    steps = slope[:-1] - slope[1:]
    lower = np.all(steps > 1e-12 * (1.0 + np.abs(slope[:-1])), axis=0)
    out = np.where(same_plane & lower, steps.max(axis=0) * (1.0 + 1e-9), -1.0)
    return np.ascontiguousarray(np.nan_to_num(out, nan=-1.0))


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation R(yaw) about world z, body to world."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class CameraModel:
    """Depth camera rays (and RGB camera rays) from a :class:`CameraConfig`.

    ``ray_dirs`` are the contract's un-normalised body rays; ``unit_dirs`` and ``ray_norms``
    are what the raycaster and the map integration share.
    """

    def __init__(self, camera_cfg: CameraConfig):
        c = camera_cfg
        for name in ("width_px", "height_px", "rgb_width_px", "rgb_height_px"):
            value = getattr(c, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise OpalInputError(f"setting camera.{name} must be a positive integer, got {value!r}")
        for name in ("hfov_deg", "vfov_deg"):
            value = getattr(c, name)
            if not 0.0 < value < 180.0:
                raise OpalInputError(f"setting camera.{name} must lie in (0, 180), got {value!r}")
        if not 0.0 <= c.min_range_m < c.max_range_m or not math.isfinite(c.max_range_m):
            raise OpalInputError(
                f"settings need 0 <= camera.min_range_m < camera.max_range_m, got {c.min_range_m!r}, {c.max_range_m!r}")
        self.cfg = c
        self.width_px = c.width_px
        self.height_px = c.height_px
        self.hfov_deg = c.hfov_deg
        self.vfov_deg = c.vfov_deg
        self.min_range_m = c.min_range_m
        self.max_range_m = c.max_range_m
        self.rgb_width_px = c.rgb_width_px
        self.rgb_height_px = c.rgb_height_px
        self.ray_dirs = pinhole_rays(c.width_px, c.height_px, c.hfov_deg, c.vfov_deg)
        self.ray_norms = np.linalg.norm(self.ray_dirs, axis=1)
        self.unit_dirs = np.ascontiguousarray(self.ray_dirs / self.ray_norms[:, None])
        rgb = pinhole_rays(c.rgb_width_px, c.rgb_height_px, c.hfov_deg, c.vfov_deg)
        self.rgb_unit_dirs = np.ascontiguousarray(rgb / np.linalg.norm(rgb, axis=1)[:, None])
        self.column_slope_step = column_slope_steps(self.unit_dirs, c.height_px, c.width_px)
        self._tan_half_h = math.tan(math.radians(c.hfov_deg) / 2.0)
        self._tan_half_v = math.tan(math.radians(c.vfov_deg) / 2.0)

    @property
    def n_rays(self) -> int:
        return self.width_px * self.height_px

    def panorama_rows(self, oversample: int) -> np.ndarray:
        """((H - 1) * oversample + 1,) the ``v`` of the rows of a turn's cylinder
        (:class:`CylinderSector`): from the image's top row to its bottom row, ``oversample``
        times as dense (the image's own rows among them), so that the cylinder sees no higher
        and no lower than the frames."""
        m = int(oversample)
        edge = self._tan_half_v * (1.0 - 1.0 / self.height_px)
        return np.linspace(-edge, edge, (self.height_px - 1) * m + 1)

    def panorama_step_rad(self, oversample: int) -> float:
        """Azimuth step of a turn's cylinder: the angle between the image's two centre columns
        (the widest between neighbours) over ``oversample``, rounded down so that a whole number
        of columns makes 360 degrees."""
        step = 2.0 * math.atan(self._tan_half_h / self.width_px) / int(oversample)
        return 2.0 * math.pi / math.ceil(2.0 * math.pi / step - 1e-9)

    def edge_bearing_rad(self) -> float:
        """Bearing of the outermost pixel columns' centres from the optical axis (either side)."""
        return float(abs(self.pixel_bearings()[0]))

    def world_rays(self, yaw: float) -> np.ndarray:
        """(H*W, 3) rays ``R(yaw)·[1, -u, -v]`` in the world frame (not normalised)."""
        return self.ray_dirs @ yaw_matrix(yaw).T

    def pixel_bearings(self) -> np.ndarray:
        """(W,) yaw offset (rad, counter-clockwise) of each image column from the optical axis."""
        u = self._tan_half_h * (2.0 * (np.arange(self.width_px) + 0.5) / self.width_px - 1.0)
        return -np.arctan(u)

    def points(self, pose: Pose, depth: np.ndarray) -> np.ndarray:
        """World points (N, 3) of the pixels with a return (depth > 0), row-major order."""
        d = np.asarray(depth, dtype=np.float64).reshape(-1)
        if d.size != self.n_rays:
            raise OpalInputError(f"depth has {d.size} pixels, camera has {self.n_rays}")
        keep = d > 0.0
        return pose_xyz(pose) + (self.world_rays(pose.yaw)[keep] * d[keep, None])

    def project(self, pose: Pose, points) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Project world points (N, 3) into the depth image.

        Returns ``(row, col, z_depth, inside)``: float pixel coordinates (centres at ``+0.5``),
        the z-depth, and whether the point lies in the frustum within the depth range
        (Euclidean distance in ``[min_range_m, max_range_m]``).
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64)) - pose_xyz(pose)
        body = p @ yaw_matrix(pose.yaw)  # world -> body: R^T p, row-wise
        z = body[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = -body[:, 1] / z
            v = -body[:, 2] / z
        col = (u / self._tan_half_h + 1.0) * 0.5 * self.width_px
        row = (v / self._tan_half_v + 1.0) * 0.5 * self.height_px
        dist = np.linalg.norm(p, axis=1)
        inside = ((z > 0.0) & (col >= 0.0) & (col < self.width_px) & (row >= 0.0)
                  & (row < self.height_px) & (dist >= self.min_range_m) & (dist <= self.max_range_m))
        return row, col, z, inside


def cylinder_rays(n_cols: int, col_step_rad: float, v: np.ndarray) -> np.ndarray:
    """Body-frame rays (H*n_cols, 3) of a cylinder sector, row-major: column ``c`` at bearing
    ``(c + 0.5 - n_cols / 2) * col_step_rad`` (counter-clockwise, centred on the x axis), row
    ``r`` the ray ``[cos b, sin b, -v[r]]`` (a pinhole's centre column turned by ``b``, so a
    z-depth ``d`` is again the point ``p + R(yaw)·ray·d``, the horizontal distance times 1)."""
    b = (np.arange(n_cols) + 0.5 - 0.5 * n_cols) * col_step_rad
    vv, bb = np.meshgrid(np.asarray(v, dtype=np.float64), b, indexing="ij")
    rays = np.empty((vv.size, 3), dtype=np.float64)
    rays[:, 0] = np.cos(bb).ravel()
    rays[:, 1] = np.sin(bb).ravel()
    rays[:, 2] = -vv.ravel()
    return rays


class CylinderSector:
    """``n_cols`` columns of the cylinder a turn in place covers, ``col_step_rad`` apart in
    azimuth, centred on the body x axis, with the rows of ``camera``'s centre column
    ``oversample`` times as dense (``camera.panorama_rows``). It has what the column sweeps read
    of a :class:`CameraModel` (``unit_dirs``, ``ray_norms``, ``column_slope_step``, size, range),
    so ``sim.sensor.render_into_map`` renders and integrates it like a frame. At most 90 degrees
    wide: every column must look forward for the sweeps."""

    def __init__(self, camera: CameraModel, n_cols: int, col_step_rad: float, oversample: int):
        self._build(n_cols, col_step_rad, camera.panorama_rows(oversample), camera.min_range_m,
                    camera.max_range_m)

    @classmethod
    def of_rows(cls, n_cols: int, col_step_rad: float, v: np.ndarray, min_range_m: float,
                max_range_m: float) -> CylinderSector:
        """A sector with rows ``v`` of its own (top to bottom, increasing; the ray of row ``r``
        rises by ``-v[r]`` per unit of horizontal length): a LiDAR's beams (:class:`LidarModel`)."""
        sec = cls.__new__(cls)
        sec._build(n_cols, col_step_rad, np.asarray(v, dtype=np.float64), min_range_m, max_range_m)
        return sec

    def _build(self, n_cols: int, col_step_rad: float, v: np.ndarray, min_range_m: float,
               max_range_m: float) -> None:
        if n_cols < 1 or n_cols * col_step_rad > math.pi / 2 + 1e-12:
            raise ValueError(f"a cylinder sector of {n_cols} columns {col_step_rad} rad apart")
        self.width_px = int(n_cols)
        self.height_px = len(v)
        self.min_range_m = float(min_range_m)
        self.max_range_m = float(max_range_m)
        self.ray_dirs = cylinder_rays(self.width_px, col_step_rad, v)
        self.ray_norms = np.linalg.norm(self.ray_dirs, axis=1)
        self.unit_dirs = np.ascontiguousarray(self.ray_dirs / self.ray_norms[:, None])
        self.column_slope_step = column_slope_steps(self.unit_dirs, self.height_px, self.width_px)

    @property
    def n_rays(self) -> int:
        return self.width_px * self.height_px


LIDAR_SECTORS = 4  # a scan is swept as four 90-degree sectors: a sector's columns must all look forward


class LidarModel:
    """A 360-degree scanning LiDAR from a :class:`~opal_explore.config.SensorConfig`: ``lidar_beams``
    beams evenly spaced in elevation over ``lidar_vfov_deg`` (centred on the horizon; a single beam
    looks level), ``lidar_columns`` azimuths a turn, ``lidar_min_range_m`` to ``lidar_max_range_m``.
    One scan is the full circle around the sensor's position, body yaw at its column 0's
    sector centre; it is swept as :data:`LIDAR_SECTORS` :class:`CylinderSector` s of its own rows
    (``sectors``, each rendered and integrated like a frame, ``sector_yaws(yaw)`` their axes), so
    the LiDAR reuses the camera's ray caster and map integration. A depth is again the horizontal
    distance (the point ``p + R(yaw)·ray·d``)."""

    def __init__(self, sensor_cfg):
        s = sensor_cfg
        if (s.lidar_beams < 1 or not 0.0 < s.lidar_vfov_deg < 180.0 or s.lidar_columns < LIDAR_SECTORS
                or s.lidar_columns % LIDAR_SECTORS or not 0.0 <= s.lidar_min_range_m < s.lidar_max_range_m):
            raise OpalInputError(f"a LiDAR of {s.lidar_beams} beams over {s.lidar_vfov_deg} deg, {s.lidar_columns} "
                                 f"columns, range {s.lidar_min_range_m}-{s.lidar_max_range_m} m sees nothing")
        half = math.radians(s.lidar_vfov_deg) / 2.0
        self.elevations_rad = (np.linspace(half, -half, s.lidar_beams) if s.lidar_beams > 1
                               else np.zeros(1))  # top to bottom
        self.n_beams = int(s.lidar_beams)
        self.n_columns = int(s.lidar_columns)
        self.min_range_m = float(s.lidar_min_range_m)
        self.max_range_m = float(s.lidar_max_range_m)
        self.vfov_deg = float(s.lidar_vfov_deg)
        step = 2.0 * math.pi / self.n_columns
        per = self.n_columns // LIDAR_SECTORS
        v = -np.tan(self.elevations_rad)
        self.sectors = [CylinderSector.of_rows(per, step, v, self.min_range_m, self.max_range_m)
                        for _ in range(LIDAR_SECTORS)]

    @property
    def n_rays(self) -> int:
        return self.n_beams * self.n_columns

    def sector_yaws(self, yaw: float) -> list[float]:
        """The world yaws of the sectors' axes for a scan at body yaw ``yaw``."""
        return [yaw + k * (2.0 * math.pi / LIDAR_SECTORS) for k in range(LIDAR_SECTORS)]


def pose_xyz(pose: Pose) -> np.ndarray:
    """Camera position of a pose (the camera sits at the body origin)."""
    return np.array([pose.x, pose.y, pose.z], dtype=np.float64)
