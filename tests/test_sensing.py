"""Camera model and depth/RGB rendering by voxel raycasting."""

import math

import numpy as np
import pytest

from opal_explore.camera import CameraModel
from opal_explore.config import CameraConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.sensing import render_depth, render_hits, render_rgb
from opal_explore.sensing.raycast import CODE_OCCUPIED, cast_pose, cast_rays, ray_code
from opal_explore.world.scene import Scene

RES = 0.1


def shell_scene(size_m=(4.0, 3.0, 2.5), colors=False) -> Scene:
    """A closed box room: the outermost voxel layer of the grid is occupied."""
    grid = GridSpec.from_bounds([0, 0, 0], size_m, RES)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[[0, -1]] = True
    occ[:, [0, -1]] = True
    occ[:, :, [0, -1]] = True
    rgb = None
    if colors:
        rgb = np.zeros(grid.shape + (3,), dtype=np.uint8)
        rgb[-1] = (250, 20, 20)  # the +x wall is red
    return Scene("shell", grid, occ, colors=rgb)


def thin_wall_scene(normal, point, size_m=(6.0, 6.0, 3.0)):
    """A plane rasterised one voxel thick (every voxel it passes through), as meshes are."""
    grid = GridSpec.from_bounds([0, 0, 0], size_m, RES)
    n = np.asarray(normal, dtype=float)
    n /= np.linalg.norm(n)
    k = float(n @ np.asarray(point, dtype=float))
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in grid.shape], indexing="ij"), -1).reshape(-1, 3)
    signed = grid.center_of(idx) @ n - k
    occ = (np.abs(signed) <= 0.5 * RES * np.abs(n).sum() + 1e-12).reshape(grid.shape)
    return Scene("wall", grid, occ), n, k


def test_ray_dirs_follow_the_pinhole_contract():
    cfg = CameraConfig(width_px=4, height_px=2, hfov_deg=90.0, vfov_deg=60.0)
    cam = CameraModel(cfg)
    tu, tv = 1.0, math.tan(math.radians(30.0))
    # pixel (r=0, c=0): u = tan(hfov/2)(1/W - 1), v = tan(vfov/2)(1/H - 1); ray [1, -u, -v]
    assert np.allclose(cam.ray_dirs[0], [1.0, tu * 0.75, tv * 0.5])
    # pixel (r=1, c=3), the last one: bottom right
    assert np.allclose(cam.ray_dirs[-1], [1.0, -tu * 0.75, -tv * 0.5])
    assert np.allclose(np.linalg.norm(cam.unit_dirs, axis=1), 1.0)
    # yaw 90 deg turns body forward (+x) into world +y and body left (+y) into world -x
    w = cam.world_rays(math.pi / 2)
    assert np.allclose(w[0], [-tu * 0.75, 1.0, tv * 0.5])
    assert np.allclose(cam.pixel_bearings(), np.arctan([0.75, 0.25, -0.25, -0.75]))


def test_depth_matches_the_analytic_distance_to_the_room_planes():
    scene = shell_scene()
    cam = CameraModel(CameraConfig())
    lo = np.array([RES, RES, RES])  # inner faces of the shell
    hi = np.asarray(scene.grid.upper) - RES
    for pose in (Pose(1.23, 1.41, 1.07, 0.0), Pose(2.61, 1.72, 1.55, 2.2), Pose(0.8, 2.2, 0.6, -0.9)):
        depth = render_depth(scene, cam, pose).reshape(-1)
        w = cam.world_rays(pose.yaw)
        p = pose.xyz
        with np.errstate(divide="ignore"):
            t_lo = (lo - p) / w
            t_hi = (hi - p) / w
        t = np.where(w > 0, t_hi, t_lo)  # z-depth to the inner face ahead on each axis
        expected = t.min(axis=1)
        assert depth.dtype == np.float32
        assert np.all(depth > 0)
        err_m = np.abs(depth - expected) * cam.ray_norms
        assert err_m.max() < 0.1 * RES  # face-aligned planes: exact up to the hit inset


def test_rays_do_not_leak_through_a_one_voxel_oblique_wall():
    cam = CameraModel(CameraConfig())
    for normal in ((1.0, 0.35, 0.0), (1.0, -0.9, 0.25), (0.6, 1.0, -0.4)):
        scene, n, k = thin_wall_scene(normal, (3.2, 3.0, 1.5))
        for yaw in (0.0, 0.5, 1.0):
            pose = Pose(1.0, 3.0, 1.5, yaw)
            depth = render_depth(scene, cam, pose).reshape(-1)
            hits = render_hits(scene, cam, pose).reshape(-1)
            u = cam.unit_dirs @ np.array([[math.cos(yaw), math.sin(yaw), 0],
                                          [-math.sin(yaw), math.cos(yaw), 0], [0, 0, 1.0]])
            with np.errstate(divide="ignore"):
                t_cross = (k - n @ pose.xyz) / (u @ n)  # Euclidean distance to the plane
            x = pose.xyz + u * t_cross[:, None]
            margin = 2 * RES
            crosses = ((t_cross > 0) & (t_cross < cam.max_range_m - margin)
                       & np.all((x > margin) & (x < scene.grid.upper - margin), axis=1))
            assert crosses.sum() > 1000
            length = depth * cam.ray_norms
            assert np.all(depth[crosses] > 0)
            assert np.all(scene.occupied.reshape(-1)[hits[crosses]])
            assert np.all(length[crosses] <= t_cross[crosses] + 0.02 * RES)  # hit before the plane
            hit_pts = pose.xyz + u[crosses] * length[crosses, None]
            assert np.abs(hit_pts @ n - k).max() <= math.sqrt(3) * RES


def test_no_return_beyond_max_range_outside_the_box_or_nearer_than_min_range():
    cam = CameraModel(CameraConfig(width_px=16, height_px=12))
    grid = GridSpec.from_bounds([0, 0, 0], [12.0, 8.0, 6.0], RES)
    occ = np.zeros(grid.shape, dtype=bool)
    scene = Scene("open", grid, occ)
    pose = Pose(1.05, 4.0, 3.0, 0.0)
    assert np.all(render_depth(scene, cam, pose) == 0)  # nothing: rays leave the box
    occ[90, :, :] = True  # wall face at x = 9.0: 7.95 m ahead, beyond 5 m
    scene = Scene("far", grid, occ.copy())
    assert np.all(render_depth(scene, cam, pose) == 0)
    occ[:] = False
    occ[55, :, :] = True  # face at 5.5: the central rays reach it at 4.45 m, the corner rays beyond 5 m
    scene = Scene("mid", grid, occ.copy())
    depth = render_depth(scene, cam, pose).reshape(-1)
    euclid = 4.45 * cam.ray_norms
    assert np.all(depth[euclid < 4.95] > 0) and np.all(depth[euclid > 5.05] == 0)
    occ[:] = False
    occ[11, :, :] = True  # face at 1.1: 0.05 m ahead, nearer than min range
    scene = Scene("near", grid, occ)
    assert np.all(render_depth(scene, cam, pose).reshape(-1)[cam.ray_norms < 1.9] == 0)


def test_render_hits_name_occupied_voxels_where_depth_has_a_return():
    scene = shell_scene()
    cam = CameraModel(CameraConfig())
    pose = Pose(2.0, 1.5, 1.2, 0.7)
    depth = render_depth(scene, cam, pose)
    hits = render_hits(scene, cam, pose)
    assert hits.shape == depth.shape and hits.dtype == np.int64
    assert np.all((hits >= 0) == (depth > 0))
    assert np.all(scene.occupied.reshape(-1)[hits[hits >= 0]])
    # the hit voxel holds the depth point
    pts = cam.points(pose, depth)
    assert np.array_equal(scene.grid.flat(scene.grid.index_of(pts)), hits[hits >= 0])


def test_walk_jumps_over_free_space_do_not_change_any_hit():
    rng = np.random.default_rng(3)
    grid = GridSpec.from_bounds([0, 0, 0], [8.0, 8.0, 3.0], RES)
    occ = np.zeros(grid.shape, dtype=bool)
    for _ in range(40):
        lo = rng.integers(0, np.asarray(grid.shape) - 4)
        hi = lo + rng.integers(1, 12, size=3)
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    scene = Scene("boxes", grid, occ)
    code = ray_code(scene)
    assert code.max() >= 8  # there is free space worth jumping over
    no_jump = np.where(occ.reshape(-1), CODE_OCCUPIED, 0).astype(np.uint8)
    cam = CameraModel(CameraConfig())
    nx, ny, nz = grid.shape
    poses = [Pose(*rng.uniform([0.5, 0.5, 0.5], [7.5, 7.5, 2.5]), rng.uniform(-np.pi, np.pi))
             for _ in range(6)]
    # on a voxel corner (grid coordinates exact integers), looking along an axis: rays pass
    # through voxel edges, where a jump that re-started the walk would round to the other voxel
    poses += [Pose(4.0, 4.0, 1.0, yaw) for yaw in (0.0, 0.5 * np.pi, 0.25 * np.pi, 2.0)]
    for pose in poses:
        s_ref, f_ref, face_ref, _, _ = cast_pose(scene, pose, cam.unit_dirs, 0.1, 5.0)
        s = np.empty_like(s_ref)
        f = np.empty_like(f_ref)
        face = np.empty_like(face_ref)
        g = (pose.xyz - grid.origin_array) / RES
        cast_rays(no_jump, (nx, ny, nz), (g[0], g[1], g[2]), (math.cos(pose.yaw), math.sin(pose.yaw)),
                  cam.unit_dirs, (1.0, 50.0), (s, f, face))
        assert np.array_equal(f, f_ref) and np.array_equal(face, face_ref)
        assert np.array_equal(s, s_ref)  # the very same walk, to the last bit


def test_camera_outside_the_box_sees_its_boundary_walls():
    scene = shell_scene()
    cam = CameraModel(CameraConfig(width_px=8, height_px=6))
    depth = render_depth(scene, cam, Pose(-1.0, 1.5, 1.25, 0.0))
    assert np.all(depth >= 1.0) and np.all(depth < 1.0 + 0.011 * RES)  # the x = 0 wall's face


def test_render_rgb_uses_voxel_colours_and_a_dark_background():
    cfg = CameraConfig(rgb_width_px=32, rgb_height_px=24)
    cam = CameraModel(cfg)
    scene = shell_scene(colors=True)
    img = render_rgb(scene, cam, Pose(1.0, 1.5, 1.25, 0.0))
    assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    centre = img[12, 16]
    assert centre[0] > 180 and centre[1] < 40  # the red +x wall, 3 m ahead (beyond no range limit)
    grey = render_rgb(Scene("grey", scene.grid, scene.occupied), cam, Pose(1.0, 1.5, 1.25, 0.0))
    assert np.all(grey[..., 0] == grey[..., 1]) and grey.min() > 80
    open_scene = Scene("void", scene.grid, np.zeros(scene.grid.shape, dtype=bool))
    assert np.all(render_rgb(open_scene, cam, Pose(1.0, 1.5, 1.25, 0.0)) == (24, 24, 32))


def test_camera_rejects_bad_settings():
    with pytest.raises(OpalInputError, match="width_px"):
        CameraModel(CameraConfig(width_px=0))
    with pytest.raises(OpalInputError, match="hfov_deg"):
        CameraModel(CameraConfig(hfov_deg=180.0))
    with pytest.raises(OpalInputError, match="min_range_m"):
        CameraModel(CameraConfig(min_range_m=6.0))


def test_project_inverts_the_depth_points():
    scene = shell_scene()
    cam = CameraModel(CameraConfig())
    pose = Pose(2.0, 1.5, 1.2, -0.6)
    depth = render_depth(scene, cam, pose)
    pts = cam.points(pose, depth)
    row, col, z, inside = cam.project(pose, pts)
    rr, cc = np.nonzero(depth > 0)
    assert np.allclose(row, rr + 0.5) and np.allclose(col, cc + 0.5)
    assert np.allclose(z, depth[depth > 0]) and np.all(inside)
    _, _, _, behind = cam.project(pose, pose.xyz - [[math.cos(pose.yaw), math.sin(pose.yaw), 0.0]])
    assert not behind[0]
