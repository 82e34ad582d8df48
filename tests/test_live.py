"""Watching a run with rerun: an .rrd that rerun's own reader loads back, and a replay of the run
folder with the same decision events (viz/rerun_log.py, opal explore --rrd, opal replay)."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import pytest

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from opal_explore.cli import main  # noqa: E402

SHORT = ["--scene", "office-small", "--method", "opal-nfp@10", "--set", "sim.max_distance_m=4",
         "--quiet"]
TILED = ("/world/map/occupied", "/world/map/ceiling", "/world/frontiers", "/world/trace")
LIVE_PATHS = {"/world/map/occupied", "/world/map/ceiling", "/world/frontiers", "/world/viewpoints", "/world/drone",
              "/world/drone/camera", "/world/drone/camera/depth", "/world/drone/camera/rgb",
              "/world/trace", "/world/plan", "/world/pans", "/world/decision/vicinity",
              "/world/decision/frontiers", "/world/decision/candidates", "/world/decision/chosen",
              "/decisions", "/slab", "/plots/coverage"}
REPLAY_PATHS = {"/world/map/occupied", "/world/drone", "/world/drone/camera", "/world/drone/camera/depth",
                "/world/drone/camera/rgb", "/world/trace", "/world/plan", "/world/pans", "/world/viewpoints",
                "/world/decision/vicinity", "/world/decision/frontiers", "/world/decision/candidates",
                "/world/decision/chosen", "/decisions", "/plots/coverage"}


def rows_by_entity(rrd: Path) -> Counter:
    """Rows per entity path; tiled entities (world/map/occupied/<i>_<j>, world/trace/<k>, ...)
    count as one."""
    rows: Counter = Counter()
    for chunk in RrdReader(rrd).stream():
        path = chunk.entity_path
        for tiled in TILED:
            if path.startswith(tiled + "/"):
                path = tiled
        rows[path] += chunk.num_rows
    return rows


def decision_texts(rrd: Path) -> list[tuple[float, str]]:
    out = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/decisions":
            rb = chunk.to_record_batch()
            times = rb.column("sim_time").to_pylist()
            for t, text in zip(times, rb.column("TextLog:text").to_pylist(), strict=True):
                out.append((t, text[0]))
    return sorted(out)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("live")
    run, rrd = tmp / "run", tmp / "run.rrd"
    assert main(["explore", *SHORT, "--out", str(run), "--rrd", str(rrd), "--log-every", "5"]) == 0
    return run, rrd


def test_recording_holds_the_entities_and_one_event_per_decision(recorded):
    run, rrd = recorded
    rows = rows_by_entity(rrd)
    assert LIVE_PATHS <= set(rows), LIVE_PATHS - set(rows)
    n_decisions = len((run / "decisions.jsonl").read_text().splitlines())
    assert n_decisions >= 2
    assert rows["/decisions"] == n_decisions
    assert rows["/world/decision/candidates"] == n_decisions
    n_frames = len((run / "trajectory.csv").read_text().splitlines()) - 1
    assert rows["/world/drone"] == n_frames  # the pose every frame
    assert rows["/world/map/occupied"] > 0


def test_replay_of_the_run_folder_gives_the_same_decision_events(recorded, tmp_path, capsys):
    run, rrd = recorded
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(run), "--rrd", str(out)]) == 0
    rows = rows_by_entity(out)
    assert REPLAY_PATHS <= set(rows), REPLAY_PATHS - set(rows)
    live, replayed = decision_texts(rrd), decision_texts(out)
    assert len(replayed) == len((run / "decisions.jsonl").read_text().splitlines())
    assert replayed == live  # same text at the same simulated time
    n_frames = len((run / "trajectory.csv").read_text().splitlines()) - 1
    assert rows["/world/drone"] == n_frames


def test_without_rerun_one_line_names_the_extra_and_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)
    code = main(["explore", *SHORT, "--out", str(tmp_path / "r"), "--rrd", str(tmp_path / "r.rrd")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "pip install 'opal-explore[viz]'" in err[0]
    assert not (tmp_path / "r").exists()


def test_replay_of_a_folder_that_is_no_run_exits_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path), "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert "not a run folder" in capsys.readouterr().err
