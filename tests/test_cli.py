"""The ``opal`` command: bad input gives one line and exit code 2, and writes nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from opal_explore.cli import main
from shared_scenes import SHARED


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
    code, err = run_cli(["explore", "--scene", str(SHARED / "complex_office.yaml"), "--start-xyz", "0,0,0.02",
                         "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert code == 2 and "start" in err and "Traceback" not in err


def test_bad_scene_yaml_names_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsource: missing.stl\n")
    code, err = run_cli(["explore", "--scene", str(bad), "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert code == 2 and ("bounds" in err or "world_from_source" in err or "missing.stl" in err)


def test_help_explains_methods():
    out = subprocess.run([sys.executable, "-m", "opal_explore.cli", "explore", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "opal-nfp@R" in out and "--set" in out and "--start" in out


def test_scenes_list_names_the_builtins(capsys):
    assert main(["scenes", "list"]) == 0
    out = capsys.readouterr().out
    assert "office-small" in out and "two-storey" in out
