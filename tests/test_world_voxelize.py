"""Mesh voxelisation: exact triangle/box overlap, thin walls, thin table tops, box boundary."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage

from opal_explore.grid import GridSpec
from opal_explore.world.voxelize import tri_box_overlap, voxelize_triangles

SIX = ndimage.generate_binary_structure(3, 1)


def _plane_rect(center, normal, half: float = 10.0) -> np.ndarray:
    """Two triangles (2, 3, 3) spanning a square of side 2*half in the plane."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    c = np.asarray(center, float)
    p = [c + half * (su * u + sv * v) for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]])


def test_slanted_thin_wall_is_exact_and_six_separating():
    grid = GridSpec.from_bounds([0, 0, 0], [3.0, 3.0, 2.0], 0.1)
    normal = np.array([0.8, 0.5, 0.33])
    center = np.array([1.52, 1.47, 1.01])
    occ, colors = voxelize_triangles(_plane_rect(center, normal), grid)
    assert colors is None
    idx = np.indices(grid.shape).reshape(3, -1).T
    c = grid.center_of(idx)
    n = normal / np.linalg.norm(normal)
    signed = (c - center) @ n
    # exact: a voxel is occupied iff the (infinite, here) plane meets its cube
    reach = 0.05 * np.abs(n).sum()
    np.testing.assert_array_equal(occ.ravel(), np.abs(signed) <= reach + 1e-9)
    # no 6-connected free path from one side to the other
    labels, _ = ndimage.label(~occ, structure=SIX)
    lab = labels.ravel()
    side_a = set(np.unique(lab[(signed > 0) & (lab > 0)]))
    side_b = set(np.unique(lab[(signed < 0) & (lab > 0)]))
    assert side_a and side_b and not (side_a & side_b)


def test_rays_do_not_leak_through_a_thin_slanted_wall():
    grid = GridSpec.from_bounds([0, 0, 0], [3.0, 3.0, 2.0], 0.1)
    normal = np.array([1.0, 0.35, -0.2])
    center = np.array([1.5, 1.5, 1.0])
    occ, _ = voxelize_triangles(_plane_rect(center, normal), grid)
    rng = np.random.default_rng(0)
    n = normal / np.linalg.norm(normal)
    for _ in range(200):
        a = center + rng.uniform(-1.4, 1.4, 3) * [0.3, 1, 0.6] - 1.0 * n
        b = center + rng.uniform(-1.4, 1.4, 3) * [0.3, 1, 0.6] + 1.0 * n
        s = a + np.linspace(0, 1, 2000)[:, None] * (b - a)
        ijk = grid.index_of(s)
        ok = grid.in_range(ijk)
        assert occ[tuple(ijk[ok].T)].any()


def test_four_cm_table_top_is_solid():
    grid = GridSpec.from_bounds([0, 0, 0], [2.0, 2.0, 1.5], 0.1)
    for z_top in (0.76, 0.82):  # inside one voxel layer, and straddling two
        top = trimesh.creation.box(extents=(1.2, 0.8, 0.04))
        top.apply_translation((1.0, 1.0, z_top - 0.02))
        occ, _ = voxelize_triangles(top.triangles, grid)
        ij = grid.index_of([[0.45, 0.65, 0], [1.55, 1.35, 0]])[:, :2]
        k_layers = np.unique(grid.index_of([[0, 0, z_top - 0.04], [0, 0, z_top]])[:, 2])
        under = occ[ij[0, 0]:ij[1, 0] + 1, ij[0, 1]:ij[1, 1] + 1, :]
        # every vertical line through the top hits it: each column is occupied
        assert under.any(axis=2).all()
        assert under[:, :, k_layers.min():k_layers.max() + 1].any(axis=2).all()
        assert not occ[:, :, : k_layers.min()].any() and not occ[:, :, k_layers.max() + 1:].any()


def test_surface_on_the_box_boundary_counts_as_inside():
    grid = GridSpec.from_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0], 0.1)
    floor = _plane_rect([0, 0, 0.0], [0, 0, 1], half=1.0)  # exactly on z = min
    wall = _plane_rect([1.0, 0, 0.5], [1, 0, 0], half=1.0)  # exactly on x = max
    occ, _ = voxelize_triangles(np.concatenate([floor, wall]), grid)
    assert occ[:, :, 0].all()
    assert occ[-1, :, :].all()
    assert occ.sum() == occ[:, :, 0].sum() + occ[-1, :, 1:].sum()


def test_triangles_outside_the_box_are_ignored_and_clipped():
    grid = GridSpec.from_bounds([0, 0, 0], [1.0, 1.0, 1.0], 0.1)
    below = _plane_rect([0.5, 0.5, -0.05], [0, 0, 1], half=3.0)
    big = _plane_rect([0.5, 0.5, 0.55], [0, 0, 1], half=50.0)  # far larger than the box
    occ, _ = voxelize_triangles(below, grid)
    assert not occ.any()
    occ, _ = voxelize_triangles(big, grid)
    assert occ[:, :, 5].all() and occ.sum() == 100


def test_every_point_of_a_triangle_lands_in_an_occupied_voxel():
    grid = GridSpec.from_bounds([0, 0, 0], [2.0, 2.0, 2.0], 0.1)
    rng = np.random.default_rng(3)
    tris = rng.uniform(0.1, 1.9, (30, 3, 3))
    occ, _ = voxelize_triangles(tris, grid)
    w = rng.dirichlet([1, 1, 1], 400)
    pts = np.einsum("pk,tkd->tpd", w, tris).reshape(-1, 3)
    assert occ[tuple(grid.index_of(pts).T)].all()
    # and nothing far from the triangles: each occupied voxel overlaps one of them (brute force)
    h = 0.5 + 1e-4
    tri_u = (tris - grid.origin_array) / grid.resolution
    for ijk in np.argwhere(occ)[::7]:
        c = ijk + 0.5
        assert any(tri_box_overlap(c[0], c[1], c[2], h, t[0], t[1], t[2]) for t in tri_u)


def test_voxels_take_face_colours():
    grid = GridSpec.from_bounds([0, 0, 0], [1.0, 1.0, 1.0], 0.1)
    tris = np.concatenate([_plane_rect([0.5, 0.5, 0.25], [0, 0, 1], 1.0),
                           _plane_rect([0.5, 0.5, 0.75], [0, 0, 1], 1.0)])
    fc = np.array([[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]], np.uint8)
    occ, colors = voxelize_triangles(tris, grid, fc)
    assert colors.shape == (10, 10, 10, 3)
    assert (colors[:, :, 2] == [255, 0, 0]).all() and (colors[:, :, 7] == [0, 0, 255]).all()
    assert (colors[~occ] == 0).all()
