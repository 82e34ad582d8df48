"""Viewpoints of a frontier cluster (FUEL's sampling): rings around the cluster, ranked by coverage.

Candidates lie on ``viewpoint_rings`` circles (radii ``viewpoint_ring_min_m`` ..
``viewpoint_ring_max_m``) around the cluster average ``a_f``, every ``viewpoint_angle_step_deg``,
at the cluster's mean height clamped into the flight band, so that floor- and ceiling-level
clusters still get viewpoints; where that height is not traversable (a ring right above the
floor, through a table) the first traversable height within a few voxels is taken. A candidate
must be inside the box and traversable in the map (FREE, no unknown or occupied voxel within the
clearance, in the band). Its yaw is the mean bearing of the cluster's downsampled cells within
camera range; its coverage is the number of those cells inside the level camera frustum at that
yaw (with a 360-degree sensor, ``config.sensor_view``'s ``all_round``: inside its vertical field at
every azimuth, the yaw then only the body's heading) whose ray passes no occupied and no unknown voxel (FUEL's and FALCON's ``countVisibleCells``;
``frontier.coverage_through_unknown`` lets rays pass unknown voxels, the rule before 2026-12-20).
Candidates covering more than ``min_viewpoint_coverage`` cells are kept, best first, at most
``max_viewpoints``. With ``frontier.clear_of_occupied_m`` > 0 (falcon's finder), those with an
occupied voxel within that distance (a cube, FALCON's ``isNearOccupied``) are kept only when no
clear one is left (FALCON's ``sampleViewpoints``). With ``frontier.unknown_view_cut`` (falcon's
finder), of those left the ones whose camera would look into more unknown voxels than the mean
(plus ``unknown_view_z`` standard deviations) are kept, all of them if none does (FALCON's
z-score cut, :func:`~opal_explore.frontiers.kernels.unknown_in_view`); it needs every candidate's
coverage, so the ranking's pruning is off then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opal_explore.config import CameraConfig, FrontierConfig, SensorView, camera_view
from opal_explore.frontiers.kernels import OCCUPIED, evaluate_viewpoints, unknown_in_view
from opal_explore.grid import GridSpec


@dataclass
class Viewpoint:
    pos: np.ndarray  # (3,) world xyz, m
    yaw: float  # rad, faces the cluster
    coverage: int  # downsampled cluster cells seen from here


class ViewpointSampler:
    """Ring candidates and their coverage test for one grid, frontier and camera setting; ``view``
    (``config.sensor_view``): the sensor's field the coverage counts in, else the camera's frustum."""

    def __init__(self, grid: GridSpec, frontier_cfg: FrontierConfig, camera_cfg: CameraConfig,
                 nudge_vox: int = 0, view: SensorView | None = None):
        self.grid = grid
        self.nudge_vox = max(0, int(nudge_vox))
        self.cfg = frontier_cfg
        self.camera = camera_cfg  # the body camera (FALCON's unknown-view fan reads its frustum)
        self.view = view or camera_view(camera_cfg)
        n_rings = frontier_cfg.viewpoint_rings
        radii = np.linspace(frontier_cfg.viewpoint_ring_min_m, frontier_cfg.viewpoint_ring_max_m, n_rings)
        n_angles = max(1, int(round(360.0 / frontier_cfg.viewpoint_angle_step_deg)))
        phi = -math.pi + np.arange(n_angles) * math.radians(frontier_cfg.viewpoint_angle_step_deg)
        phi = phi[phi < math.pi - 1e-9]
        rr, pp = np.meshgrid(radii, phi, indexing="ij")
        # (M, 3) offsets from the ring centre, ring by ring, angle from -pi counter-clockwise
        self.offsets = np.stack([rr.ravel() * np.cos(pp.ravel()), rr.ravel() * np.sin(pp.ravel()),
                                 np.zeros(rr.size)], axis=1)
        self.tan_h = math.tan(math.radians(min(self.view.hfov_deg, 179.0)) / 2.0)  # all round: unused
        # the voxel cube of FALCON's isNearOccupied (frontier.clear_of_occupied_m; empty when 0)
        r = int(math.floor(frontier_cfg.clear_of_occupied_m / grid.resolution + 1e-9))
        d = np.arange(-r, r + 1)
        self._clear_cube = np.stack(np.meshgrid(d, d, d, indexing="ij"), axis=-1).reshape(-1, 3)
        self.tan_v = math.tan(math.radians(self.view.vfov_deg) / 2.0)
        # FALCON's cam_fov_voxels_: a (2n + 1)^2 grid on the camera's frustum's far plane, body frame
        # (the camera's own field, whatever view the coverage counts in)
        n, far = frontier_cfg.unknown_view_fan, camera_cfg.max_range_m
        cam_h = math.tan(math.radians(camera_cfg.hfov_deg) / 2.0)
        cam_v = math.tan(math.radians(camera_cfg.vfov_deg) / 2.0)
        u = np.linspace(-1.0, 1.0, 2 * n + 1)
        yy, zz = np.meshgrid(u * far * cam_h, u * far * cam_v, indexing="ij")
        self.view_fan = np.stack([np.full(yy.size, far), yy.ravel(), zz.ravel()], axis=1)

    def ring_height(self, omap, z: float) -> float | None:
        """The cluster's mean height clamped into the flight band (voxel centres); None if the band is empty."""
        lo = int(np.asarray(omap.band_lo)[2])
        hi = int(np.asarray(omap.band_hi)[2])
        if lo > hi:
            return None
        oz, res = self.grid.origin[2], self.grid.resolution
        return float(min(max(z, oz + (lo + 0.5) * res), oz + (hi + 0.5) * res))

    def candidates(self, omap, average: np.ndarray) -> np.ndarray:
        """Ring positions (M, 3) around ``average`` that are in the box and traversable.

        Each ring position takes the first traversable height among the ring height and the
        heights up to ``nudge_vox`` voxels above and below it (order 0, +1, -1, +2, ...): a ring
        clamped to the bottom of the band right above a floor, or passing a table top, still
        finds the free space beside it.
        """
        z = self.ring_height(omap, float(average[2]))
        if z is None:
            return np.zeros((0, 3))
        res = self.grid.resolution
        steps = np.zeros(2 * self.nudge_vox + 1)
        steps[1::2] = np.arange(1, self.nudge_vox + 1)
        steps[2::2] = -np.arange(1, self.nudge_vox + 1)
        m, s = len(self.offsets), len(steps)
        pos = np.repeat(self.offsets + np.array([average[0], average[1], z]), s, axis=0)
        pos[:, 2] += np.tile(steps * res, m)
        idx = self.grid.index_of(pos)
        ok = self.grid.in_range(idx)
        ok[ok] = np.asarray(omap.traversable_flat(self.grid.flat(idx[ok])), dtype=bool)
        ok = ok.reshape(m, s)
        has = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        return pos.reshape(m, s, 3)[np.flatnonzero(has), first[has]]

    def near_occupied(self, omap, pos: np.ndarray) -> np.ndarray:
        """Bool per position (N, 3): an occupied voxel within ``clear_of_occupied_m`` along each axis
        (the cube of FALCON's ``isNearOccupied``; voxels outside the box do not count)."""
        idx = self.grid.index_of(pos)[:, None, :] + self._clear_cube[None]  # (N, K, 3)
        inside = self.grid.in_range(idx.reshape(-1, 3)).reshape(idx.shape[:2])
        occ = np.zeros(inside.shape, dtype=bool)
        occ[inside] = np.asarray(omap.state)[self.grid.flat(idx[inside])] == OCCUPIED
        return occ.any(axis=1)

    def viewpoints(self, omap, average: np.ndarray, targets_flat: np.ndarray) -> list[Viewpoint]:
        """Ranked viewpoints (best first) of a cluster with average ``average`` and downsampled
        cells ``targets_flat``: coverage > min_viewpoint_coverage, at most max_viewpoints."""
        cand = self.candidates(omap, average)
        if len(cand) == 0 or len(targets_flat) == 0:
            return []
        t_idx = self.grid.unflat(targets_flat)
        t_pos = self.grid.center_of(t_idx)
        exact_all = self.cfg.unknown_view_cut  # the cut's mean is over every qualified candidate
        yaws, cover = evaluate_viewpoints(
            self._kernel_grid(omap), np.ascontiguousarray(cand), t_pos, t_idx,
            (self.view.min_range_m, self.view.max_range_m, self.tan_h, self.tan_v, self.view.all_round),
            self.cfg.min_viewpoint_coverage, len(cand) if exact_all else self.cfg.max_viewpoints,
            not self.cfg.coverage_through_unknown)
        keep = np.flatnonzero(cover > self.cfg.min_viewpoint_coverage)
        if self.cfg.clear_of_occupied_m > 0 and len(keep) > 1:
            clear = ~self.near_occupied(omap, cand[keep])
            if clear.any():
                keep = keep[clear]
        if exact_all and len(keep) > 1:
            keep = self._unknown_cut(omap, cand[keep], yaws[keep], keep)
        keep = keep[np.argsort(-cover[keep], kind="stable")][: self.cfg.max_viewpoints]
        return [Viewpoint(cand[c].copy(), float(yaws[c]), int(cover[c])) for c in keep]

    def _unknown_cut(self, omap, pos: np.ndarray, yaws: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """FALCON's z-score cut: the entries of ``keep`` whose camera (at ``pos``, ``yaws``) looks
        into more unknown voxels than the mean + ``unknown_view_z`` standard deviations (the
        population's, as FALCON's); all of them when none does."""
        n = unknown_in_view(self._kernel_grid(omap), np.ascontiguousarray(pos),
                            np.ascontiguousarray(yaws, dtype=float), self.view_fan)
        above = n > n.mean() + self.cfg.unknown_view_z * n.std()
        return keep[above] if above.any() else keep

    def _kernel_grid(self, omap) -> tuple:
        """The map as the frontier kernels take it: (state, nx, ny, nz, origin, resolution)."""
        nx, ny, nz = self.grid.shape
        return (omap.state, nx, ny, nz, self.grid.origin_array, self.grid.resolution)
