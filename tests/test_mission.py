"""End-to-end missions: the whole stack on office-small and complex_office."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.config import Config
from opal_explore.run_folder import write_run
from opal_explore.sim.mission import STATE_CODES, Mission, MissionResult
from opal_explore.sim.mission_metrics import MissionMetrics
from opal_explore.strategies.registry import make_strategy
from opal_explore.world import load_scene
from opal_explore.world.starts import scene_starts
from shared_scenes import scene_yaml


def fly(scene, method: str, seed: int = 0, start_index: int = 0, cfg: Config | None = None):
    cfg = cfg or Config()
    start = scene_starts(scene, n=max(25, start_index + 1), seed=0)[start_index]
    m = Mission(scene=scene, cfg=cfg, strategy=make_strategy(method), start_xyz=np.asarray(start, float),
                seed=seed, start_index=start_index, method=method)
    return m, m.run()


@pytest.fixture(scope="module")
def nfp_run(office_small):
    return fly(office_small, "opal-nfp@10")


def test_opal_nfp_explores_office_small(nfp_run):
    _, r = nfp_run
    m = r.metrics.to_dict()
    assert m["coverage_pct"] >= 95.0
    assert m["collisions"] == 0
    assert m["finished_reason"] == "no_reachable_frontier"
    assert m["pans"] >= 1 and m["pans"] == sum(d["pan"] for d in r.decisions)
    assert m["time_pan_s"] == pytest.approx(5.0 * m["pans"], rel=0.02)  # 360 deg at 90 deg/s, 90 deg/s^2


def check_time_accounting(r: MissionResult) -> None:
    """T_elapsed = T_exec + T_pan + T_compute (the paper's Sec. IV-D), witnessed apart from the
    mission's clock: by the camera, which takes a frame every 1 / rate_hz s of motion (frame k,
    the start's being 0, after k / rate_hz s of flight and pans), and by the decisions' records.
    Whatever a frame's time stamp holds beyond its motion is hovering: it starts at 0, never
    shrinks, grows only across decisions taken at rest, and by at least their recorded time."""
    m, traj = r.metrics.to_dict(), r.trajectory
    frame_s = 1.0 / Config().camera.rate_hz
    n = len(traj)
    assert n == m["frames"] == len(r.curve)
    motion = m["time_exec_s"] + m["time_pan_s"]
    assert (n - 1) * frame_s - 1e-3 <= motion < n * frame_s + 1e-3  # no motion lost, none counted twice
    pan_frames = int((traj[:, 5] == STATE_CODES["pan"]).sum())
    assert m["time_pan_s"] == pytest.approx(pan_frames * frame_s, abs=m["pans"] * frame_s + 1e-3)
    hover = traj[:, 0] - np.arange(n) * frame_s
    rises = np.diff(hover)
    assert hover[0] == 0.0 and rises.min() >= -1e-6
    # planning in flight overlaps the motion: the stamps rise past the motion only at rest
    assert int((rises > 1e-6).sum()) <= m["decision_epochs"] + m["in_flight_stops"]
    at_rest = [d for d in r.decisions if not d.get("in_flight")]
    assert len(at_rest) <= m["decision_epochs"]
    waited = sum(d["compute_ms"] for d in at_rest) / 1000.0
    assert waited > 0 and m["time_compute_s"] >= waited - 1e-3  # every decision at rest is waited for
    last = traj[-1, 0]
    after = sum(d["compute_ms"] for d in at_rest if d["t"] >= round(last, 4)) / 1000.0
    assert m["time_compute_s"] == pytest.approx(hover[-1] + after, abs=0.01)  # the last frame, then the last decisions
    assert m["time_elapsed_s"] == pytest.approx(last + (motion - (n - 1) * frame_s) + after, abs=0.01)


def test_elapsed_time_is_the_motion_the_frames_witness_plus_the_hovering_for_decisions(nfp_run):
    check_time_accounting(nfp_run[1])
    assert nfp_run[1].metrics.time_onboard_s > 0


def test_curve_is_monotone_and_ends_at_the_final_coverage(nfp_run):
    _, r = nfp_run
    c = r.curve
    assert len(c) == r.metrics.frames
    assert np.all(np.diff(c[:, 0]) >= -1e-9) and np.all(np.diff(c[:, 1]) >= -1e-9)
    assert np.all(np.diff(c[:, 2]) >= -1e-9)
    assert c[-1, 2] == pytest.approx(r.metrics.coverage_pct, abs=1e-3)
    assert c[-1, 0] == pytest.approx(r.metrics.distance_m, abs=0.5)


def test_executed_motion_respects_the_vehicle_limits(nfp_run):
    mission, r = nfp_run
    traj = r.trajectory
    cfg = Config()
    dt = np.diff(traj[:, 0])
    moving = dt > 1e-6
    speed = np.linalg.norm(np.diff(traj[:, 1:4], axis=0), axis=1)[moving] / dt[moving]
    # frames are 0.1 s of motion apart; compute time in between only lowers the apparent speed
    assert speed.max() <= cfg.vehicle.v_max_mps * 1.01
    yaw_rate = np.abs(np.diff(np.unwrap(traj[:, 4])))[moving] / dt[moving]
    assert yaw_rate.max() <= math.radians(cfg.vehicle.yaw_rate_max_dps) * 1.01


def test_decisions_record_the_evidence(nfp_run):
    _, r = nfp_run
    keys = {"t", "pose", "method", "r_v", "frontiers", "vicinity_ids_before_pan", "vicinity_ids", "gate",
            "pan", "selector", "chosen_id", "tree_node", "parent_node"}
    for d in r.decisions:
        assert keys <= d.keys()
        assert d["r_v"] == 10.0
        assert -math.pi <= d["pose"][3] < math.pi  # wrapped, like the viewpoints' yaws
        ids = {f["id"] for f in d["frontiers"]}
        assert set(d["vicinity_ids"]) <= ids
        for f in d["frontiers"]:
            if f["id"] in d["vicinity_ids"]:
                assert f["admissible"] is True and f["cost"] is not None
                assert math.dist(f["average"], d["pose"][:3]) <= 10.0 + 2e-3  # both rounded to 1 mm or finer
        if d["gate"] == "branch" and not d["vicinity_ids"]:  # the pan left V empty: recovery or finish
            assert d["pan"] is True and (d["recovery_to"] is not None or d["chosen_id"] is None)
        elif d["gate"] == "branch":
            assert d["pan"] is True and d["chosen_id"] in d["vicinity_ids"]
            costs = {f["id"]: f["cost"] for f in d["frontiers"] if f["id"] in d["vicinity_ids"]}
            assert costs[d["chosen_id"]] == min(costs.values())  # NFP: lowest planner cost in V
        if d["gate"] == "go":
            assert d["pan"] is False and len(d["vicinity_ids"]) == 1


@pytest.fixture(scope="module")
def nearest_run(office_small):
    return fly(office_small, "nearest")


def test_nf_never_pans_and_the_same_seed_repeats_the_trajectory(office_small, nearest_run):
    _, a = nearest_run
    assert a.metrics.pans == 0 and a.metrics.time_pan_s == 0.0
    assert all(not d["pan"] for d in a.decisions)
    assert a.metrics.coverage_pct >= 95.0 and a.metrics.collisions == 0
    cfg = Config()
    half = 0.5 * a.metrics.distance_m  # the same seed again, for half the flight: the same path
    _, b = fly(office_small, "nearest", cfg=replace(cfg, sim=replace(cfg.sim, max_distance_m=half)))
    assert half <= b.metrics.distance_m < a.metrics.distance_m and len(b.decisions) >= 5
    n = len(b.trajectory) - 1  # the last frame is where the distance cap stopped it
    np.testing.assert_array_equal(a.trajectory[:n, 1:], b.trajectory[:n, 1:])
    assert [d["chosen_id"] for d in b.decisions] == [d["chosen_id"] for d in a.decisions[:len(b.decisions)]]


def test_run_folder_holds_every_file(tmp_path, office_small, nfp_run):
    mission, r = nfp_run
    out = write_run(tmp_path / "run", r, office_small, mission.cfg)
    names = {p.name for p in out.iterdir()}
    assert {"metrics.json", "curve.csv", "trajectory.csv", "decisions.jsonl", "map.npz", "topdown.png",
            "config.yaml"} <= names
    text = (out / "metrics.json").read_text()
    m = json.loads(text)
    for k in ("scene", "method", "start_index", "start_xyz", "seed", "coverage_pct", "observable_voxels",
              "distance_m", "time_elapsed_s", "time_exec_s", "time_pan_s", "time_compute_s", "time_onboard_s",
              "pans", "branch_points", "recoveries", "collisions", "finished_reason", "wall_s"):
        assert k in m
    # the typed record holds every key of the file, and writes it back byte for byte
    assert json.dumps(MissionMetrics(**m).to_dict(), indent=2) + "\n" == text
    assert m["distance_m"] == r.metrics.distance_m and m["pans"] == r.metrics.pans
    header = (out / "curve.csv").read_text().splitlines()[0]
    assert header == "distance_m,time_s,coverage_pct"
    lines = (out / "decisions.jsonl").read_text().splitlines()
    assert len(lines) == len(r.decisions) and json.loads(lines[0])["method"] == "opal-nfp@10"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_opal_nfp_explores_complex_office():
    """The first 50 m on FALCON's office (a mesh scene): the whole flight, >= 95 %, is
    benchmarks/acceptance.py's (45 s, too long for the suite)."""
    scene = load_scene(scene_yaml("complex_office"))
    cfg = Config()
    mission, r = fly(scene, "opal-nfp@10", cfg=replace(cfg, sim=replace(cfg.sim, max_distance_m=50.0)))
    m = r.metrics.to_dict()
    assert m["coverage_pct"] >= 25.0 and m["pans"] >= 10 and 49.0 <= m["distance_m"] <= 51.0
    assert m["collisions"] == 0
    check_time_accounting(r)
