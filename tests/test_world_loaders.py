"""Scene loading: the shared scene YAMLs, direct mesh / point-cloud files, bad input, the cache."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from opal_explore.errors import OpalInputError
from opal_explore.world import cache as cache_mod
from opal_explore.world import load_scene, loaders, validate_start
from opal_explore.world.pointcloud import write_pcd
from shared_scenes import scene_file, scene_yaml

REPO = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("own_cache")


def _room_mesh(path: Path, size=(3.0, 2.0, 2.0)) -> Path:
    """An open-top room: floor and four walls, as a mesh file."""
    parts = []
    sx, sy, sz = size
    for ext, c in (((sx, sy, 0.05), (sx / 2, sy / 2, 0.025)),
                   ((0.1, sy, sz), (0.05, sy / 2, sz / 2)), ((0.1, sy, sz), (sx - 0.05, sy / 2, sz / 2)),
                   ((sx, 0.1, sz), (sx / 2, 0.05, sz / 2)), ((sx, 0.1, sz), (sx / 2, sy - 0.05, sz / 2))):
        b = trimesh.creation.box(extents=ext)
        b.apply_translation(c)
        parts.append(b)
    mesh = trimesh.util.concatenate(parts)
    mesh.export(path)
    return path


def _yaml(path: Path, **over) -> Path:
    data = {"name": "room", "source": "room.stl",
            "world_from_source": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "bounds": {"min": [0, 0, 0], "max": [3, 2, 2]}}
    data.update(over)
    data = {k: v for k, v in data.items() if v is not None}
    path.write_text(yaml.safe_dump(data))
    return path


def test_complex_office_yaml_gives_a_30_by_30_by_2_box_with_walls_and_a_free_start():
    scene = load_scene(scene_yaml("complex_office"))
    assert scene.name == "complex_office"
    np.testing.assert_allclose(scene.bounds_min, [-15, -15, 0])
    np.testing.assert_allclose(scene.bounds_max, [15, 15, 2])
    assert scene.grid.shape == (300, 300, 20)
    assert scene.colors is None
    mid = scene.occupied[:, :, 10]
    assert 3000 < mid.sum() < 20000  # walls, not a filled slab
    # the outer walls' inner faces lie exactly on the box sides: they count as inside
    assert mid[0, 20:280].all() and mid[-1, 20:280].all() and mid[20:280, 0].all()
    assert scene.occupied[:, :, 0].mean() > 0.9  # the floor's top lies exactly on z = 0
    np.testing.assert_allclose(scene.starts, [[0.0, 0.0, 1.0]])
    assert not scene.occupied[tuple(scene.grid.index_of([0, 0, 1.0])[0])]
    validate_start(scene, [0, 0, 1.0], clearance_m=0.1)


def test_simple_room_glb_loads_with_colours_and_sampled_starts():
    scene = load_scene(scene_file("simple_room"))
    assert scene.name == "simple_room"
    assert scene.colors is not None and scene.colors[scene.occupied].any()
    assert scene.starts.shape == (1, 3)
    validate_start(scene, scene.starts[0], clearance_m=0.5)
    via_yaml = load_scene(scene_yaml("simple_room"))
    assert via_yaml.starts.shape == (1, 3)
    np.testing.assert_allclose(via_yaml.bounds_max - via_yaml.bounds_min, [10.4, 10.6, 2.1])


def test_mesh_file_bounds_are_its_extent(tmp_path):
    scene = load_scene(_room_mesh(tmp_path / "room.stl"))
    assert scene.name == "room"
    np.testing.assert_allclose(scene.bounds_min, [0, 0, 0])
    np.testing.assert_allclose(scene.bounds_max, [3, 2, 2])
    assert scene.occupied[:, :, 0].all() and scene.occupied[0].all() and scene.occupied[-1].all()


def test_point_cloud_files_load(tmp_path):
    rng = np.random.default_rng(0)
    s = np.arange(0, 2.0001, 0.08)
    a, b = np.meshgrid(s, s, indexing="ij")
    floor = np.stack([a.ravel() * 1.5, b.ravel(), np.zeros(a.size)], axis=1)
    wall = np.stack([np.full(a.size, 1.5), a.ravel(), b.ravel()], axis=1)
    pts = np.concatenate([floor, wall]) + rng.uniform(-0.01, 0.01, (2 * a.size, 3))
    scene = load_scene(write_pcd(tmp_path / "cloud.pcd", pts))
    assert scene.occupied.any() and (~scene.occupied).any() and len(scene.starts) == 1
    trimesh.PointCloud(pts).export(tmp_path / "cloud.ply")
    ply = load_scene(tmp_path / "cloud.ply")
    assert ply.grid.shape == scene.grid.shape
    assert (ply.occupied == scene.occupied).mean() > 0.99


def test_bad_inputs_name_the_problem(tmp_path):
    cases = []
    cases.append((tmp_path / "missing.yaml", "does not exist"))
    (tmp_path / "notes.txt").write_text("hello")
    cases.append((tmp_path / "notes.txt", r"unsupported format '.txt' \(supported: .yaml"))
    (tmp_path / "dir.stl").mkdir()
    cases.append((tmp_path / "dir.stl", "is not a file"))
    cases.append(("no-such-scene", "unknown scene 'no-such-scene'"))
    cases.append(("builtin:nothing", "unknown built-in scene 'nothing'"))
    _room_mesh(tmp_path / "room.stl")
    for key in ("name", "source", "world_from_source", "bounds"):
        cases.append((_yaml(tmp_path / f"no_{key}.yaml", **{key: None}), f"missing key '{key}'"))
    cases.append((_yaml(tmp_path / "t1.yaml", name=3), "key 'name' must be a non-empty string"))
    cases.append((_yaml(tmp_path / "t2.yaml", world_from_source=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]),
                  "key 'world_from_source' must be a 4x4 matrix"))
    cases.append((_yaml(tmp_path / "t3.yaml", bounds={"min": "abc", "max": [3, 2, 2]}),
                  "key 'bounds.min' must be a list of 3 numbers"))
    cases.append((_yaml(tmp_path / "t4.yaml", bounds={"min": [0, 0, 0]}), "missing key 'bounds.max'"))
    cases.append((_yaml(tmp_path / "t5.yaml", starts=[[1, 2]]), "key 'starts' must be a list of 3"))
    cases.append((_yaml(tmp_path / "t6.yaml", bounds={"min": [0, 0, 2], "max": [3, 2, 2]}),
                  "must be below max"))
    cases.append((_yaml(tmp_path / "t7.yaml", source="gone.stl"), "source file .*gone.stl does not exist"))
    cases.append((_yaml(tmp_path / "t8.yaml", bounds={"min": [10, 10, 0], "max": [12, 12, 2]}),
                  "no triangle lies inside the bounds"))
    cases.append((_yaml(tmp_path / "t9.yaml", bounds={"min": [0, 0, 0], "max": [0.1, 0.1, 0.05]}),
                  "no free space"))
    cases.append((_yaml(tmp_path / "t10.yaml", starts=[[1.5, 1.0, 0.01]]), "listed start 1.*obstacle"))
    (tmp_path / "broken.yaml").write_text("name: [unclosed\n")
    cases.append((tmp_path / "broken.yaml", "not valid YAML"))
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    cases.append((tmp_path / "list.yaml", "expected a mapping"))
    write_pcd(tmp_path / "empty.pcd", np.zeros((0, 3)))
    cases.append((tmp_path / "empty.pcd", "has no points"))
    write_pcd(tmp_path / "nan.pcd", np.array([[0, 0, 0], [np.nan, 1, 1], [1, 1, 1]]))
    cases.append((tmp_path / "nan.pcd", "1 of 3 points have NaN"))
    (tmp_path / "garbage.glb").write_bytes(b"not a gltf file at all")
    cases.append((tmp_path / "garbage.glb", "cannot be read as .glb"))
    for spec, message in cases:
        with pytest.raises(OpalInputError, match=message) as info:
            load_scene(spec)
        assert "\n" not in str(info.value), spec
    with pytest.raises(OpalInputError, match="resolution must be a positive number"):
        load_scene(_yaml(tmp_path / "ok.yaml"), resolution_m=-0.1)


def test_unreadable_file_is_named(tmp_path):
    # a folder where the mesh should be cannot be read, not even by root (CI runs as root)
    path = tmp_path / "room.stl"
    path.mkdir()
    with pytest.raises(OpalInputError, match="room.stl is not a file"):
        load_scene(path)
    if os.geteuid() != 0:  # permissions only bind other users
        mesh = _room_mesh(tmp_path / "other.stl")
        mesh.chmod(0)
        try:
            with pytest.raises(OpalInputError, match="cannot be read"):
                load_scene(mesh)
        finally:
            mesh.chmod(0o644)


def test_voxels_are_cached_in_the_user_cache_never_beside_the_scene(tmp_path, monkeypatch):
    scene_dir = tmp_path / "scene"
    scene_dir.mkdir()
    _room_mesh(scene_dir / "room.stl")
    yaml_path = _yaml(scene_dir / "room.yaml")
    before = sorted(p.name for p in scene_dir.iterdir())
    first = load_scene(yaml_path)
    assert sorted(p.name for p in scene_dir.iterdir()) == before
    entries = list((tmp_path / "cache" / "voxels").iterdir())
    assert len(entries) == 1 and entries[0].suffix == ".npz"  # no temporary file left behind

    def boom(*_a, **_k):
        raise AssertionError("voxelised again")

    monkeypatch.setattr(loaders, "read_geometry", boom)
    second = load_scene(yaml_path)
    np.testing.assert_array_equal(second.occupied, first.occupied)
    monkeypatch.undo()
    monkeypatch.setenv("OPAL_CACHE_DIR", str(tmp_path / "cache"))
    entries[0].write_bytes(b"corrupt")  # a damaged entry is recomputed and rewritten
    third = load_scene(yaml_path)
    np.testing.assert_array_equal(third.occupied, first.occupied)
    np.testing.assert_array_equal(cache_mod.load_entry(entries[0].stem).occupied, first.occupied)  # rewritten whole
    load_scene(yaml_path, resolution_m=0.2)  # another resolution is another entry
    assert len(list((tmp_path / "cache" / "voxels").iterdir())) == 2


def test_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("OPAL_CACHE_DIR", str(tmp_path / "a"))
    assert cache_mod.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("OPAL_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_mod.cache_dir() == tmp_path / "xdg" / "opal_explore"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_mod.cache_dir() == Path.home() / ".cache" / "opal_explore"


def test_cache_key_depends_on_content_transform_bounds_and_resolution():
    base = dict(content_sha256="ab", transform=np.eye(4), bounds=np.zeros(6), resolution_m=0.1)
    key = cache_mod.cache_key(**base)
    t = np.eye(4)
    t[0, 3] = 1
    for change in (dict(content_sha256="ac"), dict(transform=t), dict(bounds=np.ones(6)),
                   dict(resolution_m=0.05), dict(bounds=None)):
        assert cache_mod.cache_key(**{**base, **change}) != key
    assert cache_mod.cache_key(**base) == key


def test_all_mesh_formats_give_the_same_voxels(tmp_path):
    box = trimesh.creation.box(extents=(1.0, 2.0, 1.0))
    box.apply_translation((0.5, 1.0, 0.5))
    box.visual.face_colors = [10, 200, 10, 255]
    scenes = {}
    for fmt in ("stl", "obj", "ply", "glb"):
        box.export(tmp_path / f"box.{fmt}")
        scenes[fmt] = loaders.load_voxels(tmp_path / f"box.{fmt}", 0.1)
    assert scenes["stl"].colors is None
    for fmt in ("obj", "ply", "glb"):
        np.testing.assert_array_equal(scenes[fmt].occupied, scenes["stl"].occupied)
        assert (scenes[fmt].colors[scenes[fmt].occupied] == [10, 200, 10]).all()


def test_yaml_transform_applies_to_point_clouds(tmp_path):
    s = np.arange(0, 1.0001, 0.05)
    a, b = np.meshgrid(s, s, indexing="ij")
    pts = np.stack([a.ravel(), b.ravel(), np.zeros(a.size)], axis=1)  # a floor at z = 0 (source)
    write_pcd(tmp_path / "floor.pcd", pts)
    shift = [[1, 0, 0, 10], [0, 1, 0, 20], [0, 0, 1, 0.5], [0, 0, 0, 1]]
    path = _yaml(tmp_path / "floor.yaml", source="floor.pcd", world_from_source=shift,
                 bounds={"min": [10, 20, 0], "max": [11, 21, 2]})
    scene = load_scene(path)
    k = scene.grid.index_of([10.5, 20.5, 0.5])[0][2]
    assert scene.occupied[:, :, k].all() and scene.occupied.sum() == scene.occupied[:, :, k - 1:k + 1].sum()
