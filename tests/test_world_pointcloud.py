"""Point clouds: the PCD reader and rasterisation that closes sampled walls."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.world.pointcloud import (
    _lzf_decompress,
    estimate_spacing,
    rasterize_points,
    read_pcd,
    write_pcd,
)

SIX = ndimage.generate_binary_structure(3, 1)


def _wall_cloud(spacing: float, jitter: float, seed: int, normal=(1.0, 0.0, 0.0)) -> np.ndarray:
    """A wall through (2, 1, 1) across a 4 x 2 x 2 m box, sampled on a jittered grid."""
    rng = np.random.default_rng(seed)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(n, [0, 0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    s = np.arange(-1.6, 1.6 + 1e-9, spacing)
    a, b = np.meshgrid(s, s, indexing="ij")
    pts = np.array([2.0, 1.0, 1.0]) + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    pts += rng.uniform(-jitter, jitter, pts.shape)
    return pts


@pytest.mark.parametrize(("spacing", "normal"), [(0.1, (1, 0, 0)), (0.07, (1, 0, 0)),
                                                  (0.1, (1, 0.4, 0.15)), (0.05, (1, 0, 0)),
                                                  (0.05, (1, 0.4, 0.15))])
def test_sampled_wall_separates_two_rooms(spacing, normal):
    grid = GridSpec.from_bounds([0, 0, 0], [4.0, 2.0, 2.0], 0.1)
    pts = _wall_cloud(spacing, jitter=0.3 * spacing, seed=1, normal=normal)
    occ, _ = rasterize_points(pts, grid)
    labels, _ = ndimage.label(~occ, structure=SIX)
    left = labels[tuple(grid.index_of([0.5, 1.0, 1.0])[0])]
    right = labels[tuple(grid.index_of([3.5, 1.0, 1.0])[0])]
    assert left > 0 and right > 0 and left != right
    # dense ray samples from one room to the other always hit an occupied voxel
    rng = np.random.default_rng(2)
    for _ in range(300):
        a = np.array([rng.uniform(0.05, 1.2), rng.uniform(0.05, 1.95), rng.uniform(0.05, 1.95)])
        b = np.array([rng.uniform(2.8, 3.95), rng.uniform(0.05, 1.95), rng.uniform(0.05, 1.95)])
        s = a + np.linspace(0, 1, 3000)[:, None] * (b - a)
        assert occ[tuple(grid.index_of(s).T)].any()
    # the wall stays thin: at most four voxels across on each line normal to an x-wall
    if normal == (1, 0, 0):
        assert occ.sum(axis=0).max() <= 4


def test_a_dense_cloud_keeps_a_voxel_wide_gap_open_a_sparse_one_closes_it():
    """A wall with a 10 cm slit cut out, centred on a voxel column: sampled every 5 cm (dense,
    each point in its own voxel) the slit stays open and the two rooms are 6-connected through
    it; sampled every 10 cm (sparse, splat and close) it is closed."""
    grid = GridSpec.from_bounds([0, 0, 0], [4.0, 2.0, 2.0], 0.1)
    for spacing, open_expected in ((0.05, True), (0.1, False)):
        s = np.arange(0.0, 2.0, spacing) + spacing / 2
        yy, zz = np.meshgrid(s, s, indexing="ij")
        pts = np.column_stack([np.full(yy.size, 2.025), yy.ravel(), zz.ravel()])
        pts = pts[np.abs(pts[:, 1] - 1.05) > 0.05 + 1e-9]  # the slit: y in 1.0..1.1, floor to top
        occ, _ = rasterize_points(pts, grid)
        labels, _ = ndimage.label(~occ, structure=SIX)
        left = labels[tuple(grid.index_of([0.5, 1.0, 1.0])[0])]
        right = labels[tuple(grid.index_of([3.5, 1.0, 1.0])[0])]
        assert bool(left == right) is open_expected, spacing
        assert bool(not occ[20, 10, 1:19].any()) is open_expected  # the slit's voxel column


def test_spacing_is_the_median_neighbour_distance():
    pts = _wall_cloud(0.1, 0.0, 0)
    assert estimate_spacing(pts) == pytest.approx(0.1, abs=1e-6)


def test_points_keep_their_colours():
    grid = GridSpec.from_bounds([0, 0, 0], [4.0, 2.0, 2.0], 0.1)
    pts = _wall_cloud(0.1, 0.02, 3)
    cols = np.tile(np.array([[10, 200, 30]], np.uint8), (len(pts), 1))
    occ, colors = rasterize_points(pts, grid, cols)
    assert (colors[occ] == [10, 200, 30]).all()


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_round_trip(tmp_path, data):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, (500, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    path = write_pcd(tmp_path / f"c_{data}.pcd", pts, cols, data=data)
    got, got_cols = read_pcd(path)
    np.testing.assert_allclose(got, pts, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(got_cols, cols)


def test_pcd_reader_handles_padding_and_separate_colour_fields(tmp_path):
    rows = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "<f4"),
                              ("r", "u1"), ("g", "u1"), ("b", "u1"), ("i", "<f8")])
    rows["x"], rows["y"], rows["z"] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    rows["r"], rows["g"], rows["b"] = [1, 2, 3], [10, 20, 30], [100, 110, 120]
    head = ("VERSION 0.7\nFIELDS x y z _ r g b i\nSIZE 4 4 4 4 1 1 1 8\nTYPE F F F F U U U F\n"
            "COUNT 1 1 1 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n")
    (tmp_path / "p.pcd").write_bytes(head.encode() + rows.tobytes())
    pts, cols = read_pcd(tmp_path / "p.pcd")
    np.testing.assert_array_equal(pts, [[1, 4, 7], [2, 5, 8], [3, 6, 9]])
    np.testing.assert_array_equal(cols, [[1, 10, 100], [2, 20, 110], [3, 30, 120]])


def test_lzf_back_references_decompress():
    # "abc" as a literal run, then a 6-byte back reference at distance 3
    src = np.frombuffer(bytes([2]) + b"abc" + bytes([(4 << 5) | 0, 2]), dtype=np.uint8)
    out = np.zeros(9, np.uint8)
    assert _lzf_decompress(src, out) == 9
    assert out.tobytes() == b"abcabcabc"
    assert _lzf_decompress(np.frombuffer(bytes([(4 << 5), 40]), np.uint8), out) == -1


@pytest.mark.parametrize(("text", "message"), [
    ("VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nPOINTS 1\nDATA ascii\n1 2\n", "no field 'z'"),
    ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n", "has 3 values"),
    ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA binary\nabc", "truncated"),
    ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n", "different lengths"),
    ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\n", "no DATA line"),
    ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA zip\n", "DATA 'zip' unknown"),
])
def test_bad_pcd_files_are_named(tmp_path, text, message):
    path = tmp_path / "bad.pcd"
    path.write_bytes(text.encode())
    with pytest.raises(OpalInputError, match=message):
        read_pcd(path)
