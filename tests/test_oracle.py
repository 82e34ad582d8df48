"""The oracle (strategies/oracle.py), its tour (planning/tsp.py), the leaky tunnel end to end,
and ``distance_over_oracle`` in results.csv."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore import observable as ob
from opal_explore.config import Config, TspConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.metrics import curve_summary, distance_at_coverage
from opal_explore.evaluation.run import explore
from opal_explore.evaluation.store import RunRecord, SweepDefinition, results_table
from opal_explore.planning.tsp import greedy_tour, solve_open_tour, tour_cost
from opal_explore.strategies import oracle as oracle_mod
from opal_explore.strategies.registry import make_strategy
from opal_explore.world import load_scene
from shared_scenes import closet_room

pytestmark = pytest.mark.usefixtures("module_cache")  # the observable sets: computed once here


def test_open_tour_starts_at_the_start_beats_nearest_neighbour_and_falls_back():
    rng = np.random.default_rng(3)
    p = rng.uniform(0.0, 20.0, (40, 2))
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    tour = solve_open_tour(d, TspConfig(lkh_runs=2), timeout_s=30.0)
    assert tour.solver == "lkh" and sorted(tour.order) == list(range(1, 40))
    assert tour.cost <= tour_cost(d, greedy_tour(d, improve=False)) + 1e-9
    late = solve_open_tour(d, TspConfig(), timeout_s=1e-6)
    assert late.solver == "greedy" and late.fallback.startswith("TimeoutError: timeout")
    assert late.order == greedy_tour(d)


def test_oracle_is_registered_and_needs_the_ground_truth():
    oracle = make_strategy("oracle")
    assert oracle.name == "oracle" and oracle.reads_ground_truth
    with pytest.raises(OpalInputError, match="ground truth"):
        oracle.decide(None)  # type: ignore[arg-type]


def test_oracle_writes_the_same_run_folder_as_every_method(tmp_path, monkeypatch):
    monkeypatch.setenv("OPAL_CACHE_DIR", str(tmp_path / "cache"))  # the observable set: computed here
    scene = closet_room()
    cfg = Config()
    said: list[str] = []
    ro = explore(scene, "oracle", cfg, start_xyz=scene.starts[0], out=tmp_path / "o", say=said.append)
    assert said[0].startswith(f"observable set of {scene.name}: rendering ")
    assert said[1].startswith(f"observable set of {scene.name}: {ro.metrics.observable_voxels} voxels in ")
    assert said[2] == f"oracle: choosing viewpoints and a tour on the ground truth of {scene.name}"
    n_vp = ro.metrics.strategy["viewpoints"]
    assert said[3].startswith(f"oracle: {n_vp} viewpoints, planned cover ") and len(said) == 4
    said.clear()
    rn = explore(scene, "nearest", cfg, start_xyz=scene.starts[0], out=tmp_path / "n", say=said.append)
    assert said == []  # the same scene and settings: the set is cached, nothing to say
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(p.name for p in (tmp_path / "n").iterdir())
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["method"] == "oracle" and m["collisions"] == 0 and m["finished_reason"] == "tour_done"
    assert m["observable_set_definition"] == "camera-reach" and m["observable_set_version"] == ob.VERSION
    n_vp = m["strategy"]["viewpoints"]
    assert n_vp >= 1  # the solver the settings pick for that many nodes, with no fallback
    assert m["strategy"]["tour_solver"] == ("exact" if n_vp <= cfg.tsp.exact_max_nodes else cfg.tsp.solver)
    assert ro.metrics.coverage_pct >= 98.0
    assert ro.metrics.coverage_pct >= 100.0 * cfg.oracle.cover_fraction
    assert m["strategy"]["tour_mst_bound_m"] <= m["strategy"]["planned_tour_m"] + 1e-6
    assert ro.metrics.observable_voxels == rn.metrics.observable_voxels


@pytest.fixture(scope="module")
def tunnel_runs(module_cache):
    """oracle and nearest on the leaky tunnel, start 0, seed 0 (~20 s in all)."""
    scene = load_scene("leaky-tunnel")
    return scene, {m: explore(scene, m, Config(), start_index=0) for m in ("oracle", "nearest")}


def test_oracle_sees_the_observable_set_of_the_leaky_tunnel(tunnel_runs):
    """Its whole tour, no collision (how far it flies against the other methods: benchmarks/oracle.py)."""
    _, runs = tunnel_runs
    o = runs["oracle"].metrics.to_dict()
    assert o["coverage_pct"] >= 98.0 and o["collisions"] == 0 and o["finished_reason"] == "tour_done"
    assert o["coverage_pct"] >= 100.0 * Config().oracle.cover_fraction


def test_leaky_tunnel_full_flight_reports_what_it_saw_where_the_flood_did_not(tunnel_runs):
    scene, runs = tunnel_runs
    res = runs["nearest"]
    assert res.metrics.finished_reason == "no_reachable_frontier"  # flew it end to end
    assert res.metrics.coverage_pct >= 95.0
    known = res.omap.known_mask()
    old = ob.flood_observable_set(scene)
    assert 100.0 * (known & old).sum() / old.sum() < 60.0  # the old denominator: the whole box


def test_local_search_drops_the_viewpoint_the_others_already_see():
    # four viewpoints on a line at x = 1, 2, 3 and 10 m from a start at 0; voxels 0..29
    xs = {-1: 0.0, 0: 1.0, 1: 2.0, 2: 3.0, 3: 10.0}
    panos = {-1: np.zeros(0, dtype=np.int64), 0: np.arange(0, 10), 1: np.arange(5, 15),
             2: np.arange(10, 20), 3: np.arange(20, 30)}
    counts = np.zeros(30, dtype=np.int32)
    for v in panos.values():
        counts[v] += 1

    def dist(a: int, b: int) -> float:
        return abs(xs[a] - xs[b])

    order, seen, dropped = oracle_mod.drop_redundant([0, 1, 2, 3], dist, counts.copy(), panos, 30, 30.0, 2.0)
    assert (order, seen, dropped) == ([0, 2, 3], 30, 1)  # viewpoint 1 sees only what 0 and 2 see
    # a lower goal: then the far viewpoint goes too (10 voxels over a 7 m detour)
    order, seen, dropped = oracle_mod.drop_redundant([0, 1, 2, 3], dist, counts.copy(), panos, 30, 20.0, 2.0)
    assert (order, seen, dropped) == ([0, 2], 20, 2)


def test_insertion_costs_put_a_pose_where_the_tour_grows_least():
    # the tour start -> pose 0 (1 m); pose 1 lies 9 m beyond pose 0, pose 2 halfway between
    rows = np.array([[1.0, 10.0, 0.5], [0.0, 9.0, 0.5]])
    ins, where = oracle_mod.insertion_costs(rows, np.array([1.0]))
    assert ins.tolist() == [0.0, 9.0, 0.0] and where.tolist() == [1, 1, 0]


def _record(scene: str, method: str, run: int, d: list[float], c: list[float]) -> RunRecord:
    metrics = {"scene": scene, "method": method, "distance_m": d[-1], "coverage_pct": c[-1],
               "time_elapsed_s": 1.0, "time_exec_s": 1.0, "time_pan_s": 0.0, "time_compute_s": 0.0}
    return RunRecord(scene, method, run, "done", metrics=metrics, curve=curve_summary(d, c, d[-1]))


def test_distance_at_coverage_interpolates_the_first_crossing():
    d, c = [0.0, 10.0, 10.0, 30.0, 60.0], [0.0, 40.0, 50.0, 90.0, 99.0]
    assert distance_at_coverage(d, c, 45.0) == 10.0  # inside a pan's vertical step
    assert distance_at_coverage(d, c, 70.0) == 20.0
    assert distance_at_coverage(d, c, 96.0) == pytest.approx(50.0)
    assert distance_at_coverage(d, c, 0.0) == 0.0
    assert math.isnan(distance_at_coverage(d, c, 99.5))


def test_results_report_distance_over_oracle_at_the_oracles_final_coverage():
    oracle = ([0.0, 10.0, 20.0, 40.0, 45.0], [0.0, 50.0, 80.0, 96.0, 96.0])  # 96 % first at 40 m
    recs = [_record("a", "oracle", 0, *oracle),
            _record("a", "nearest", 0, [0.0, 20.0, 30.0, 60.0], [0.0, 60.0, 90.0, 99.0]),  # 96 % at 50 m
            _record("a", "nearest", 1, [0.0, 50.0], [0.0, 90.0]),  # never 96 %
            _record("b", "nearest", 0, [0.0, 30.0], [0.0, 90.0])]
    definition = SweepDefinition(config={}, scenes={}, methods=["oracle", "nearest"], runs=2)
    header, rows = results_table({r.key: r for r in recs}, definition)

    def col(name: str) -> dict:
        i = header.index(name)
        return {(r[header.index("scene")], r[header.index("method")], r[header.index("run")]): r[i] for r in rows}

    at, total = col("distance_over_oracle"), col("distance_total_over_oracle")
    assert at[("a", "oracle", 0)] == 1.0 and total[("a", "oracle", 0)] == 1.0
    assert at[("a", "nearest", 0)] == 1.25 and total[("a", "nearest", 0)] == round(60.0 / 45.0, 4)
    assert col("distance_at_oracle_coverage_m")[("a", "nearest", 0)] == 50.0
    assert col("oracle_coverage_pct")[("a", "nearest", 0)] == 96.0
    # start 1 has no oracle run: the scene's oracle runs; it never reached 96 %: no ratio at it
    assert at[("a", "nearest", 1)] == "" and total[("a", "nearest", 1)] == round(50.0 / 45.0, 4)
    assert at[("b", "nearest", 0)] == "" and total[("b", "nearest", 0)] == ""  # no oracle of that scene
    defn = header.index("observable_set_definition")
    assert all(r[defn] == "flood6" for r in rows)  # metrics.json without the field: the old flood


def test_report_lists_distance_over_oracle_at_equal_coverage_per_map_and_method():
    from pathlib import Path

    from opal_explore.evaluation.report import Results, oracle_section
    from opal_explore.evaluation.store import SceneEntry

    def row(method: str, run: int, at: str, total: str) -> dict:
        return {"scene": "a", "method": method, "run": str(run), "status": "done",
                "distance_over_oracle": at, "distance_total_over_oracle": total}

    rows = [row("oracle", 0, "1.0", "1.0"), row("nearest", 0, "1.25", "1.5"), row("nearest", 1, "", "1.1")]
    scenes = {"a": SceneEntry("a", "a", "", [[0.0, 0.0, 0.0]] * 25)}
    md = oracle_section(Results(Path("."), SweepDefinition({}, scenes, ["oracle", "nearest"], 2), rows))
    assert "| a | oracle | 1.000 | 1 / 1 | 1.000 |" in md
    assert "| a | nearest | 1.250 | 1 / 2 | 1.300 |" in md
    no_oracle = [{**r, "distance_over_oracle": "", "distance_total_over_oracle": ""} for r in rows]
    assert oracle_section(Results(Path("."), SweepDefinition({}, scenes, ["oracle", "nearest"], 2), no_oracle)) == ""


def test_arrival_yaw_is_the_direction_of_the_last_points_and_falls_back_when_vertical():
    path = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 3.0, 1.0]])
    assert oracle_mod.arrival_yaw(path, 0.3, 4) == pytest.approx(math.atan2(3.0, 0.0))  # from path[1] on
    assert oracle_mod.arrival_yaw(path, 0.3, 5) == pytest.approx(math.atan2(3.0, 1.0))  # from path[0] on
    up = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]])
    assert oracle_mod.arrival_yaw(up, 0.3, 4) == 0.3


def test_a_cut_leg_faces_the_set_number_of_points_further_along_its_path():
    path = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 1.0, 1.0], [2.0, 3.0, 1.0]])
    assert oracle_mod.ahead_yaw(path, 1, 1, 0.3) == pytest.approx(0.0)
    assert oracle_mod.ahead_yaw(path, 1, 3, 0.3) == pytest.approx(math.atan2(3.0, 1.0))
    assert oracle_mod.ahead_yaw(path, 1, 9, 0.3) == pytest.approx(math.atan2(3.0, 1.0))  # at most the end
    assert oracle_mod.ahead_yaw(path, 4, 3, 0.3) == 0.3  # at the end: nowhere further


def test_leg_frames_follow_the_missions_trajectory_and_turn_the_yaw_over_the_leg():
    cfg = Config()
    line = np.array([[0.0, 0.0, 1.0], [4.0, 0.0, 1.0]])
    pts, yaws = oracle_mod.leg_frames(line, 0.0, 0.0, cfg, 0.3)
    assert len(pts) >= 4 and np.all(np.diff(pts[:, 0]) > 0) and np.allclose(pts[:, 1:], [0.0, 1.0])
    assert np.allclose(yaws, 0.0)  # no turn: the camera keeps facing along the leg
    turned, tyaws = oracle_mod.leg_frames(line, 0.0, 0.9 * math.pi, cfg, 0.3)
    assert len(turned) > len(pts)  # the leg is slowed to last as long as its turn
    assert np.all(np.diff(tyaws) >= -1e-9) and tyaws[0] > 0.0 and tyaws[-1] == pytest.approx(0.9 * math.pi, abs=0.05)
    assert oracle_mod.leg_frames(line[:1], 0.0, 1.0, cfg, 0.3)[0].shape == (0, 3)


def _plan_stub(dist: np.ndarray, panos: dict, goal: float, gains: np.ndarray):
    """A _FlightPlan over poses with path lengths ``dist`` (row/column 0: the start, pose i at
    i + 1), pans ``panos`` (pose -> voxel indices) and no leg sight."""
    from types import SimpleNamespace

    plan = object.__new__(oracle_mod._FlightPlan)
    plan.oc = replace(Config().oracle, swap_tries=8, swap_min_saving_m=0.2, keep_tried_panoramas=True)
    plan.goal, plan.panos, plan.blind = goal, dict(panos), set()
    plan.obs = SimpleNamespace(gains=gains, positions=np.zeros((len(gains), 3)))
    plan.lengths = SimpleNamespace(start_row=dist[0, 1:],
                                   rows=lambda idx: np.stack([dist[i + 1, 1:] for i in idx]))
    plan.truth = SimpleNamespace(grid=SimpleNamespace(size=32))
    plan._slot = np.zeros(32, dtype=np.int64)
    plan.leg_sight = lambda p, a, b: np.zeros(0, dtype=np.int64)
    return plan


def test_swap_moves_a_viewpoint_to_a_nearer_pose_that_sees_as_much():
    # poses on a line at x = 5 (pose 0), 2 (pose 1) and 2.5 (pose 2); the start at 0
    x = np.array([0.0, 5.0, 2.0, 2.5])
    dist = np.abs(x[:, None] - x[None, :])
    panos = {-1: np.arange(20, 24), 0: np.arange(0, 10), 1: np.arange(0, 10), 2: np.arange(0, 5)}
    plan = _plan_stub(dist, panos, 14.0, np.array([10, 10, 5]))
    counts = np.zeros(32, dtype=np.int32)
    for i in (-1, 0):
        counts[panos[i]] += 1
    order, seen, moves = plan.swap_viewpoints([0], counts, 14)
    assert (order, seen, moves) == ([1], 14, 1)  # 3 m nearer, the same sight; pose 2 sees too little
    assert counts[:10].tolist() == [1] * 10 and counts[20:24].tolist() == [1] * 4
    order, seen, moves = plan.swap_viewpoints([1], counts, 14)
    assert (order, seen, moves) == ([1], 14, 0)  # nothing nearer sees it all


def test_a_pose_the_graph_joins_to_too_few_others_also_gets_a_grid_row():
    """oracle.graph_joined_share: pose 0's graph row reaches 2 of the 3 poses; below that share
    it stays, above it the grid Dijkstra's row (here 7 m to every pose) fills its gap."""
    from scipy.sparse import csr_matrix

    def lengths(share: float):
        pl = object.__new__(oracle_mod.PathLengths)
        pl.graph = csr_matrix(np.array([[0.0, 2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
        pl.positions, pl.joined_share, pl._rows, pl.n_grid = np.zeros((3, 3)), share, {}, 0
        pl._grid_row = lambda p: np.full(3, 7.0)
        return pl

    kept = lengths(0.6)
    assert kept.rows([0])[0].tolist() == [0.0, 2.0, math.inf]
    filled = lengths(0.7)
    assert filled.rows([0])[0].tolist() == [0.0, 2.0, 7.0]
    with pytest.raises(OpalInputError, match="oracle.graph_joined_share"):
        make_config(sets=["oracle.graph_joined_share=1.5"])


def test_distinct_keeps_each_voxel_once():
    plan = _plan_stub(np.zeros((2, 2)), {}, 0.0, np.zeros(1, dtype=np.int64))
    assert sorted(plan.distinct(np.array([5, 3, 5, 7, 3, 3])).tolist()) == [3, 5, 7]


def test_simulated_flight_leaves_out_a_viewpoint_whose_clearance_it_has_not_seen():
    plan = _plan_stub(np.zeros((3, 3)), {-1: np.array([0, 1, 2]), 0: np.array([3, 4]), 1: np.array([5, 6])},
                      0.0, np.array([2, 2]))
    balls = {0: np.array([1, 2]), 1: np.array([7])}
    plan.ball_of = lambda i: balls[i]
    counts, seen = plan.simulate([0, 1])
    assert seen == 5 and plan.blind == {1} and counts[5:7].tolist() == [0, 0]


@pytest.mark.parametrize("name", ["stop_cost_m", "second_stop_cost_m", "third_stop_cost_m"])
def test_a_negative_stop_cost_of_any_of_the_three_searches_is_refused(name):
    with pytest.raises(OpalInputError, match=f"oracle.{name} must not be negative"):
        make_config(sets=[f"oracle.{name}=-1"])
    assert getattr(make_config(sets=[f"oracle.{name}=3"]).oracle, name) == 3.0
