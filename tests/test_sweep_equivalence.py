"""The column sweeps against the plain per-ray walks, frame by frame.

The renderer (:func:`sweep_rays`), the map integration (:func:`kernels.integrate_frame`) and
the two fused (:func:`render_into_map`, the simulator's sensor) sweep image columns instead of
walking rays; all claim the plain walk's result exactly (:func:`cast_rays`,
:func:`kernels.integrate_frame_plain`). These tests compare them on many seeded poses — random ones, poses on voxel faces, edges and corners, along the axes, near
walls and on or beyond the box boundary — in a random voxel world, in complex_office and in
built-in scenes; grids higher than 64 voxels (no bit masks, :func:`ray_bits`) too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from opal_explore.camera import CameraModel
from opal_explore.config import CameraConfig, MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping import OccupancyMap, kernels
from opal_explore.raywalk import HIT_INSET_VOX, HIT_RANGE_MARGIN_VOX, sweep_work
from opal_explore.sensing import render_depth, render_hits
from opal_explore.sensing.raycast import BITS_MAX_NZ, cast_pose, ray_bits
from opal_explore.sim.sensor import render_into_map
from opal_explore.world import load_scene
from opal_explore.world.scene import Scene
from shared_scenes import scene_yaml

RES = 0.1
CAM = CameraModel(CameraConfig())


def random_world(seed: int, top_m: float = 3.0) -> Scene:
    """Floor, ceiling, slabs, pillars and boxes on a grid of 0.1 m voxels up to ``top_m``, as
    the other tests build scenes."""
    rng = np.random.default_rng(seed)
    grid = GridSpec.from_bounds([-1.0, 0.5, 0.0], [7.0, 8.5, top_m], RES)
    n = np.asarray(grid.shape)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[:, :, 0] = True
    occ[:, :, -1] = rng.random() < 0.5
    for _ in range(6):  # wall slabs, one voxel or a few thick
        a = int(rng.integers(0, 2))
        at = int(rng.integers(0, n[a]))
        th = int(rng.integers(1, 4))
        lo = int(rng.integers(0, n[1 - a] // 2))
        hi = lo + int(rng.integers(n[1 - a] // 4, n[1 - a]))
        sl = [slice(None)] * 3
        sl[a] = slice(at, at + th)
        sl[1 - a] = slice(lo, hi)
        sl[2] = slice(0, int(rng.integers(n[2] // 2, n[2] + 1)))
        occ[tuple(sl)] = True
    for _ in range(12):  # pillars
        i, j = rng.integers(0, n[:2] - 2)
        w = rng.integers(1, 3, size=2)
        occ[i:i + w[0], j:j + w[1], :] = True
    for _ in range(30):  # boxes
        lo = rng.integers(0, n - 3)
        hi = lo + rng.integers(1, 10, size=3)
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    return Scene("random", grid, occ)


def on_face(grid: GridSpec, axis: int, i: int) -> float:
    """A world coordinate whose grid coordinate is exactly ``i`` (a voxel face)."""
    o, res = float(grid.origin_array[axis]), grid.resolution
    x = o + i * res
    for _ in range(8):
        g = (x - o) / res
        if g == i:
            return x
        x = np.nextafter(x, math.inf if g < i else -math.inf)
    return o + i * res  # within an ulp of the face: a near-face case all the same


def random_poses(scene: Scene, n: int, seed: int) -> list[Pose]:
    """``n`` seeded poses: a quarter uniform, the rest on voxel faces/edges/corners, next to
    occupied voxels, along the axes, and on, near or beyond the box boundary."""
    rng = np.random.default_rng(seed)
    grid = scene.grid
    lo, hi = grid.origin_array, np.asarray(grid.upper, dtype=float)
    shape = np.asarray(grid.shape)
    occ = scene.occupied
    near_wall = np.argwhere(ndimage.binary_dilation(occ) & ~occ)
    axis_yaws = (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi, 0.25 * math.pi, -0.75 * math.pi)
    poses = []
    for p in range(n):
        kind = p % 4
        yaw = float(rng.uniform(-math.pi, math.pi))
        if rng.random() < 0.25:
            yaw = float(rng.choice(axis_yaws))
        if kind == 0:  # anywhere in the box
            xyz = rng.uniform(lo, hi)
        elif kind == 1:  # in a free voxel next to a surface, at its centre, a face, an edge, a corner
            ijk = near_wall[rng.integers(len(near_wall))]
            xyz = grid.origin_array + (ijk + rng.uniform(0.0, 1.0, 3)) * RES
            for a in range(3):
                if rng.random() < 0.5:
                    xyz[a] = on_face(grid, a, int(ijk[a]) + int(rng.integers(0, 2)))
                elif rng.random() < 0.3:
                    xyz[a] = grid.origin_array[a] + (ijk[a] + 0.5) * RES
        elif kind == 2:  # on voxel faces and edges anywhere
            ijk = rng.integers(1, shape)
            xyz = rng.uniform(lo, hi)
            for a in rng.choice(3, size=int(rng.integers(1, 4)), replace=False):
                xyz[a] = on_face(grid, int(a), int(ijk[a]))
        else:  # at the box boundary: just inside, on it, or just outside
            xyz = rng.uniform(lo + 0.3, hi - 0.3)
            a = int(rng.integers(0, 3))
            side = hi[a] if rng.random() < 0.5 else lo[a]
            inward = -1.0 if side == hi[a] else 1.0
            xyz[a] = side + inward * float(rng.choice([1e-9, 0.01, 0.05, 0.0, -0.02]))
        poses.append(Pose(float(xyz[0]), float(xyz[1]), float(xyz[2]), yaw))
    return poses


def depth_of(s_hit: np.ndarray, camera: CameraModel) -> np.ndarray:
    """z-depth (H, W) float32 of ray parameters, as :func:`render_depth` computes it."""
    d = s_hit * (RES / camera.ray_norms)
    return d.astype(np.float32).reshape(camera.height_px, camera.width_px)


def assert_render_matches_plain_walk(scene: Scene, poses: list[Pose]) -> None:
    swept = []
    for n, pose in enumerate(poses):
        s_sw, f_sw, face_sw, _, _ = cast_pose(scene, pose, CAM.unit_dirs, CAM.min_range_m,
                                          CAM.max_range_m, CAM)
        s_pl, f_pl, face_pl, _, _ = cast_pose(scene, pose, CAM.unit_dirs, CAM.min_range_m,
                                          CAM.max_range_m)
        assert np.array_equal(f_sw, f_pl), f"pose {n} {pose}: hit voxels differ"
        assert np.array_equal(face_sw, face_pl), f"pose {n} {pose}: hit faces differ"
        depth = render_depth(scene, CAM, pose)
        bad = np.flatnonzero(depth.reshape(-1) != depth_of(s_pl, CAM).reshape(-1))
        assert len(bad) == 0, (f"pose {n} {pose}: {len(bad)} depths differ, e.g. ray {bad[:3]} "
                               f"s {s_sw[bad[:3]]} vs {s_pl[bad[:3]]}")
        assert np.array_equal(render_hits(scene, CAM, pose).reshape(-1), f_pl)
        swept.append(1.0 - sweep_work(CAM, scene.grid.shape).fallback.mean())
    assert np.mean(swept) > 0.8  # the sweeps, not their fallback walks, made these frames


class PlainMap:
    """A second map integrated by :func:`kernels.integrate_frame_plain` with the same inputs."""

    def __init__(self, grid: GridSpec, cfg: MapConfig):
        self.m = OccupancyMap(grid, cfg)
        self.stamp = np.zeros(grid.size, dtype=np.int64)
        self.base = 0
        self.touched = np.empty(grid.size, dtype=np.int64)
        self.newly = np.empty(grid.size, dtype=np.int64)

    def integrate(self, camera: CameraModel, pose: Pose, depth: np.ndarray):
        m = self.m
        self.base += 2
        res = m.grid.resolution
        s_max = camera.max_range_m / res
        g = (np.array([pose.x, pose.y, pose.z]) - m.grid.origin_array) / res
        box = m._empty_box()
        d = np.ascontiguousarray(np.asarray(depth).reshape(-1), dtype=np.float32)
        _, n_new = kernels.integrate_frame_plain(
            (g[0], g[1], g[2]), (math.cos(pose.yaw), math.sin(pose.yaw)), camera.unit_dirs, d,
            (camera.ray_norms, 1.0 / res, s_max, s_max + HIT_INSET_VOX + HIT_RANGE_MARGIN_VOX), self.stamp,
            self.base, self.touched, m.arrays(box, self.newly), m.model)
        m.n_known += int(n_new)
        return m._update(box, self.newly[:n_new].copy())


def garble(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Some pixels without return (0, NaN, negative) or beyond the range, as a sensor gives."""
    d = depth.copy().reshape(-1)
    pick = rng.random(d.size)
    d[pick < 0.02] = 0.0
    d[(pick >= 0.02) & (pick < 0.03)] = np.nan
    d[(pick >= 0.03) & (pick < 0.035)] = -1.0
    d[(pick >= 0.035) & (pick < 0.04)] = 7.5
    return d.reshape(depth.shape)


def stretch(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Depths moved off the rendered ones: most within a few hundredths of a voxel (so that
    they end near or across the hit voxel's faces), some by up to 10 %."""
    d = depth.copy().reshape(-1)
    pick = rng.random(d.size)
    small = 1.0 + rng.uniform(-3e-3, 3e-3, d.size)
    large = 1.0 + rng.uniform(-0.1, 0.1, d.size)
    d = np.where(pick < 0.7, d * small, np.where(pick < 0.9, d * large, d)).astype(np.float32)
    return d.reshape(depth.shape)


def assert_same_maps(fast: OccupancyMap, u_fast, plain: PlainMap, u_plain, where: str) -> None:
    assert np.array_equal(fast.state, plain.m.state), f"{where}: state differs"
    assert np.array_equal(fast.logodds, plain.m.logodds), f"{where}: logodds differ"
    assert np.array_equal(fast.blocked, plain.m.blocked), f"{where}: blocked differs"
    assert u_fast.n_known == u_plain.n_known == fast.n_known, where
    assert len(u_fast.newly_known) == len(set(u_fast.newly_known.tolist())), where
    assert set(u_fast.newly_known.tolist()) == set(u_plain.newly_known.tolist()), where
    if u_plain.box_lo is None:
        assert u_fast.box_lo is None, where
    else:
        assert np.array_equal(u_fast.box_lo, u_plain.box_lo), where
        assert np.array_equal(u_fast.box_hi, u_plain.box_hi), where


def assert_fused_matches_plain_walk(scene: Scene, poses: list[Pose]) -> int:
    """:func:`render_into_map` against :func:`render_depth` and the plain integration, frame by
    frame; returns how many rays the fused sweep left to the map's own walk (``ifb``)."""
    cfg = MapConfig()
    fused = OccupancyMap(scene.grid, cfg)
    plain = PlainMap(scene.grid, cfg)
    for m in (fused, plain.m):
        m.mark_free_sphere(poses[0].xyz, 0.3)
    n_ifb = 0
    for n, pose in enumerate(poses):
        depth = render_depth(scene, CAM, pose)
        d_fused, u_fused = render_into_map(scene, CAM, pose, fused)
        n_ifb += int(sweep_work(CAM, scene.grid.shape).ifb.sum())
        where = f"frame {n} {pose}"
        assert d_fused.dtype == np.float32 and np.array_equal(d_fused, depth), f"{where}: depth"
        assert_same_maps(fused, u_fused, plain, plain.integrate(CAM, pose, depth), where)
    return n_ifb


def assert_integration_matches_plain_walk(scene: Scene, poses: list[Pose], seed: int,
                                          perturb=garble, every: int = 5) -> None:
    rng = np.random.default_rng(seed)
    cfg = MapConfig()
    fast = OccupancyMap(scene.grid, cfg)
    plain = PlainMap(scene.grid, cfg)
    for m in (fast, plain.m):
        m.mark_free_sphere(poses[0].xyz, 0.3)
    for n, pose in enumerate(poses):
        depth = render_depth(scene, CAM, pose)
        if n % every == every - 1:
            depth = perturb(depth, rng)
        u_fast = fast.integrate(CAM, pose, depth)
        assert_same_maps(fast, u_fast, plain, plain.integrate(CAM, pose, depth),
                         f"frame {n} {pose}")


@pytest.fixture(scope="module")
def office() -> Scene:
    return load_scene(scene_yaml("complex_office"))


def turn_poses(xyz, n: int) -> list[Pose]:
    return [Pose(*xyz, yaw) for yaw in np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)]


def test_sweep_render_equals_the_plain_walk_in_a_random_voxel_world():
    for seed in (11, 12, 13):
        scene = random_world(seed)
        assert_render_matches_plain_walk(scene, random_poses(scene, 40, seed))


def test_sweep_render_equals_the_plain_walk_in_complex_office(office):
    poses = random_poses(office, 64, 5) + turn_poses(office.starts[0], 16)
    assert_render_matches_plain_walk(office, poses)


def test_sweep_integration_equals_the_plain_walk_in_a_random_voxel_world():
    for seed in (21, 22):
        scene = random_world(seed)
        poses = random_poses(scene, 40, seed)
        poses += [Pose(p.x, p.y, p.z, p.yaw + 0.3) for p in poses[:10]]  # space seen before
        assert_integration_matches_plain_walk(scene, poses, seed)


def test_sweep_integration_equals_the_plain_walk_in_complex_office(office):
    start = office.starts[0]
    poses = turn_poses(start, 16) + turn_poses(start, 8) + random_poses(office, 48, 9)
    assert_integration_matches_plain_walk(office, poses, 9)


def test_sweep_integration_of_depths_off_the_rendered_ones_equals_the_plain_walk():
    """The integration reuses the renderer's stops and hit voxels of the same pose only where
    a depth certainly ends in them."""
    scene = random_world(23)
    poses = random_poses(scene, 30, 23)
    assert_integration_matches_plain_walk(scene, poses, 23, perturb=stretch, every=1)


def test_sweep_integration_of_depths_off_the_rendered_ones_equals_the_plain_walk_in_complex_office(office):
    poses = turn_poses(office.starts[0], 10)
    assert_integration_matches_plain_walk(office, poses, 24,
                                          perturb=lambda d, rng: stretch(garble(d, rng), rng),
                                          every=2)


def test_fused_render_and_integration_equal_the_plain_walk_in_a_random_voxel_world():
    n_ifb = 0
    for seed in (31, 32):
        scene = random_world(seed)
        poses = random_poses(scene, 40, seed)
        poses += [Pose(p.x, p.y, p.z, p.yaw + 0.3) for p in poses[:10]]  # space seen before
        n_ifb += assert_fused_matches_plain_walk(scene, poses)
    assert n_ifb > 0  # the rays the fused sweep cannot decide were among them


def test_fused_render_and_integration_equal_the_plain_walk_in_complex_office(office):
    start = office.starts[0]
    poses = turn_poses(start, 16) + turn_poses(start, 8) + random_poses(office, 48, 19)
    assert_fused_matches_plain_walk(office, poses)


def test_fused_sensor_refuses_a_map_on_another_grid():
    scene = random_world(31)
    pose = Pose(3.0, 4.0, 1.0, 0.0)
    taller = GridSpec.from_bounds([-1.0, 0.5, 0.0], [7.0, 8.5, 3.1], RES)
    shifted = GridSpec.from_bounds([-0.95, 0.5, 0.0], [7.05, 8.5, 3.0], RES)
    for grid in (taller, shifted):
        omap = OccupancyMap(grid, MapConfig())
        with pytest.raises(OpalInputError, match="not the scene's"):
            render_into_map(scene, CAM, pose, omap)
        assert omap.n_known == 0 and not omap.state.any()


def test_finishing_a_fused_frame_after_another_sweep_is_refused():
    scene = random_world(33)
    a, b = Pose(3.0, 4.0, 1.0, 0.0), Pose(3.0, 4.0, 1.0, 1.0)
    omap = OccupancyMap(scene.grid, MapConfig())
    depth, _ = render_into_map(scene, CAM, a, omap)
    render_depth(scene, CAM, b)  # the camera's sweep state is now b's
    with pytest.raises(RuntimeError, match="another pose"):
        omap.finish_swept(CAM, a, depth, 0)


def test_ray_bits_hold_the_occupied_voxels_of_each_grid_column():
    scene = random_world(15)
    nx, ny, nz = scene.grid.shape
    bits = ray_bits(scene)
    got = ((bits[:, None] >> np.arange(nz, dtype=np.uint64)) & np.uint64(1)).astype(bool)
    assert np.array_equal(got.reshape(nx, ny, nz), scene.occupied)
    tall = random_world(15, top_m=6.6)
    assert tall.grid.shape[2] > BITS_MAX_NZ and ray_bits(tall).size == 0


def test_sweeps_that_scan_the_ray_code_equal_the_plain_walk():
    """Without bit masks (grids higher than BITS_MAX_NZ voxels, or a low grid whose masks are
    taken away) the sweeps find a span's occupied voxels by scanning the ray code."""
    tall = random_world(16, top_m=6.6)
    poses = random_poses(tall, 30, 16)
    assert_render_matches_plain_walk(tall, poses)
    assert_fused_matches_plain_walk(tall, poses)
    low = random_world(17)
    low.cache["sensing.ray_bits"] = (low.occupied, np.zeros(0, dtype=np.uint64))
    poses = random_poses(low, 30, 17)
    assert_render_matches_plain_walk(low, poses)
    assert_fused_matches_plain_walk(low, poses)


@pytest.mark.parametrize("name", ["office-small", "two-storey", "leaky-tunnel"])
def test_fused_render_and_integration_equal_the_plain_walk_in_built_in_scenes(name):
    """Depth frames and maps the same as the plain walks' in the built-in scenes (two-storey is
    60 voxels high: the bit masks' widest use), at the scene's starts and at random poses."""
    scene = load_scene(name)
    poses = turn_poses(scene.starts[0], 12) + random_poses(scene, 24, 41)
    assert_render_matches_plain_walk(scene, poses)
    assert_fused_matches_plain_walk(scene, poses)
