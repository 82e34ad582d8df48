"""Atomic writes, staged run folders and the saved-map format."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.io import (
    RunFolder,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_writable,
    load_map,
    save_map,
    to_jsonable,
    write_csv,
)


def test_run_folder_leaves_nothing_at_out_dir_when_the_body_raises(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="boom"):
        with RunFolder(out) as stage:
            (stage / "metrics.json").write_text("{}")
            raise RuntimeError("boom")
    assert not out.exists()
    assert os.listdir(tmp_path) == []  # the staging folder is gone too


def test_run_folder_keeps_the_old_run_when_the_body_raises(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with RunFolder(out) as stage:
            (stage / "new.txt").write_text("new")
            raise KeyboardInterrupt
    assert sorted(os.listdir(out)) == ["old.txt"]
    assert (out / "old.txt").read_text() == "old"
    assert os.listdir(tmp_path) == ["run"]


def test_run_folder_stages_beside_out_dir_and_replaces_an_existing_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with RunFolder(out) as stage:
        assert stage.parent == tmp_path
        assert stage.name.startswith(f".run.partial-{os.getpid()}-")
        (stage / "new.txt").write_text("new")
        assert sorted(os.listdir(out)) == ["old.txt"]  # nothing new is visible before the end
    assert sorted(os.listdir(out)) == ["new.txt"]
    assert (out / "new.txt").read_text() == "new"
    assert os.listdir(tmp_path) == ["run"]  # no staging or parked-old folder left


def test_run_folder_creates_missing_parents(tmp_path):
    out = tmp_path / "a" / "b" / "run"
    with RunFolder(out) as stage:
        (stage / "x").write_bytes(b"1")
    assert (out / "x").read_bytes() == b"1"
    assert os.listdir(out.parent) == ["run"]


def test_check_writable_rejects_a_file_in_place_of_the_folder(tmp_path):
    f = tmp_path / "run"
    f.write_text("not a folder")
    with pytest.raises(OpalInputError, match="exists and is not a folder"):
        check_writable(f)
    with pytest.raises(OpalInputError):
        with RunFolder(f):
            pass
    assert f.read_text() == "not a folder"


def test_check_writable_rejects_a_parent_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OpalInputError, match="cannot create the folder") as info:
        check_writable(f / "run")
    assert "\n" not in str(info.value)


def test_run_folder_refuses_to_replace_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OpalInputError, match="choose a new folder"):
        check_writable(".")
    with pytest.raises(OpalInputError, match="choose a new folder"):
        check_writable(tmp_path.parent)


def test_atomic_write_json_converts_numpy_types_and_nan_to_null(tmp_path):
    path = tmp_path / "m.json"
    atomic_write_json(path, {
        "f32": np.float32(1.5), "i64": np.int64(7), "flag": np.bool_(True),
        "arr": np.array([1.0, np.nan, 2.5]), "nan": float("nan"), "inf": np.float64(np.inf),
        "nested": ({"ints": np.arange(3, dtype=np.int32)},), np.int64(3): "int key",
    })
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert text.startswith('{\n  "f32": 1.5,')  # indent 2
    assert json.loads(text) == {
        "f32": 1.5, "i64": 7, "flag": True, "arr": [1.0, None, 2.5], "nan": None, "inf": None,
        "nested": [{"ints": [0, 1, 2]}], "3": "int key",
    }
    assert os.listdir(tmp_path) == ["m.json"]


def test_to_jsonable_writes_dataclasses_field_by_field():
    @dataclasses.dataclass
    class Pick:
        frontier_id: int
        cost_s: float

    assert to_jsonable([Pick(np.int64(4), np.float32(np.nan))]) == [{"frontier_id": 4, "cost_s": None}]


def test_atomic_write_replaces_a_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "t.txt"
    atomic_write_text(path, "first")
    atomic_write_bytes(path, b"second")
    assert path.read_bytes() == b"second"
    assert os.listdir(tmp_path) == ["t.txt"]


def test_atomic_write_into_a_missing_folder_is_one_line_input_error(tmp_path):
    with pytest.raises(OpalInputError, match="cannot write") as info:
        atomic_write_text(tmp_path / "missing" / "t.txt", "x")
    assert "\n" not in str(info.value)


def test_write_csv_round_trips_values(tmp_path):
    path = tmp_path / "curve.csv"
    write_csv(path, ["distance_m", "coverage_pct", "n"],
              [(0.0, 0.0, 0), (np.float64(0.1), np.float32(12.5), np.int64(3))])
    assert path.read_text() == "distance_m,coverage_pct,n\n0.0,0.0,0\n0.1,12.5,3\n"
    with pytest.raises(ValueError, match="row 0 has 2 values for 3 columns"):
        write_csv(tmp_path / "bad.csv", ["a", "b", "c"], [(1, 2)])


def test_save_and_load_map_round_trip(tmp_path):
    grid = GridSpec((-1.0, 2.0, 0.0), 0.1, (7, 5, 4))
    rng = np.random.default_rng(0)
    state = rng.integers(0, 3, grid.size).astype(np.uint8)
    logodds = rng.normal(size=grid.size).astype(np.float32)
    save_map(tmp_path / "map.npz", grid, state, logodds)
    grid2, state2, logodds2 = load_map(tmp_path / "map.npz")
    assert grid2 == grid
    assert state2.dtype == np.uint8 and state2.shape == grid.shape
    np.testing.assert_array_equal(state2.ravel(), state)
    np.testing.assert_array_equal(logodds2.ravel(), logodds)

    save_map(tmp_path / "map2.npz", grid, state.reshape(grid.shape))
    _, state3, logodds3 = load_map(tmp_path / "map2.npz")
    np.testing.assert_array_equal(state3.ravel(), state)
    assert logodds3 is None


def test_load_map_names_a_file_that_is_not_a_map(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("hello")
    with pytest.raises(OpalInputError, match="not a saved map"):
        load_map(bad)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(OpalInputError, match="missing state"):
        load_map(tmp_path / "other.npz")
    with pytest.raises(OpalInputError, match="map file"):
        load_map(tmp_path / "absent.npz")


def test_save_map_rejects_a_state_of_the_wrong_size(tmp_path):
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (2, 2, 2))
    with pytest.raises(ValueError, match="7 voxels"):
        save_map(tmp_path / "m.npz", grid, np.zeros(7, np.uint8))
    assert os.listdir(tmp_path) == []
