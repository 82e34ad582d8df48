"""Frontier finder: frontier cells, stable ids, tiny clusters, splitting, viewpoints."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.config import CameraConfig, Config, FrontierConfig
from opal_explore.errors import OpalInputError
from opal_explore.frontiers import FrontierFinder, downsample_cells
from opal_explore.frontiers.kernels import evaluate_viewpoints, unknown_in_view
from opal_explore.frontiers.viewpoints import ViewpointSampler
from opal_explore.geometry import Pose, bearing, wrap_angle
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from opal_explore.world.scene import Scene


def make(size_m, cfg: Config | None = None):
    cfg = cfg or Config()
    grid = GridSpec.from_bounds((0.0, 0.0, 0.0), size_m, cfg.map.resolution_m)
    omap = OccupancyMap(grid, cfg.map)
    return grid, omap, FrontierFinder(grid, cfg.frontier, cfg.camera, cfg.map), cfg


def box_flat(grid: GridSpec, lo, hi) -> np.ndarray:
    """Flat indices of the inclusive voxel box lo..hi."""
    ax = [np.arange(lo[a], hi[a] + 1) for a in range(3)]
    return grid.flat(np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3))


def set_box(omap, finder, lo, hi, state):
    upd = omap.set_states(box_flat(omap.grid, lo, hi), state)
    return finder.update(omap, upd.box_lo, upd.box_hi)


def brute_frontier(state: np.ndarray, shape) -> np.ndarray:
    """Free voxels with an unknown 6-neighbour inside the box (bool grid.shape)."""
    s = state.reshape(shape)
    unk = s == UNKNOWN
    nb = np.zeros(shape, dtype=bool)
    nb[1:] |= unk[:-1]
    nb[:-1] |= unk[1:]
    nb[:, 1:] |= unk[:, :-1]
    nb[:, :-1] |= unk[:, 1:]
    nb[:, :, 1:] |= unk[:, :, :-1]
    nb[:, :, :-1] |= unk[:, :, 1:]
    return (s == FREE) & nb


def owned_cells(finder) -> np.ndarray:
    return np.sort(np.concatenate([f.cells for f in finder.all()] or [np.zeros(0, np.int64)]))


def test_frontier_cells_are_exactly_free_voxels_with_unknown_neighbour_after_random_updates():
    grid, omap, finder, cfg = make((4.0, 4.0, 2.0))
    rng = np.random.default_rng(3)
    shape = np.asarray(grid.shape)
    last_id = -1
    for step in range(30):
        size = rng.integers(2, 16, size=3)
        lo = rng.integers(-3, shape - 2)
        hi = np.minimum(lo + size, shape - 1)
        lo = np.maximum(lo, 0)
        state = rng.choice([FREE, OCCUPIED, UNKNOWN], p=[0.7, 0.15, 0.15]) if step > 2 else FREE
        removed, added = set_box(omap, finder, lo, hi, state)
        if added:  # fresh ids are monotonic, never reused
            assert min(added) > last_id and added == sorted(added)
            last_id = max(added)
        truth = np.flatnonzero(brute_frontier(omap.state, grid.shape))
        cells = owned_cells(finder)
        assert np.array_equal(cells, truth), f"step {step}"
        assert np.array_equal(np.flatnonzero(finder.owner >= 0), truth)
        for f in finder.all():
            assert np.all(finder.owner[f.cells] == f.id)
            assert np.all(np.diff(f.cells) > 0)
    assert truth.size > 500
    # a from-scratch finder on the final map finds the same frontier cells
    _, _, scratch, _ = make((4.0, 4.0, 2.0))
    scratch.update(omap, np.zeros(3, np.int64), shape - 1)
    assert np.array_equal(owned_cells(scratch), cells)
    assert finder.frontier_fraction_left(truth) == 1.0


def two_rooms():
    """Two free rooms in unknown space, 3 m apart; room A can grow towards +x."""
    grid, omap, finder, cfg = make((12.0, 6.0, 3.0))
    set_box(omap, finder, (10, 10, 0), (39, 49, 29), FREE)  # room A: x 1..4 m
    set_box(omap, finder, (70, 10, 0), (109, 49, 29), FREE)  # room B: x 7..11 m
    return grid, omap, finder


def test_unchanged_frontier_keeps_its_id_when_another_region_updates():
    grid, omap, finder = two_rooms()
    room_b = {f.id: f.cells.copy() for f in finder.all() if f.average[0] > 6.0}
    assert len(room_b) >= 2
    removed, added = set_box(omap, finder, (40, 10, 0), (49, 49, 29), FREE)  # room A grows
    assert removed and added
    assert not set(removed) & set(room_b)
    for fid, cells in room_b.items():
        assert finder.get(fid) is not None
        assert np.array_equal(finder.get(fid).cells, cells)


def test_changed_cluster_gets_a_new_id():
    grid, omap, finder = two_rooms()
    before = {f.id for f in finder.all()}
    face = finder.overlapping_ids(box_flat(grid, (39, 10, 0), (39, 49, 29)))  # A's +x face
    assert face
    removed, added = set_box(omap, finder, (40, 10, 0), (49, 49, 29), FREE)
    assert face <= set(removed)
    assert set(removed) <= before
    assert min(added) > max(before)
    for fid in removed:
        assert finder.get(fid) is None


def test_clusters_under_min_cells_are_tiny_and_never_active():
    grid, omap, finder, cfg = make((3.0, 3.0, 3.0))
    set_box(omap, finder, (10, 10, 10), (12, 12, 12), FREE)  # 3x3x3 pocket: 26 frontier cells
    (f,) = finder.all()
    assert f.tiny and f.n_cells == 26 and f.dormant
    assert finder.active() == []
    assert finder.overlapping_ids(f.cells) == set()


def test_tiny_cluster_is_absorbed_when_its_frontier_grows():
    grid, omap, finder, cfg = make((3.0, 3.0, 3.0))
    set_box(omap, finder, (5, 5, 15), (12, 12, 15), FREE)  # a 64-voxel sheet: every cell frontier
    (first,) = finder.all()
    assert first.tiny
    removed, added = set_box(omap, finder, (13, 5, 15), (20, 12, 15), FREE)  # seen further
    assert removed == [first.id]
    (f,) = finder.all()
    assert f.n_cells == 128 and not f.tiny


def test_long_frontier_is_split_into_pieces_within_split_radius():
    grid, omap, finder, cfg = make((12.0, 4.0, 3.0))
    set_box(omap, finder, (0, 0, 0), (119, 19, 29), FREE)  # a 12 m frontier face at y = 2 m
    pieces = finder.all()
    assert len(pieces) >= 3
    assert all(not f.tiny for f in pieces)
    r = cfg.frontier.split_radius_m
    for f in pieces:
        xy_ds = grid.center_of(grid.unflat(f.downsampled))[:, :2]
        xy = grid.center_of(grid.unflat(f.cells))[:, :2]
        mean = xy.mean(axis=0)
        assert np.linalg.norm(xy_ds - mean, axis=1).max() <= r + 1e-9
        assert np.linalg.norm(xy - mean, axis=1).max() <= r + cfg.frontier.downsample * grid.resolution
    assert owned_cells(finder).size == 120 * 30


def assert_good_viewpoints(finder, omap, grid, cfg, f):
    assert f.viewpoints, f"cluster {f.id} is dormant"
    covs = [vp.coverage for vp in f.viewpoints]
    assert covs == sorted(covs, reverse=True)
    assert len(covs) <= cfg.frontier.max_viewpoints
    z_lo = grid.origin[2] + (omap.band_lo[2] + 0.5) * grid.resolution
    z_hi = grid.origin[2] + (omap.band_hi[2] + 0.5) * grid.resolution
    half_h = math.radians(cfg.camera.hfov_deg) / 2
    for vp in f.viewpoints:
        assert vp.coverage > cfg.frontier.min_viewpoint_coverage
        assert omap.traversable_flat(grid.flat(grid.index_of(vp.pos))[0])
        assert z_lo - 1e-9 <= vp.pos[2] <= z_hi + 1e-9
        assert abs(wrap_angle(vp.yaw - bearing(vp.pos, f.average))) < half_h
        r = np.linalg.norm(vp.pos[:2] - f.average[:2])
        assert cfg.frontier.viewpoint_ring_min_m - 1e-6 <= r <= cfg.frontier.viewpoint_ring_max_m + 1e-6


def test_viewpoints_are_traversable_in_band_facing_and_ranked():
    grid, omap, finder, cfg = make((8.0, 8.0, 3.0))
    set_box(omap, finder, (0, 0, 0), (49, 79, 29), FREE)  # known half-space x < 5 m
    active = finder.active()
    assert len(active) >= 2
    for f in active:
        assert_good_viewpoints(finder, omap, grid, cfg, f)


def test_floor_level_cluster_gets_viewpoints_clamped_into_band():
    grid, omap, finder, cfg = make((8.0, 8.0, 3.0))
    set_box(omap, finder, (0, 0, 0), (79, 79, 0), OCCUPIED)  # floor
    set_box(omap, finder, (0, 0, 1), (79, 79, 29), FREE)
    set_box(omap, finder, (30, 30, 0), (49, 49, 0), UNKNOWN)  # a floor patch not seen yet
    (f,) = finder.active()
    band_bottom = grid.origin[2] + (omap.band_lo[2] + 0.5) * grid.resolution
    assert f.average[2] < band_bottom
    assert_good_viewpoints(finder, omap, grid, cfg, f)


@pytest.mark.parametrize("through_unknown", [True, False])
def test_dormant_cluster_wakes_up_with_same_id_when_its_surroundings_become_known(through_unknown):
    """A slab of known space with nowhere to stand is dormant; free space appears 0.5 m from it,
    unknown voxels in between. With rays through unknown voxels the slab's cells are seen from
    there and it wakes with its id; with FUEL's rule (unknown voxels stop rays) the gap hides
    them: it stays dormant, its id kept."""
    cfg = Config(frontier=FrontierConfig(coverage_through_unknown=through_unknown))
    grid, omap, finder, cfg = make((10.0, 6.0, 3.0), cfg)
    set_box(omap, finder, (40, 0, 0), (45, 59, 29), FREE)  # a 0.6 m slab: nowhere to stand
    slab = {f.id for f in finder.active()}
    assert slab and all(finder.get(i).dormant for i in slab)
    removed, added = set_box(omap, finder, (0, 0, 0), (34, 59, 29), FREE)  # space at x < 3.5 m
    assert not set(removed) & slab
    woke = [i for i in slab if not finder.get(i).dormant]
    assert bool(woke) == through_unknown
    for i in woke:
        assert_good_viewpoints(finder, omap, grid, cfg, finder.get(i))


def test_coverage_counts_cells_in_frustum_with_unblocked_rays():
    grid = GridSpec.from_bounds((0, 0, 0), (6, 4, 3), 0.1)
    nx, ny, nz = grid.shape
    state = np.full(grid.size, FREE, dtype=np.uint8)
    # a 5 x 5 patch of target cells at x = 4 m, seen from x = 1 m looking along +x
    idx = np.array([(40, j, k) for j in range(18, 23) for k in range(13, 18)], dtype=np.int64)
    pts = grid.center_of(idx)
    cam = np.array([[1.05, 2.05, 1.55]])
    behind = np.array([[5.05, 2.05, 1.55]])  # farther than nothing, facing -x
    args = (grid.origin_array, grid.resolution)

    def cover(st, c, unknown_blocks=False):
        yaw, cov = evaluate_viewpoints((st, nx, ny, nz, *args), c, pts, idx, (0.1, 5.0, 1.0, 0.75, False), -1, 10,
                                       unknown_blocks)
        return float(yaw[0]), int(cov[0])

    yaw, cov = cover(state, cam)
    assert cov == 25 and abs(yaw) < 1e-9
    yaw, cov = cover(state, behind)
    assert cov == 25 and abs(wrap_angle(yaw - math.pi)) < 1e-9
    wall = state.copy()
    wall[box_flat(grid, (25, 0, 0), (25, ny - 1, nz - 1))] = OCCUPIED
    assert cover(wall, cam)[1] == 0
    fog = state.copy()
    fog[box_flat(grid, (25, 0, 0), (25, ny - 1, nz - 1))] = UNKNOWN
    assert cover(fog, cam)[1] == 25  # the old rule: unknown voxels do not block
    assert cover(fog, cam, unknown_blocks=True)[1] == 0  # FUEL's rule: they do
    far = np.array([[0.05, 2.05, 1.55]])  # 3.95 m: in range; limit range to 3.5 m
    assert evaluate_viewpoints((state, nx, ny, nz, *args), far, pts, idx, (0.1, 3.5, 1.0, 0.75, False), -1, 10,
                               True)[1][0] == 0


def test_an_all_round_sensor_counts_cells_at_every_azimuth_within_its_vertical_field():
    """From (3.05, 2.05, 1.55): a 5 x 5 patch 2 m ahead (+x) and a 2 x 5 patch 2 m behind (-x),
    and 3 cells 1 m above the candidate 1 m ahead (elevation 45 deg). The camera's frustum (tan_h 1,
    tan_v 0.75, facing the patches' mean bearing, +x) counts the 25 ahead; a 360-degree sensor with
    the same vertical field counts the 10 behind too (35), with a +-45.1-degree one also the 3 above
    (38); through config, the LiDAR's and the spinning mount's views are all round, the camera's not."""
    from opal_explore.config import make_config, sensor_view

    cfg = Config()
    grid, _, _, _ = make((6.0, 4.0, 3.0), cfg)
    nx, ny, nz = grid.shape
    state = np.full(grid.size, FREE, dtype=np.uint8)
    ahead = [(50, j, k) for j in range(18, 23) for k in range(13, 18)]
    behind = [(10, j, k) for j in range(20, 22) for k in range(13, 18)]
    above = [(40, j, 25) for j in range(19, 22)]
    idx = np.array(ahead + behind + above, dtype=np.int64)
    pts, cand = grid.center_of(idx), np.array([[3.05, 2.05, 1.55]])
    grid_t = (state, nx, ny, nz, grid.origin_array, grid.resolution)

    def cover(cam):
        return int(evaluate_viewpoints(grid_t, cand, pts, idx, cam, -1, 10, True)[1][0])

    assert cover((0.1, 5.0, 1.0, 0.75, False)) == 25
    assert cover((0.1, 5.0, 1.0, 0.75, True)) == 35
    assert cover((0.1, 5.0, 1.0, math.tan(math.radians(45.1)), True)) == 38
    assert cover((0.1, 1.9, 1.0, 0.75, True)) == 0  # the range still holds all round
    lidar = sensor_view(make_config(sets=["sensor.kind=lidar"]))
    assert (lidar.all_round, lidar.vfov_deg, lidar.max_range_m, lidar.kind) == (True, 90.0, 5.0, "lidar")
    spin = sensor_view(make_config(sets=["sensor.kind=spinning"]))
    assert (spin.all_round, spin.vfov_deg, spin.kind) == (True, 73.7, "spinning")
    cam = sensor_view(Config())
    assert (cam.all_round, cam.hfov_deg, cam.vfov_deg, cam.kind) == (False, 90.0, 73.7, "camera")
    old = sensor_view(make_config(sets=["sensor.kind=lidar", "sensor.plan_for_sensor=false"]))
    assert old == cam  # the rule before: the camera's frustum whatever the sensor
    # through the sampler, every ring candidate: the LiDAR's view sees at least what the camera's
    # does from each, and more from some (the cells behind the camera's yaw)
    omap = OccupancyMap(grid, cfg.map)
    omap.set_states(np.arange(grid.size, dtype=np.int64), FREE)
    fcfg = replace(cfg.frontier, max_viewpoints=10_000, min_viewpoint_coverage=-1)
    seen = {}
    for name, view in (("camera", None), ("lidar", lidar)):
        vps = ViewpointSampler(grid, fcfg, cfg.camera, view=view).viewpoints(omap, pts.mean(axis=0), grid.flat(idx))
        seen[name] = {tuple(np.round(v.pos, 3)): v.coverage for v in vps}
    assert set(seen["camera"]) <= set(seen["lidar"]) and len(seen["camera"]) > 10
    assert all(seen["lidar"][q] >= c for q, c in seen["camera"].items())
    assert sum(seen["lidar"].values()) > sum(seen["camera"].values())
    assert max(seen["lidar"].values()) <= len(idx)


def test_unknown_pocket_on_the_line_of_sight_hides_cells_with_the_fuel_rule():
    """A viewpoint at x = 1.05 m looks along +x at a 5 x 5 patch of cells at x = 4.05 m (j 18..22,
    k 13..17). An unknown pocket at i = 38 (x 3.8..3.9 m), j 18..19, every k: there every ray is
    within 0.02 m of its target's own y (t >= 0.92), so the pocket lies on the rays to the 10 cells
    with j 18 or 19 and on no other. Rays through unknown voxels: 25 cells; stopped there: 15."""
    cfg = Config()
    grid, omap, _, _ = make((6.0, 4.0, 3.0), cfg)
    nx, ny, nz = grid.shape
    state = np.full(grid.size, FREE, dtype=np.uint8)
    state[box_flat(grid, (38, 18, 0), (38, 19, nz - 1))] = UNKNOWN
    idx = np.array([(40, j, k) for j in range(18, 23) for k in range(13, 18)], dtype=np.int64)
    pts, cam = grid.center_of(idx), np.array([[1.05, 2.05, 1.55]])
    call = ((state, nx, ny, nz, grid.origin_array, grid.resolution), cam, pts, idx, (0.1, 5.0, 1.0, 0.75, False), -1, 10)
    assert int(evaluate_viewpoints(*call, False)[1][0]) == 25
    assert int(evaluate_viewpoints(*call, True)[1][0]) == 15
    # through the sampler and its setting (the default is FUEL's rule): fewer cells seen, never more
    omap.set_states(np.arange(grid.size, dtype=np.int64), FREE)
    omap.set_states(box_flat(grid, (38, 18, 0), (38, 19, nz - 1)), UNKNOWN)
    assert not Config().frontier.coverage_through_unknown
    seen = {}
    for through in (True, False):  # every candidate, not only the best (which avoid the pocket)
        fcfg = replace(cfg.frontier, max_viewpoints=10_000, coverage_through_unknown=through)
        vps = ViewpointSampler(grid, fcfg, cfg.camera).viewpoints(omap, pts.mean(axis=0), grid.flat(idx))
        seen[through] = {tuple(np.round(v.pos, 3)): v.coverage for v in vps}
    assert seen[True] and max(seen[True].values()) == 25
    common = set(seen[True]) & set(seen[False])
    assert all(seen[False][p] <= seen[True][p] for p in common)
    assert sum(seen[False].values()) < sum(seen[True].values())


def test_pruned_viewpoint_ranking_equals_full_evaluation():
    grid = GridSpec.from_bounds((0, 0, 0), (6, 6, 3), 0.1)
    nx, ny, nz = grid.shape
    rng = np.random.default_rng(5)
    state = np.where(rng.random(grid.size) < 0.003, OCCUPIED, FREE).astype(np.uint8)
    idx = np.stack([rng.integers(5, 55, 150), rng.integers(29, 31, 150), rng.integers(5, 25, 150)], axis=1)
    pts = grid.center_of(idx)
    phi = np.linspace(-math.pi, math.pi, 48, endpoint=False)
    cand = np.stack([3.0 + 2.0 * np.cos(phi), 3.0 + 2.0 * np.sin(phi), np.full(48, 1.5)], axis=1)
    args = ((state, nx, ny, nz, grid.origin_array, grid.resolution), cand, pts, idx, (0.1, 5.0, 1.0, 0.75, False))
    _, full = evaluate_viewpoints(*args, -1, 48, True)
    _, pruned = evaluate_viewpoints(*args, 15, 5, True)
    rank = lambda cov: [c for c in np.argsort(-cov, kind="stable") if cov[c] > 15][:5]  # noqa: E731
    assert rank(full) == rank(pruned) and len(rank(full)) == 5
    assert np.array_equal(full[rank(full)], pruned[rank(pruned)])
    assert np.count_nonzero(pruned < 0) > 0  # some candidates needed no rays


def test_downsample_keeps_one_member_cell_per_block():
    grid = GridSpec.from_bounds((0, 0, 0), (1, 1, 1), 0.1)
    cells = box_flat(grid, (0, 0, 0), (5, 5, 0))  # 6 x 6 x 1 -> 2 x 2 blocks of 3
    ds = downsample_cells(grid, cells, 3)
    assert ds.size == 4 and np.isin(ds, cells).all()
    assert {tuple(v) for v in grid.unflat(ds)} == {(1, 1, 0), (1, 4, 0), (4, 1, 0), (4, 4, 0)}


def test_incremental_frames_match_from_scratch_finder():
    cfg = Config(camera=CameraConfig(width_px=64, height_px=48))
    grid = GridSpec.from_bounds((0, 0, 0), (8.0, 6.0, 3.0), 0.1)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[:, :, 0] = occ[:, :, -1] = True  # floor, ceiling
    occ[0], occ[-1], occ[:, 0], occ[:, -1] = True, True, True, True  # outer walls
    occ[40, :35] = True  # inner wall with a door at y > 3.5 m
    occ[20:23, 20:23, :8] = True  # a box
    scene = Scene("two-rooms", grid, occ)
    from opal_explore.camera import CameraModel
    from opal_explore.sensing.raycast import render_depth

    camera = CameraModel(cfg.camera)
    omap = OccupancyMap(grid, cfg.map)
    finder = FrontierFinder(grid, cfg.frontier, cfg.camera, cfg.map)
    upd = omap.mark_free_sphere((2.0, 3.0, 1.2), cfg.map.start_free_radius_m)
    finder.update(omap, upd.box_lo, upd.box_hi)
    for n in range(24):
        pose = Pose(2.0 + 0.15 * n, 3.0 + 0.5 * math.sin(n / 3), 1.2, n * math.radians(30))
        upd = omap.integrate(camera, pose, render_depth(scene, camera, pose))
        finder.update(omap, upd.box_lo, upd.box_hi)
    truth = np.flatnonzero(brute_frontier(omap.state, grid.shape))
    assert truth.size > 1000
    assert np.array_equal(owned_cells(finder), truth)
    scratch = FrontierFinder(grid, cfg.frontier, cfg.camera, cfg.map)
    scratch.update(omap, (0, 0, 0), np.asarray(grid.shape) - 1)
    assert np.array_equal(owned_cells(scratch), truth)
    for f in finder.active():
        for vp in f.viewpoints:
            assert omap.traversable_flat(grid.flat(grid.index_of(vp.pos))[0])


def test_queries_report_frontier_share_and_owners():
    grid, omap, finder = two_rooms()
    f = finder.active()[0]
    assert finder.frontier_fraction_left(f.cells) == 1.0
    assert finder.overlapping_ids(f.cells) == {f.id}
    assert finder.frontier_fraction_left(np.zeros(0, np.int64)) == 0.0
    set_box(omap, finder, grid.unflat(f.cells).min(axis=0), grid.unflat(f.cells).max(axis=0), OCCUPIED)
    assert finder.frontier_fraction_left(f.cells) == 0.0
    assert not finder.is_frontier_flat(f.cells).any()


def test_update_without_state_change_changes_nothing():
    grid, omap, finder = two_rooms()
    before = {f.id: [vp.coverage for vp in f.viewpoints] for f in finder.all()}
    upd = omap.set_states(box_flat(grid, (20, 20, 5), (30, 30, 20)), FREE)  # already free
    assert finder.update(omap, upd.box_lo, upd.box_hi) == ([], [])
    assert {f.id: [vp.coverage for vp in f.viewpoints] for f in finder.all()} == before


def test_bad_settings_and_boxes_raise_input_errors():
    cfg = Config(frontier=FrontierConfig(viewpoint_ring_min_m=3.0))
    grid = GridSpec.from_bounds((0, 0, 0), (2, 2, 2), 0.1)
    with pytest.raises(OpalInputError, match="viewpoint_ring_min_m"):
        FrontierFinder(grid, cfg.frontier, cfg.camera, cfg.map)
    grid, omap, finder, cfg = make((2.0, 2.0, 2.0))
    with pytest.raises(OpalInputError, match="3 voxel indices"):
        finder.update(omap, (0, 0), (1, 1))
    assert finder.update(omap, None, None) == ([], [])


def test_falcons_finder_prefers_viewpoints_clear_of_obstacles():
    """FALCON's sampleViewpoints: with frontier.clear_of_occupied_m (falcon's finder: 0.5 m) a
    viewpoint with an occupied voxel in the 0.5 m cube round it is kept only when no clear one
    covers enough; the shared finder (0) keeps them ranked by coverage alone."""
    def flown(clear_m: float):
        cfg = Config(frontier=FrontierConfig(clear_of_occupied_m=clear_m))
        grid, omap, finder, cfg = make((8.0, 8.0, 3.0), cfg)
        set_box(omap, finder, (0, 0, 0), (49, 79, 29), FREE)  # known half-space x < 5 m
        for j0 in range(5, 80, 12):  # thin posts 0.5-1.5 m in front of the face
            set_box(omap, finder, (38, j0, 0), (38, j0, 29), OCCUPIED)
        vps = [vp for f in finder.active() for vp in f.viewpoints]
        return finder, omap, grid, vps

    finder0, omap0, grid0, shared = flown(0.0)
    finder1, omap1, grid1, clear = flown(0.5)
    assert shared and clear
    probe = ViewpointSampler(grid1, FrontierConfig(clear_of_occupied_m=0.5), Config().camera)
    near_shared = probe.near_occupied(omap0, np.array([vp.pos for vp in shared]))
    near_clear = probe.near_occupied(omap1, np.array([vp.pos for vp in clear]))
    assert near_shared.any()  # the shared rule stands next to the posts
    assert not near_clear.any()  # FALCON's does not, while clear ones cover enough
    assert all(f.viewpoints for f in finder1.active() if not f.dormant)


def test_unknown_in_view_counts_unknown_voxels_up_to_the_first_obstacle():
    """FALCON's second viewpoint test: a ray counts the unknown voxels it passes (a voxel on two
    rays twice), stops at an occupied voxel and at the map's edge; the yaw turns the fan."""
    state = np.zeros(1000, dtype=np.uint8)  # 1 m cube of unknown voxels, 0.1 m
    grid = (state, 10, 10, 10, np.zeros(3), 0.1)
    start = np.array([[0.05, 0.55, 0.55]])
    ahead = np.array([[0.5, 0.0, 0.0]])
    assert unknown_in_view(grid, start, np.zeros(1), ahead).tolist() == [5]  # voxels x = 1..5
    assert unknown_in_view(grid, start, np.zeros(1), np.vstack([ahead, ahead])).tolist() == [10]
    assert unknown_in_view(grid, start, np.array([math.pi / 2]), ahead).tolist() == [4]  # y = 6..9, then the edge
    blocked = state.copy()
    blocked[(3 * 10 + 5) * 10 + 5] = OCCUPIED
    assert unknown_in_view((blocked, 10, 10, 10, np.zeros(3), 0.1), start, np.zeros(1), ahead).tolist() == [2]
    free = np.full(1000, FREE, dtype=np.uint8)
    assert unknown_in_view((free, 10, 10, 10, np.zeros(3), 0.1), start, np.zeros(1), ahead).tolist() == [0]


def test_falcons_finder_keeps_viewpoints_that_look_into_more_unknown_space_than_the_mean():
    """FALCON's z-score cut (sampleViewpoints, viewpoint_z_score_cutoff 0): of a cluster's
    candidates that cover enough frontier cells, only those whose camera looks into more unknown
    voxels than their mean are kept. A known shelf behind part of the frontier hides the unknown
    space there: the cut drops the candidates facing it, the shared finder keeps some."""
    def flown(cut: bool):
        cfg = Config(frontier=FrontierConfig(unknown_view_cut=cut))
        grid, omap, finder, cfg = make((8.0, 8.0, 3.0), cfg)
        set_box(omap, finder, (0, 0, 0), (49, 79, 29), FREE)  # known half-space x < 5 m
        set_box(omap, finder, (52, 0, 0), (52, 39, 29), OCCUPIED)  # a known shelf at x = 5.2 m, y < 4 m
        return grid, omap, finder

    grid, omap, shared = flown(False)
    _, omap_cut, cut = flown(True)
    probe = ViewpointSampler(grid, FrontierConfig(), Config().camera)

    def unknown_seen(pos, yaws):
        return unknown_in_view((omap_cut.state, *grid.shape, grid.origin_array, grid.resolution),
                               np.ascontiguousarray(pos), np.asarray(yaws, dtype=float), probe.view_fan)

    dropped = 0
    for f in cut.active():
        # every candidate of the cluster that covers enough, counted exactly
        cand = probe.candidates(omap_cut, f.average)
        t_idx = grid.unflat(f.downsampled)
        yaws, cover = evaluate_viewpoints(
            (omap_cut.state, *grid.shape, grid.origin_array, grid.resolution), np.ascontiguousarray(cand),
            grid.center_of(t_idx), t_idx, (probe.camera.min_range_m, probe.camera.max_range_m, probe.tan_h,
                                           probe.tan_v, probe.view.all_round), 15, len(cand), True)
        ok = cover > 15
        seen = unknown_seen(cand[ok], yaws[ok])
        kept = unknown_seen(np.array([vp.pos for vp in f.viewpoints]), [vp.yaw for vp in f.viewpoints])
        assert len(kept) and (kept > seen.mean()).all()
        dropped += int((seen <= seen.mean()).sum())
    assert dropped > 0
    plain = [vp for f in shared.active() for vp in f.viewpoints]
    n_plain = unknown_seen(np.array([vp.pos for vp in plain]), [vp.yaw for vp in plain])
    n_cut = unknown_seen(np.array([vp.pos for f in cut.active() for vp in f.viewpoints]),
                         [vp.yaw for f in cut.active() for vp in f.viewpoints])
    assert n_plain.min() < n_cut.min()  # the shared finder keeps viewpoints that see less unknown space
    assert probe.view_fan.shape == (49, 3)  # FALCON's 7 x 7 far-plane points
