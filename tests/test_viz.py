"""The top-down picture puts each element where the world says, in the paper's colours; curves plot."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.viz import coverage_curve_png, hold_resample, side_view_png, topdown_png
from opal_explore.viz.topdown import BACKGROUND, FLOOR_GREY, PANEL, topdown_raster

BMIN = np.array([0.0, 0.0, 0.0])
BMAX = np.array([10.0, 8.0, 3.0])
START = np.array([2.0, 2.0, 1.0])
CORNER = np.array([5.0, 2.0, 1.0])
END = np.array([5.0, 6.0, 1.0])


def _scene() -> tuple[GridSpec, np.ndarray]:
    """A 10 x 8 x 3 m map: known floor and free space for x < 8, a full-height wall at x = 7,
    a 0.6 m box, and a ceiling slab that must not hide anything."""
    grid = GridSpec.from_bounds(BMIN, BMAX, 0.1)
    state = np.zeros(grid.shape, np.uint8)
    state[:80, :, 1:] = 1  # known free
    state[:80, :, 0] = 2  # floor
    state[:80, :, 27:] = 2  # ceiling in the top 0.3 m
    state[70:72, 10:70, :] = 2  # wall, floor to ceiling
    state[20:30, 50:60, 1:6] = 2  # box, top voxel centre at 0.55 m
    return grid, state


def _trajectory() -> np.ndarray:
    a = np.linspace(START, CORNER, 40)
    b = np.linspace(CORNER, END, 40)
    return np.concatenate([a, b[1:]])


def _near(img: np.ndarray, rc, radius: int = 1) -> np.ndarray:
    """RGB pixels of the (2r+1)^2 patch around a (row, col) position."""
    r, c = (int(round(v)) for v in rc)
    return img[r - radius:r + radius + 1, c - radius:c + radius + 1, :3].reshape(-1, 3)


def _has_color(img: np.ndarray, rc, color: str, tol: float = 0.12, radius: int = 1) -> bool:
    return bool(np.any(np.abs(_near(img, rc, radius) - np.array(to_rgb(color))).max(axis=1) < tol))


@pytest.fixture(scope="module")
def topdown(tmp_path_factory):
    grid, state = _scene()
    path = tmp_path_factory.mktemp("viz") / "top.png"
    frame = topdown_png(path, grid, state.ravel(), _trajectory(), [CORNER], START, END, BMIN, BMAX,
                        title="test")
    return imread(path), frame


def test_topdown_draws_start_green_end_red_and_trace_orange_at_their_world_positions(topdown):
    img, frame = topdown
    assert img.shape[:2] == frame.image_shape
    start_px, end_px, mid_px = frame.to_pixel([START[:2], END[:2], (3.5, 2.0)])
    assert _has_color(img, start_px, "#2ecc40")
    assert _has_color(img, end_px, "#ff3b30")
    assert _has_color(img, mid_px, "#ff8c1a")
    assert _has_color(img, frame.to_pixel([(5.0, 4.0)])[0], "#ff8c1a")


def test_topdown_marks_pans_with_yellow_discs_wider_than_the_trace(topdown):
    img, frame = topdown
    # Beside the corner, off both trace segments, but within the disc.
    r, c = frame.to_pixel([CORNER])[0]
    assert _has_color(img, (r + 4, c + 4), "#ffd60a", tol=0.15, radius=0)
    # Far from any pan, beside the trace: no yellow.
    r, c = frame.to_pixel([(3.5, 2.0)])[0]
    assert not _has_color(img, (r + 6, c), "#ffd60a", tol=0.15, radius=1)


def test_topdown_colours_walls_by_height_blue_low_green_high(topdown):
    img, frame = topdown
    wall = _near(img, frame.to_pixel([(7.1, 4.0)])[0], radius=0)[0]
    box = _near(img, frame.to_pixel([(2.5, 5.5)])[0], radius=0)[0]
    assert wall[1] > wall[2] and wall[1] > wall[0] + 0.2  # tall wall: green
    assert box[2] > box[1] and box[2] > box[0] + 0.2  # low box: blue


def test_topdown_draws_known_floor_grey_under_a_ceiling_and_leaves_unknown_dark(topdown):
    img, frame = topdown
    floor = _near(img, frame.to_pixel([(4.0, 6.5)])[0], radius=0)[0]
    unknown = _near(img, frame.to_pixel([(9.0, 4.0)])[0], radius=0)[0]
    np.testing.assert_allclose(floor, to_rgb(FLOOR_GREY), atol=0.02)
    np.testing.assert_allclose(unknown, to_rgb(PANEL), atol=0.02)


def test_topdown_outlines_the_exploration_bounds_in_white(topdown):
    img, frame = topdown
    for corner_side in [(0.0, 4.0), (10.0, 4.0), (5.0, 0.0), (5.0, 8.0)]:
        patch = _near(img, frame.to_pixel([corner_side])[0], radius=2)
        assert patch.min(axis=1).max() > 0.85, corner_side
    # The figure itself is dark, outside the plot area.
    np.testing.assert_allclose(img[2, 2, :3], to_rgb(BACKGROUND), atol=0.02)


def test_topdown_raster_takes_the_highest_voxel_below_the_ceiling_cut():
    grid, state = _scene()
    rgba, norm = topdown_raster(grid, state, BMIN, BMAX)
    assert rgba.shape == (80, 100, 4)  # (ny, nx): rows are y
    assert norm.vmin == pytest.approx(0.2) and norm.vmax == pytest.approx(2.7)
    assert rgba[40, 90, 3] == 0  # unknown column: transparent
    np.testing.assert_allclose(rgba[65, 40, :3], to_rgb(FLOOR_GREY), atol=1e-6)  # ceiling ignored
    from opal_explore.viz.topdown import HEIGHT_CMAP
    np.testing.assert_allclose(rgba[40, 70], HEIGHT_CMAP(norm(2.65)), atol=1e-6)  # wall: 2.65 m
    np.testing.assert_allclose(rgba[55, 25], HEIGHT_CMAP(norm(0.55)), atol=1e-6)  # box: 0.55 m


def test_topdown_rejects_points_of_the_wrong_shape(tmp_path):
    grid, state = _scene()
    with pytest.raises(OpalInputError, match="trajectory_xyz must be world points"):
        topdown_png(tmp_path / "x.png", grid, state, np.zeros((5, 2)), None, START, END, BMIN, BMAX)
    with pytest.raises(OpalInputError, match="map state has 10 voxels"):
        topdown_png(tmp_path / "x.png", grid, np.zeros(10), None, None, None, None, BMIN, BMAX)


def test_side_view_places_the_trace_at_its_height(tmp_path):
    grid, state = _scene()
    path = tmp_path / "side.png"
    frame = side_view_png(path, grid, state, _trajectory(), [CORNER], START, END, BMIN, BMAX)
    img = imread(path)
    assert _has_color(img, frame.to_pixel([(START[0], START[2])])[0], "#2ecc40")
    assert _has_color(img, frame.to_pixel([(3.5, 1.0)])[0], "#ff8c1a")


def test_hold_resample_holds_each_run_at_its_final_value():
    grid = np.array([0.0, 1.0, 2.0, 5.0, 10.0])
    np.testing.assert_allclose(hold_resample([0.0, 2.0], [0.0, 40.0], grid), [0, 20, 40, 40, 40])
    np.testing.assert_allclose(hold_resample([3.0], [7.0], grid), [7, 7, 7, 7, 7])


def _read_png(path) -> np.ndarray:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(path)


def test_coverage_curve_png_plots_one_run(tmp_path):
    d = np.linspace(0, 50, 30)
    path = tmp_path / "one.png"
    coverage_curve_png(path, {"nearest": [(d, 100 * (1 - np.exp(-d / 10)))]})
    img = _read_png(path)
    blue = np.abs(img[..., :3] - np.array(to_rgb("#0072B2"))).max(axis=2) < 0.1
    assert blue.sum() > 200  # the line is drawn in the first method colour


def test_coverage_curve_png_plots_a_band_for_several_runs_of_several_methods(tmp_path):
    d1, d2 = np.linspace(0, 40, 20), np.linspace(0, 60, 25)
    curves = {
        "opal-nfp@10": [(d1, 90 * d1 / 40), (d2, 80 * d2 / 60)],
        "fuel": [(d2, 70 * d2 / 60), (d1, 60 * d1 / 40), (d1, 65 * d1 / 40)],
    }
    path = tmp_path / "many.png"
    coverage_curve_png(path, curves, xlabel="time (s)", title="office-small")
    img = _read_png(path)
    orange = np.abs(img[..., :3] - np.array(to_rgb("#D55E00"))).max(axis=2) < 0.1
    assert orange.sum() > 200  # the second method has its own colour
    # The min-max band: light tints of the method colours cover a real area.
    rgb = img[..., :3]
    tinted = (rgb.min(axis=2) > 0.6) & (rgb.max(axis=2) - rgb.min(axis=2) > 0.08)
    assert tinted.sum() > 5000


def test_coverage_curve_png_names_a_bad_run(tmp_path):
    with pytest.raises(OpalInputError, match="no coverage curves"):
        coverage_curve_png(tmp_path / "x.png", {})
    with pytest.raises(OpalInputError, match="'fuel' run 1: x must not decrease"):
        coverage_curve_png(tmp_path / "x.png",
                           {"fuel": [([0, 1], [0, 5]), ([0, 2, 1], [0, 5, 6])]})
