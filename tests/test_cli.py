"""The ``opal`` command: bad input gives one line and exit code 2, and writes nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from opal_explore.cli import main
from shared_scenes import scene_yaml


def run_cli(args, capsys):
    code = main(args)
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scene", "office-small", "--method", "opal-zz@3"], "unknown method"),
        (["--scene", "no/such/scene.yaml"], "no/such/scene.yaml"),
        (["--scene", "office-small", "--set", "vehicle.v_max=3"], "vehicle.v_max"),
        (["--scene", "office-small", "--set", "vehicle.v_max_mps=fast"], "vehicle.v_max_mps"),
        (["--scene", "office-small", "--set", "camera.max_range_m=-1"], "camera.max_range_m"),
        (["--scene", "office-small", "--profile", "falcon-moon"], "falcon-moon"),
        (["--scene", "office-small", "--start-xyz", "100,0,1"], "start"),
        (["--scene", "office-small", "--start-xyz", "1,2"], "--start-xyz"),
        (["--scene", "not-a-builtin"], "not-a-builtin"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, needle):
    out = tmp_path / "run"
    code, err = run_cli(["explore", *args, "--out", str(out), "--quiet"], capsys)
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("opal: error:") and needle in lines[0]
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_start_inside_an_obstacle_is_refused(tmp_path, capsys):
    # complex_office: the outer wall runs along x = 15 (inside the bounds' edge)
    code, err = run_cli(["explore", "--scene", str(scene_yaml("complex_office")), "--start-xyz", "0,0,0.02",
                         "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert code == 2 and err == "opal: error: start (0.00, 0.00, 0.02) is inside an obstacle\n"


IDENTITY = "world_from_source: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"


@pytest.mark.parametrize(("lines", "says"), [
    ("", "missing key 'world_from_source'"),  # the keys are checked in the file's reading order
    (IDENTITY, "missing key 'bounds'"),
    (IDENTITY + "bounds: {min: [0, 0, 0], max: [1, 1, 1]}\n", "source file {folder}/missing.stl does not exist"),
])
def test_bad_scene_yaml_names_what_is_wrong(tmp_path, capsys, lines, says):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsource: missing.stl\n" + lines)
    code, err = run_cli(["explore", "--scene", str(bad), "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert code == 2
    assert err == f"opal: error: scene YAML {bad}: {says.format(folder=tmp_path)}\n"


def test_help_explains_methods():
    out = subprocess.run([sys.executable, "-m", "opal_explore.cli", "explore", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "opal-nfp@R" in out and "--set" in out and "--start" in out


def test_scenes_list_names_the_builtins(capsys):
    assert main(["scenes", "list"]) == 0
    out = capsys.readouterr().out
    assert "office-small" in out and "two-storey" in out


def _slot_cell_scene(folder, slot_m: float | None):
    """A 4 x 4 x 2.4 m room holding a 0.6 m cell (4 cm walls) around the start (0.05, 0.05, 1.05):
    with a ``slot_m`` square slot in its +x wall, or sealed (None). No listed start."""
    import numpy as np
    import trimesh

    def slab(lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation((lo + hi) / 2)
        return b

    room = trimesh.creation.box(extents=(4.0, 4.0, 2.4))
    room.apply_translation((0, 0, 1.2))
    c0, c1, t, z0, z1 = -0.25, 0.35, 0.04, 0.75, 1.35
    parts = [room, slab((c0 - t, c0 - t, z0 - t), (c1 + t, c1 + t, z0)),
             slab((c0 - t, c0 - t, z1), (c1 + t, c1 + t, z1 + t)), slab((c0 - t, c0 - t, z0), (c0, c1 + t, z1)),
             slab((c0 - t, c0 - t, z0), (c1 + t, c0, z1)), slab((c0 - t, c1, z0), (c1 + t, c1 + t, z1))]
    if slot_m is None:
        parts.append(slab((c1, c0, z0), (c1 + t, c1, z1)))
    else:  # the +x wall around a square slot centred on the start's y and z
        y0, y1, s0, s1 = 0.05 - slot_m / 2, 0.05 + slot_m / 2, 1.05 - slot_m / 2, 1.05 + slot_m / 2
        parts += [slab((c1, c0, z0), (c1 + t, y0, z1)), slab((c1, y1, z0), (c1 + t, c1, z1)),
                  slab((c1, y0, z0), (c1 + t, y1, s0)), slab((c1, y0, s1), (c1 + t, y1, z1))]
    trimesh.util.concatenate(parts).export(folder / "cell.obj")
    scene = folder / "cell.yaml"
    scene.write_text("name: cell\nsource: cell.obj\n"
                     "world_from_source: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
                     "bounds: {min: [-2.0, -2.0, 0.0], max: [2.0, 2.0, 2.4]}\n")
    return scene


@pytest.mark.parametrize(("slot_m", "needle"), [(0.2, "is boxed in"), (None, "closed-off pocket")])
@pytest.mark.parametrize("method", ["opal-nfp@10", "oracle"])
def test_a_scene_file_with_a_boxed_in_start_is_one_line_and_exit_2(tmp_path, capsys, slot_m, needle, method):
    """A 0.2 m slot joins the cell's free space to the room, but no position keeping the 0.3 m
    clearance is reachable from the start: the observable set refuses it. Sealed, the start
    check refuses it first (a pocket)."""
    scene = _slot_cell_scene(tmp_path, slot_m)
    out = tmp_path / "run"
    code, err = run_cli(["explore", "--scene", str(scene), "--start-xyz", "0.05,0.05,1.05", "--method", method,
                         "--out", str(out), "--quiet"], capsys)
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("opal: error:") and needle in lines[0]
    assert "(0.05, 0.05, 1.05)" in lines[0] and "Traceback" not in err
    assert not out.exists()


def test_the_oracle_finding_no_viewpoint_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    """No sampled pose to choose viewpoints from (a definition that samples none: the real one
    refuses a boxed-in start before): the oracle says so in one line, exit 2, no run folder."""
    import dataclasses

    import numpy as np

    from opal_explore import observable as ob

    real = ob.compute_observable

    def no_poses(scene, cfg, start, say=None):
        obs = real(scene, cfg, start)  # (computed silently: the one line is the error's)
        return dataclasses.replace(obs, positions=np.zeros((0, 3)), gains=np.zeros(0, dtype=obs.gains.dtype))

    monkeypatch.setattr(ob, "compute_observable", no_poses)
    out = tmp_path / "run"
    code, err = run_cli(["explore", "--scene", "office-small", "--method", "oracle", "--out", str(out), "--quiet"],
                        capsys)
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert code == 2 and len(lines) == 1 and "the oracle finds no viewpoint" in lines[0]
    assert not out.exists()
