"""Start positions (sampled and validated) and the observable set."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.observable import flood_observable_set, observable_set
from opal_explore.world import (
    Scene,
    load_scene,
    main_free_region,
    sample_starts,
    scene_starts,
    validate_start,
)

pytestmark = pytest.mark.usefixtures("module_cache")


def _room_with_sealed_box() -> Scene:
    """A 4 x 3 x 2.5 m room (walls and floor on the box faces) holding a sealed 1 m box."""
    grid = GridSpec.from_bounds([0, 0, 0], [4.0, 3.0, 2.5], 0.1)
    occ = np.zeros(grid.shape, bool)
    occ[:, :, 0] = True
    occ[0], occ[-1], occ[:, 0], occ[:, -1] = True, True, True, True
    occ[25:35, 10:20, 1:11] = True
    occ[26:34, 11:19, 2:10] = False  # hollow inside, sealed
    return Scene("sealed", grid, occ, starts=np.array([[1.0, 1.5, 1.05]]))


@pytest.fixture(scope="module")
def office():
    return load_scene("office-small")


def test_sampled_starts_are_free_clear_distinct_and_seeded(office):
    starts = sample_starts(office, 25, seed=7)
    assert starts.shape == (25, 3)
    assert len({tuple(np.round(s, 6)) for s in starts}) == 25
    idx = office.grid.index_of(starts)
    assert not office.occupied[tuple(idx.T)].any()
    assert main_free_region(office)[tuple(idx.T)].all()
    occ_centres = office.grid.center_of(np.argwhere(office.occupied))
    for s in starts:
        assert np.sqrt(((occ_centres - s) ** 2).sum(axis=1)).min() >= 0.5 - 1e-9
        validate_start(office, s, clearance_m=0.5)
    # about 1 m above the floor (whose top is z = 0.1 here: the slab voxels)
    np.testing.assert_allclose(starts[:, 2] - 0.1, 1.05, atol=1e-9)
    np.testing.assert_array_equal(starts, sample_starts(office, 25, seed=7))
    assert not np.array_equal(starts, sample_starts(office, 25, seed=8))


def test_starts_are_sampled_on_both_storeys():
    scene = load_scene("two-storey")
    starts = sample_starts(scene, 40, seed=0)
    upper = starts[:, 2] > 3.0
    assert upper.any() and (~upper).any()
    np.testing.assert_allclose(starts[~upper, 2], 1.15, atol=1e-9)  # floor top 0.1
    for s in starts[upper]:
        validate_start(scene, s)


def test_scene_starts_lists_the_given_ones_first(office):
    starts = scene_starts(office, n=25, seed=0)
    assert starts.shape == (25, 3)
    np.testing.assert_allclose(starts[: len(office.starts)], office.starts)
    assert len({tuple(np.round(s, 6)) for s in starts}) == 25


def test_validate_start_names_the_problem():
    scene = _room_with_sealed_box()
    validate_start(scene, [1.0, 1.5, 1.05])
    with pytest.raises(OpalInputError, match=r"outside the bounds"):
        validate_start(scene, [5.0, 1.0, 1.0])
    with pytest.raises(OpalInputError, match=r"inside an obstacle"):
        validate_start(scene, [2.55, 1.05, 0.55])
    with pytest.raises(OpalInputError, match=r"start \(2.15, 1.55, 0.55\) is 0.40 m from an obstacle, needs 0.5 m"):
        validate_start(scene, [2.15, 1.55, 0.55])
    with pytest.raises(OpalInputError, match=r"from the box boundary"):
        validate_start(scene, [1.0, 1.5, 2.25], clearance_m=0.3)
    with pytest.raises(OpalInputError, match=r"not connected to the main free region"):
        validate_start(scene, [3.0, 1.5, 0.55], clearance_m=0.1)
    with pytest.raises(OpalInputError, match=r"three finite numbers"):
        validate_start(scene, [1.0, np.nan, 1.0])


def test_too_few_start_positions_is_an_input_error():
    grid = GridSpec.from_bounds([0, 0, 0], [1.2, 1.2, 1.2], 0.1)
    scene = Scene("tiny", grid, np.zeros(grid.shape, bool))
    with pytest.raises(OpalInputError, match="only .* free positions with 0.5 m clearance"):
        sample_starts(scene, 9, seed=0)  # 2 x 2 x 2 voxel centres have 0.5 m to the faces


def test_observable_sets_exclude_a_sealed_box_interior():
    scene = _room_with_sealed_box()
    reach = observable_set(scene)  # camera-reach (tests/test_observable.py pins it exactly)
    assert reach is observable_set(scene)  # kept on the scene
    assert not reach[26:34, 11:19, 2:10].any() and reach[25, 15, 5]
    obs = flood_observable_set(scene)  # the old definition, kept for comparison
    assert obs is flood_observable_set(scene)  # cached on the scene
    assert not (reach & ~obs).any()
    assert not obs[26:34, 11:19, 2:10].any()  # the sealed interior
    assert obs[25, 15, 5] and obs[30, 15, 10]  # the box's outer faces touch free space
    assert not obs[30, 15, 9]  # its lid's underside only touches the sealed interior
    free = ~scene.occupied
    free[26:34, 11:19, 2:10] = False
    np.testing.assert_array_equal(obs & ~scene.occupied, free)
    touching = ndimage.binary_dilation(free, structure=ndimage.generate_binary_structure(3, 1))
    np.testing.assert_array_equal(obs & scene.occupied, touching & scene.occupied)
    assert not obs[0, 0, 0]  # an edge voxel of the walls touches no free voxel


def test_observable_set_of_a_shared_scene_covers_its_free_space():
    scene = load_scene("office-small")
    obs = observable_set(scene)
    free = ~scene.occupied
    assert 0.95 < (obs & free).sum() / free.sum() <= 1.0
