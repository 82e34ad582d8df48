"""Log-odds occupancy map: depth integration, FUEL's sensor model, incremental clearance counts."""

import math

import numpy as np
import pytest
from scipy import ndimage

from opal_explore.camera import CameraModel
from opal_explore.config import CameraConfig, MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from opal_explore.mapping.occupancy import clearance_ball, logit
from opal_explore.sensing import render_depth
from opal_explore.world.scene import Scene

RES = 0.1
CAM = CameraModel(CameraConfig())


def empty_scene(size_m) -> Scene:
    grid = GridSpec.from_bounds([0, 0, 0], size_m, RES)
    return Scene("empty", grid, np.zeros(grid.shape, dtype=bool))


def sense(omap: OccupancyMap, scene: Scene, pose: Pose):
    return omap.integrate(CAM, pose, render_depth(scene, CAM, pose))


def brute_force_blocked(omap: OccupancyMap) -> np.ndarray:
    """Not-FREE voxels (outside the box included) in each clearance ball, by correlation."""
    ball = clearance_ball(omap.cfg.clearance_m, RES)
    r = int(np.abs(ball).max())
    kernel = np.zeros((2 * r + 1,) * 3, dtype=np.int32)
    kernel[tuple((ball + r).T)] = 1
    not_free = (omap.state != FREE).reshape(omap.shape).astype(np.int32)
    return ndimage.correlate(not_free, kernel, mode="constant", cval=1).reshape(-1)


def test_integration_leaves_the_voxels_behind_a_one_voxel_wall_unknown():
    grid = GridSpec.from_bounds([0, 0, 0], [6.0, 6.0, 3.0], RES)
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in grid.shape], indexing="ij"), -1).reshape(-1, 3)
    centres = grid.center_of(idx)
    for normal in ((1.0, 0.35, 0.0), (1.0, -0.9, 0.25), (0.6, 1.0, -0.4)):
        n = np.asarray(normal) / np.linalg.norm(normal)
        k = float(n @ np.array([3.2, 3.0, 1.5]))
        signed = centres @ n - k
        half = 0.5 * RES * np.abs(n).sum()
        wall = np.abs(signed) <= half + 1e-12
        scene = Scene("wall", grid, wall.reshape(grid.shape))
        omap = OccupancyMap(grid, MapConfig())
        for yaw in np.arange(-1.0, 1.01, 0.25):
            sense(omap, scene, Pose(1.0, 3.0, 1.5, yaw))
        behind = signed > half
        assert np.all(omap.state[behind] == UNKNOWN)
        assert np.all(omap.state[wall] != FREE)  # the wall is never carved
        assert (omap.state[wall] == OCCUPIED).sum() > 500


def test_closed_room_is_known_after_turns_and_nothing_outside_it():
    grid = GridSpec.from_bounds([0, 0, 0], [7.0, 6.5, 3.5], RES)
    inner_lo, inner_hi = np.array([10, 10, 5]), np.array([59, 54, 29])  # interior voxel indices
    ii, jj, kk = np.meshgrid(*[np.arange(s) for s in grid.shape], indexing="ij")
    ijk = np.stack([ii, jj, kk], -1)
    interior = np.all((ijk >= inner_lo) & (ijk <= inner_hi), axis=-1)
    room = np.all((ijk >= inner_lo - 1) & (ijk <= inner_hi + 1), axis=-1)
    shell = room & ~interior
    surface = shell & ndimage.binary_dilation(interior)  # 6-neighbours of the interior
    scene = Scene("room", grid, shell)
    omap = OccupancyMap(grid, MapConfig())
    for x, y in ((2.0, 2.0), (4.8, 2.0), (2.0, 4.4), (4.8, 4.4), (3.5, 3.2)):
        for z in (1.0, 1.8, 2.6):
            for yaw in np.radians(np.arange(0, 360, 30)):
                sense(omap, scene, Pose(x, y, z, yaw))
    known = (omap.state != UNKNOWN).reshape(grid.shape)
    assert not known[~room].any()
    assert known[interior | surface].mean() >= 0.98
    assert np.all(omap.state.reshape(grid.shape)[interior & known] == FREE)
    assert np.all(omap.state.reshape(grid.shape)[surface & known] == OCCUPIED)


def test_blocked_counts_equal_a_brute_force_recount_after_random_updates():
    rng = np.random.default_rng(7)
    grid = GridSpec.from_bounds([0, 0, 0], [5.0, 4.0, 2.5], RES)
    occ = np.zeros(grid.shape, dtype=bool)
    for _ in range(25):
        lo = rng.integers(0, np.asarray(grid.shape) - 3)
        hi = lo + rng.integers(1, 8, size=3)
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    scene = Scene("boxes", grid, occ)
    for clearance in (0.3, 0.2):
        omap = OccupancyMap(grid, MapConfig(clearance_m=clearance))
        assert np.all(omap.blocked == len(clearance_ball(clearance, RES)))
        for step in range(12):
            pose = Pose(*rng.uniform([0.3, 0.3, 0.3], [4.7, 3.7, 2.2]), rng.uniform(-np.pi, np.pi))
            sense(omap, scene, pose)
            if step % 4 == 1:
                flat = rng.integers(0, grid.size, 300)
                omap.set_states(flat, rng.integers(0, 3, 300))
            if step % 4 == 3:
                omap.mark_free_sphere(pose.xyz, 0.4)
            assert np.array_equal(omap.blocked, brute_force_blocked(omap))
        assert np.array_equal(omap.recount_blocked(), omap.blocked)


def test_hits_win_over_misses_within_one_frame():
    scene = empty_scene([6.0, 6.0, 3.0])
    pose = Pose(2.02, 3.01, 1.53, 0.0)
    for pixel in (0, CAM.n_rays // 2 + 80, CAM.n_rays - 1):  # first, middle and last ray
        omap = OccupancyMap(scene.grid, MapConfig())
        depth = np.zeros(CAM.n_rays, dtype=np.float32)
        depth[pixel] = 0.35
        end = pose.xyz + CAM.world_rays(pose.yaw)[pixel] * 0.35
        v = int(scene.grid.flat(scene.grid.index_of(end))[0])
        u = omap.integrate(CAM, pose, depth)
        assert omap.state[v] == OCCUPIED  # its neighbours' rays all pass through v as misses
        assert omap.logodds[v] == np.float32(logit(0.8) + logit(0.65))  # one hit, no miss
        assert v in set(u.newly_known.tolist())


def test_each_voxel_is_updated_once_per_frame():
    scene = empty_scene([6.0, 6.0, 3.0])
    omap = OccupancyMap(scene.grid, MapConfig())
    pose = Pose(2.05, 3.05, 1.55, 0.3)
    cam_voxel = int(scene.grid.flat(scene.grid.index_of(pose.xyz))[0])
    l_occ, l_miss = logit(0.8), logit(0.35)
    sense(omap, scene, pose)  # every ray passes through the camera voxel
    assert omap.logodds[cam_voxel] == pytest.approx(l_occ + l_miss, abs=1e-6)
    sense(omap, scene, pose)
    assert omap.logodds[cam_voxel] == pytest.approx(l_occ + 2 * l_miss, abs=1e-6)


def test_log_odds_follow_fuels_model_with_clamping():
    grid = GridSpec.from_bounds([0, 0, 0], [4.0, 3.0, 3.0], RES)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[30] = True  # wall face at x = 3.0
    scene = Scene("wall", grid, occ)
    omap = OccupancyMap(grid, MapConfig())
    pose = Pose(1.05, 1.55, 1.55, 0.0)
    wall_v = int(grid.flat([[30, 15, 15]])[0])
    free_v = int(grid.flat([[20, 15, 15]])[0])
    l_hit, l_miss, l_min, l_max, l_occ = (logit(p) for p in (0.65, 0.35, 0.12, 0.90, 0.80))
    sense(omap, scene, pose)
    assert omap.logodds[wall_v] == pytest.approx(l_occ + l_hit, abs=1e-6)
    assert omap.logodds[free_v] == pytest.approx(l_occ + l_miss, abs=1e-6)
    assert omap.state[wall_v] == OCCUPIED and omap.state[free_v] == FREE
    for _ in range(8):
        u = sense(omap, scene, pose)
    assert omap.logodds[wall_v] == pytest.approx(l_max, abs=1e-6)
    assert omap.logodds[free_v] == pytest.approx(l_min, abs=1e-6)
    assert u.box_lo is None and len(u.newly_known) == 0  # saturated: nothing changes any more


def test_max_range_rays_clear_free_space_up_to_5_m():
    scene = empty_scene([12.0, 12.0, 7.0])
    omap = OccupancyMap(scene.grid, MapConfig())
    pose = Pose(6.03, 6.02, 3.51, 0.4)
    u = omap.integrate(CAM, pose, np.zeros((CAM.height_px, CAM.width_px), dtype=np.float32))
    units = CAM.world_rays(pose.yaw) / CAM.ray_norms[:, None]
    for dist, want in ((0.5, FREE), (2.5, FREE), (4.9, FREE)):
        pts = pose.xyz + units * dist
        assert np.all(omap.state_at(pts) == want)
    assert np.all(omap.state_at(pose.xyz + units * 5.25) == UNKNOWN)
    known = np.flatnonzero(omap.state != UNKNOWN)
    lo = scene.grid.origin_array + scene.grid.unflat(known) * RES
    nearest = np.clip(pose.xyz, lo, lo + RES)  # closest point of each known voxel to the camera
    assert np.linalg.norm(nearest - pose.xyz, axis=1).max() <= 5.0 + 1e-9
    assert np.all(omap.state[known] == FREE) and u.n_known == len(known)


def test_update_reports_the_changed_box_the_newly_known_voxels_and_the_count():
    scene = empty_scene([6.0, 6.0, 3.0])
    scene.occupied[45:, :, :] = True
    omap = OccupancyMap(scene.grid, MapConfig())
    total = 0
    for yaw in (0.0, 0.8, 0.8):
        before_state = omap.state.copy()
        before_l = omap.logodds.copy()
        u = sense(omap, scene, Pose(2.0, 3.0, 1.5, yaw))
        changed = np.flatnonzero((omap.state != before_state) | (omap.logodds != before_l))
        ijk = scene.grid.unflat(changed)
        assert np.array_equal(u.box_lo, ijk.min(axis=0)) and np.array_equal(u.box_hi, ijk.max(axis=0))
        newly = np.flatnonzero((before_state == UNKNOWN) & (omap.state != UNKNOWN))
        assert np.array_equal(np.sort(u.newly_known), newly) and u.newly_known.dtype == np.int64
        total += len(newly)
        assert u.n_known == total == omap.n_known == int((omap.state != UNKNOWN).sum())


def test_flight_band_and_traversable_voxels():
    grid = GridSpec.from_bounds([0, 0, 0], [3.0, 2.0, 2.0], RES)
    omap = OccupancyMap(grid, MapConfig(clearance_m=0.3))
    assert omap.band_lo.tolist() == [3, 3, 3] and omap.band_hi.tolist() == [26, 16, 16]
    u = omap.set_states(np.arange(grid.size), FREE)
    assert u.n_known == grid.size and len(u.newly_known) == grid.size
    band = np.zeros(grid.shape, dtype=bool)
    band[3:27, 3:17, 3:17] = True
    assert np.array_equal(omap.traversable_mask(), band)  # outside the box counts as blocked
    wall = int(grid.flat([[15, 10, 10]])[0])
    omap.set_states([wall], OCCUPIED)
    assert not omap.traversable_flat(wall)
    assert not omap.traversable_flat(int(grid.flat([[15, 13, 10]])[0]))  # 0.3 m away
    assert omap.traversable_flat(int(grid.flat([[15, 14, 10]])[0]))  # 0.4 m away
    flags = omap.traversable_flat(grid.flat([[15, 13, 10], [15, 14, 10], [1, 1, 1]]))
    assert flags.tolist() == [False, True, False]
    assert np.array_equal(omap.blocked, brute_force_blocked(omap))


def test_free_sphere_and_set_states_force_states():
    grid = GridSpec.from_bounds([0, 0, 0], [3.0, 3.0, 2.0], RES)
    omap = OccupancyMap(grid, MapConfig())
    centre = np.array([1.5, 1.5, 1.0])
    occupied_v = int(grid.flat(grid.index_of(centre))[0])
    omap.set_states([occupied_v], OCCUPIED)
    u = omap.mark_free_sphere(centre, 0.5)
    inside = omap.sphere_voxels(centre, 0.5)
    all_idx = grid.unflat(np.arange(grid.size))
    near = np.linalg.norm(grid.center_of(all_idx) - centre, axis=1) <= 0.5
    assert np.array_equal(inside, np.flatnonzero(near))
    assert np.all(omap.state[inside] == FREE)  # the occupied voxel the drone stands in too
    assert len(u.newly_known) == len(inside) - 1 and u.n_known == len(inside)
    u = omap.set_states(inside, UNKNOWN)
    assert u.n_known == 0 and len(u.newly_known) == 0 and omap.n_known == 0
    assert np.array_equal(omap.blocked, brute_force_blocked(omap))


def test_bad_input_raises_a_clear_error():
    grid = GridSpec.from_bounds([0, 0, 0], [2.0, 2.0, 2.0], RES)
    omap = OccupancyMap(grid, MapConfig())
    with pytest.raises(OpalInputError, match="depth frame"):
        omap.integrate(CAM, Pose(1, 1, 1, 0), np.zeros((10, 10), dtype=np.float32))
    with pytest.raises(OpalInputError, match="states"):
        omap.set_states([0, 1], [1, 7])
    with pytest.raises(OpalInputError, match="out of the grid"):
        omap.set_states([grid.size], [1])
    with pytest.raises(OpalInputError, match="p_occ"):
        OccupancyMap(grid, MapConfig(p_occ=0.95))
    with pytest.raises(OpalInputError, match="radius"):
        omap.mark_free_sphere([1, 1, 1], -1.0)


def test_camera_on_the_box_boundary_and_outside_it_integrates_safely():
    scene = empty_scene([3.0, 3.0, 2.0])
    omap = OccupancyMap(scene.grid, MapConfig())
    for pose in (Pose(0.0, 1.5, 1.0, 0.0), Pose(3.0, 3.0, 2.0, math.pi), Pose(-1.0, 1.5, 1.0, 0.0)):
        u = sense(omap, scene, pose)
        assert u.n_known == int((omap.state != UNKNOWN).sum())
    assert omap.n_known > 0
    assert np.array_equal(omap.blocked, brute_force_blocked(omap))
