"""Procedural buildings and the built-in scenes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.world import builtin_names, describe_builtin, load_scene, validate_start
from opal_explore.world.procedural import BuildingSpec, generate_building, write_scene
from opal_explore.world.voxelize import voxelize_triangles

SIX = ndimage.generate_binary_structure(3, 1)
CLEARANCE_M = 0.3


pytestmark = pytest.mark.usefixtures("module_cache")


def _voxels(spec: BuildingSpec) -> tuple[GridSpec, np.ndarray, np.ndarray]:
    grid = GridSpec.from_bounds(spec.bounds_min, spec.bounds_max, 0.1)
    occ, colors = voxelize_triangles(spec.mesh.triangles, grid, spec.mesh.visual.face_colors)
    return grid, occ, colors


def _flyable_labels(grid: GridSpec, occ: np.ndarray) -> np.ndarray:
    """6-connected components of free voxels with CLEARANCE_M from obstacles and box faces."""
    edt = ndimage.distance_transform_edt(~occ, sampling=grid.resolution)
    ok = edt >= CLEARANCE_M - 1e-6
    m = int(np.ceil(CLEARANCE_M / grid.resolution - 0.5))
    band = np.zeros_like(ok)
    band[m:-m, m:-m, m:-m] = True
    return ndimage.label(ok & band, structure=SIX)[0]


SPECS = {
    "one": dict(seed=11, size_m=(16.0, 12.0)),
    "rows": dict(seed=12, size_m=(18.0, 17.0)),
    "atrium": dict(seed=13, size_m=(20.0, 14.0), storeys=2, connector="atrium"),
    "stairwell": dict(seed=14, size_m=(18.0, 14.0), storeys=2, connector="stairwell"),
    "shallow": dict(seed=15, size_m=(8.0, 7.0), storeys=2, connector="atrium"),  # one-sided corridor
}


@pytest.fixture(scope="module", params=list(SPECS))
def building(request):
    spec = generate_building(**SPECS[request.param])
    return spec, *_voxels(spec)


def test_generator_is_deterministic_for_a_seed():
    a = generate_building(5, size_m=(14.0, 12.0))
    b = generate_building(5, size_m=(14.0, 12.0))
    c = generate_building(6, size_m=(14.0, 12.0))
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.visual.face_colors, b.mesh.visual.face_colors)
    np.testing.assert_array_equal(_voxels(a)[1], _voxels(b)[1])
    assert not np.array_equal(_voxels(a)[1], _voxels(c)[1])


def test_every_room_is_reachable_with_clearance(building):
    spec, grid, occ, _ = building
    labels = _flyable_labels(grid, occ)
    seen = set()
    for room in spec.rooms:
        x0, y0, x1, y1 = room.rect
        p = [0.5 * (x0 + x1), 0.5 * (y0 + y1), room.floor_z + 1.5]
        seen.add(int(labels[tuple(grid.index_of(p)[0])]))
    assert len(seen) == 1 and 0 not in seen
    for s in spec.starts:
        assert labels[tuple(grid.index_of(s)[0])] in seen


def test_doorways_are_at_least_0_9_m_wide_and_2_m_high_in_voxels(building):
    spec, grid, occ, _ = building
    assert spec.doors
    for door in spec.doors:
        assert door.width_m >= 0.9 and door.height_m >= 2.0
        floor = door.storey * spec.storey_height_m
        for height in (0.3, 1.0, 1.9):
            ijk = grid.index_of([door.center[0], door.center[1], floor + height])[0]
            line = occ[:, ijk[1], ijk[2]] if door.axis == 0 else occ[ijk[0], :, ijk[2]]
            c = ijk[door.axis]
            assert not line[c]
            lo = c
            while lo > 0 and not line[lo - 1]:
                lo -= 1
            hi = c
            while hi < len(line) - 1 and not line[hi + 1]:
                hi += 1
            assert (hi - lo + 1) * grid.resolution >= 0.9 - 1e-9


def test_furniture_keeps_doorways_clear(building):
    spec, grid, occ, _ = building
    for door in spec.doors:
        floor = door.storey * spec.storey_height_m
        half = 0.5 * min(door.width_m, 1.1) - 0.1
        along = np.array([door.center[door.axis] - half, door.center[door.axis] + half])
        across = np.array([door.center[1 - door.axis] - 0.9, door.center[1 - door.axis] + 0.9])
        lo = np.zeros(3)
        hi = np.zeros(3)
        lo[door.axis], hi[door.axis] = along
        lo[1 - door.axis], hi[1 - door.axis] = across
        lo[2], hi[2] = floor + 0.15, floor + 1.95
        a, b = grid.index_of([lo, hi])
        assert not occ[a[0]:b[0] + 1, a[1]:b[1] + 1, a[2]:b[2] + 1].any()


def test_two_storeys_connect_through_an_opening_of_at_least_3_m(building):
    spec, grid, occ, _ = building
    if spec.storeys == 1:
        assert spec.opening is None
        return
    x0, y0, x1, y1 = spec.opening
    assert x1 - x0 >= 3.0 and y1 - y0 >= 3.0
    labels = _flyable_labels(grid, occ)
    lower, upper = spec.starts
    assert lower[2] < spec.storey_height_m < upper[2]
    assert labels[tuple(grid.index_of(lower)[0])] == labels[tuple(grid.index_of(upper)[0])] > 0
    column = occ[tuple(grid.index_of([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0])[0][:2])]
    assert column[0] and not column[1:].any()  # floor below, open above


def test_rooms_get_distinct_floor_colours(building):
    spec, grid, occ, colors = building
    rooms = [r for r in spec.rooms if r.kind != "corridor"]
    assert len({r.color for r in rooms}) == len(rooms)
    for r in rooms:
        if r.kind == "hall" and r.storey > 0:
            continue
        x0, y0, x1, y1 = r.rect
        ijk = grid.index_of([0.5 * (x0 + x1), 0.5 * (y0 + y1), r.floor_z])[0]  # the floor layer
        assert occ[tuple(ijk)]
        assert tuple(colors[tuple(ijk)]) == r.color


def test_write_scene_round_trips_through_ply_and_glb(tmp_path):
    spec = generate_building(21, size_m=(12.0, 10.0))
    _, occ, _ = _voxels(spec)
    for fmt in ("ply", "glb"):
        yaml_path = write_scene(spec, tmp_path / fmt, fmt=fmt)
        assert (tmp_path / fmt / f"{spec.name}.{fmt}").is_file()
        scene = load_scene(yaml_path)
        assert scene.name == spec.name
        np.testing.assert_allclose(scene.bounds_min, spec.bounds_min)
        np.testing.assert_allclose(scene.starts, spec.starts)
        assert scene.colors is not None
        assert (scene.occupied == occ).mean() > 0.999


def test_bad_generator_arguments_are_named():
    with pytest.raises(OpalInputError, match="storeys must be 1 or 2"):
        generate_building(0, storeys=3)
    with pytest.raises(OpalInputError, match="connector must be"):
        generate_building(0, storeys=2, connector="lift")
    with pytest.raises(OpalInputError, match="at least 0.9 m wide"):
        generate_building(0, door_width_m=0.7)
    with pytest.raises(OpalInputError, match="format must be 'ply' or 'glb'"):
        write_scene(generate_building(0, size_m=(12.0, 10.0)), "/tmp", fmt="obj")


def test_builtins_are_listed_described_and_load_with_valid_starts():
    names = builtin_names()
    assert {"office-small", "office-medium", "two-storey"} <= set(names)
    rows = {r["name"]: r for r in describe_builtin()}
    assert rows["office-small"]["size_m"] == (12.0, 10.0, 3.0)
    assert rows["two-storey"]["storeys"] == 2
    assert all(isinstance(r["description"], str) and r["description"] for r in rows.values())
    with pytest.raises(OpalInputError, match="unknown built-in scene"):
        describe_builtin("nope")
    small = load_scene("office-small")
    assert small.source == "builtin:office-small" and small.colors is not None
    np.testing.assert_allclose(small.bounds_max - small.bounds_min, [12.0, 10.0, 3.0])
    for s in small.starts:
        validate_start(small, s, clearance_m=0.5)
    again = load_scene("builtin:office-small")
    np.testing.assert_array_equal(again.occupied, small.occupied)
    two = load_scene("two-storey")
    assert two.bounds_max[2] - two.bounds_min[2] == pytest.approx(6.0)
    assert len(two.starts) == 2
