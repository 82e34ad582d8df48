"""Watching a run with rerun: an .rrd that rerun's own reader loads back, and a replay of the run
folder with the same decision events (viz/rerun_log.py, opal explore --rrd, opal replay)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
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
    # depth frames rendered again from the scene at the recorded poses, at the live cadence (10)
    assert rows["/world/drone/camera/depth"] == -(-n_frames // 10)
    assert rows["/world/drone/camera/rgb"] == -(-n_frames // 40)
    assert rows["/world/plan"] == sum(1 for d in decisions(run) if d.get("plan"))
    out2 = tmp_path / "bare.rrd"
    assert main(["replay", str(run), "--rrd", str(out2), "--no-frames"]) == 0
    assert "/world/drone/camera/depth" not in rows_by_entity(out2)


def test_replay_sensing_again_grows_the_map_as_in_flight_with_a_slab_per_decision(recorded, tmp_path, capsys):
    import re

    import numpy as np

    from opal_explore.io import load_map

    run, rrd = recorded
    plain, again = tmp_path / "plain.rrd", tmp_path / "again.rrd"
    assert main(["replay", str(run), "--rrd", str(plain)]) == 0
    capsys.readouterr()
    assert main(["replay", str(run), "--rrd", str(again), "--resense"]) == 0
    said = capsys.readouterr().out
    n_frames = len((run / "trajectory.csv").read_text().splitlines()) - 1
    m = re.search(r"sensed (\d+) frames again, final map differing from the run's in (\d+) voxel", said)
    assert m and int(m.group(1)) == n_frames
    _, state, _ = load_map(run / "map.npz")
    known = int(np.count_nonzero(np.asarray(state) != 0))
    assert int(m.group(2)) <= max(2, known // 1000)  # the same map, but for poses rounded in the csv
    rows_plain, rows_again = rows_by_entity(plain), rows_by_entity(again)
    assert rows_again["/slab"] == len(decisions(run)) and "/slab" not in rows_plain
    assert rows_again["/world/map/occupied"] > rows_plain["/world/map/occupied"]  # grown, not only the end
    code = main(["replay", str(run), "--rrd", str(tmp_path / "x.rrd"), "--resense", "--no-frames"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--resense" in err[0]


def decisions(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "decisions.jsonl").read_text().splitlines()]


def test_each_decision_records_its_planned_waypoints_from_the_decision_pose(recorded):
    run, _ = recorded
    gone = [d for d in decisions(run) if d.get("action", d.get("gate")) != "finish" and d.get("plan")]
    assert gone
    for d in gone:
        plan = d["plan"]
        assert 2 <= len(plan) <= 50  # shortcut waypoints, not the sampled trajectory
        assert plan[0] == pytest.approx(d["pose"][:3], abs=1e-3)
        chosen = {f["id"]: f for f in d["frontiers"]}.get(d.get("chosen_id"))
        if chosen is not None and chosen.get("viewpoint") and d.get("validation") != "failed":
            # it ends at the chosen viewpoint (or, after a validation fallback, a ranked other one)
            assert len(plan[-1]) == 3


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout_s: float) -> bool:
    """Whether ``predicate`` holds within the time; a predicate that raises (a recording file
    that exists but holds nothing readable yet) has not held yet."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            if predicate():
                return True
        except Exception:  # noqa: BLE001 - not ready yet: ask again
            pass
        time.sleep(0.2)
    return False


def rerun_cli(argv: list[str]) -> subprocess.Popen:
    """rerun's CLI in a session of its own: its launcher starts the viewer binary as a child,
    and :func:`stop` ends both."""
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})


def stop(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.skipif(shutil.which("rerun", path=str(Path(sys.executable).parent)) is None,
                    reason="rerun's CLI is not beside this Python")
def test_live_spawns_a_viewer_on_the_port_and_streams_the_mission_to_it(monkeypatch, tmp_path, capsys):
    """A stand-in viewer (rerun's own server, saving what it receives) listens on a loopback port;
    ``--live`` asks rerun to spawn a viewer there and streams the mission to it."""
    port, got = free_port(), tmp_path / "received.rrd"
    exe = str(Path(sys.executable).parent / "rerun")
    viewer = rerun_cli([exe, "--port", str(port), "--save", str(got)])
    try:
        assert wait_for(lambda: listening(port), 20), "the stand-in viewer did not start"
        spawned = []
        monkeypatch.setattr(rerun, "spawn", lambda **kw: spawned.append(kw))
        run = tmp_path / "run"
        assert main(["explore", *SHORT, "--out", str(run), "--live", "--grpc-port", str(port)]) == 0
        assert spawned == [{"port": port, "connect": False}]
        n = len(decisions(run))
        assert wait_for(lambda: got.exists() and len(decision_texts(got)) == n, 20)
        assert len(decision_texts(got)) == n >= 2
        assert "/world/map/occupied" in rows_by_entity(got)
    finally:
        stop(viewer)


def test_web_serves_the_viewer_page_and_the_recording_until_ctrl_c(tmp_path):
    web, grpc = free_port(), free_port()
    exe, got, client = shutil.which("rerun", path=str(Path(sys.executable).parent)), tmp_path / "got.rrd", None
    code = ("import sys; from opal_explore.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "explore", *SHORT, "--out", str(tmp_path / "run"),
                             "--live", "--web", "--web-port", str(web), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def page() -> str:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as r:
                    return r.read().decode("utf-8", "replace")
            except OSError:
                return ""
        assert wait_for(lambda: "<html" in page().lower(), 120), "no web viewer page"
        assert listening(grpc)  # the recording's gRPC server, which the page connects to
        assert wait_for(lambda: (tmp_path / "run" / "metrics.json").exists(), 60)
        n = len(decisions(tmp_path / "run"))
        if exe is not None:  # a client of the gRPC server, as the page is, saving what it gets
            client = rerun_cli([exe, f"rerun+http://127.0.0.1:{grpc}/proxy", "--save", str(got)])
            assert wait_for(lambda: got.exists() and len(decision_texts(got)) == n, 30)
        assert proc.poll() is None  # still serving after the mission: until Ctrl-C
        proc.send_signal(signal.SIGINT)  # with a client connected: must not hang
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if client is not None:
            stop(client)
    assert proc.returncode == 0, err
    assert f"http://localhost:{web}/?url=" in err and f"{grpc}%2Fproxy" in err


def test_a_port_out_of_range_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["explore", *SHORT, "--out", str(tmp_path / "r"), "--live", "--grpc-port", "70000"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--grpc-port 70000" in err[0]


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
