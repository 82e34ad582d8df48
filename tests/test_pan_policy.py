"""OPAL's pan policies (``opal.pan_policy``, decision/pan_policy.py): what each one turns, skips
and records, on hand-made maps and on office-small; the yaw sweeps within the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fakes import FakeFinder, open_map
from opal_explore.belief import Belief, YawSweep
from opal_explore.cli import main
from opal_explore.config import PAN_POLICIES, Config, make_config
from opal_explore.decision.pan_policy import gate, plan_partial, sectors, sweep_plan
from opal_explore.decision.vicinity import evaluate_frontiers, vicinity_set
from opal_explore.errors import OpalInputError
from opal_explore.frontiers.finder import Frontier
from opal_explore.frontiers.viewpoints import Viewpoint
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.planning.trajectory import (
    continue_trajectory,
    lead_point,
    pan_trajectory,
    sweep_trajectory,
    time_parametrize,
)
from opal_explore.planning.yaw_profile import yaw_limits
from opal_explore.sim.mission import STATE_CODES, Mission
from opal_explore.strategies.registry import canonical_method, make_strategy
from opal_explore.world.starts import scene_starts

GRID = GridSpec.from_bounds((-8, -8, 0), (8, 8, 2), 0.1)
HERE = np.array([0.05, 0.05, 1.05])  # a voxel centre
# office-small, start 0, seed 0, opal-nfp@10 as main flew it before the pan policies (Mission.distance_m)
FULL_DISTANCE_M = 55.89522805099846


class StraightField:
    """Path length = straight-line distance from the start (every voxel reachable)."""

    def __init__(self, start):
        self.start = np.asarray(start, dtype=float)

    def lengths(self, flat) -> np.ndarray:
        pts = GRID.center_of(GRID.unflat(np.asarray(flat, dtype=np.int64).ravel()))
        return np.linalg.norm(pts - self.start, axis=1)

    def length(self, flat: int) -> float:
        return float(self.lengths(np.array([flat]))[0])

    def path(self, flat: int) -> np.ndarray:
        return np.array([self.start, GRID.center_of(GRID.unflat(np.array([flat])))[0]])


class StraightPlanner:
    def distance_field(self, omap, start, max_length_m=None, targets=None, **group_stop):
        return StraightField(start)


def cells_on_arc(radius_m: float, az_from_deg: float, az_to_deg: float, step_deg: float = 2.0) -> np.ndarray:
    """Flat indices of the voxels on a circle around HERE, at its height, between two azimuths."""
    az = np.radians(np.arange(az_from_deg, az_to_deg + 1e-9, step_deg))
    pts = HERE + radius_m * np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1)
    return np.unique(GRID.flat(GRID.index_of(pts)))


def frontier(fid: int, cells: np.ndarray, vp_xyz, vp_yaw: float = 0.0) -> Frontier:
    pts = GRID.center_of(GRID.unflat(cells))
    vp = Viewpoint(pos=np.asarray(vp_xyz, dtype=float), yaw=vp_yaw, coverage=40)
    return Frontier(id=fid, cells=np.sort(cells), average=pts.mean(axis=0), viewpoints=[vp], tiny=False,
                    bbox=(np.zeros(3, int), np.zeros(3, int)))


def belief(frontiers, omap=None, yaw: float = 0.0, cfg: Config | None = None) -> Belief:
    return Belief(pose=Pose(*HERE, yaw), t_s=0.0, omap=omap if omap is not None else open_map(GRID),
                  frontiers=FakeFinder(frontiers), planner=StraightPlanner(), cfg=cfg or Config())


def evaluated(b: Belief):
    evals, _ = evaluate_frontiers(b, 10.0)
    return evals, vicinity_set(evals)


# ---------------------------------------------------------------- partial


def test_partial_turns_only_through_the_unknown_half_and_less_than_the_full_pan():
    # the drone faces +x; the frontier cells in reach lie behind it (azimuth 90..270 deg), the
    # ones ahead are in the current frame already: half the surroundings need no look
    back = frontier(1, cells_on_arc(3.0, 90, 270), HERE + [-1.0, 0, 0])
    ahead = frontier(2, cells_on_arc(3.0, -10, 10), HERE + [1.0, 0, 0])
    b = belief([back, ahead])
    evals, _ = evaluated(b)
    plan = plan_partial(b, evals)
    assert plan.pan and plan.sweep is not None
    # bins of 10 deg: the arc 90..280 deg; the view counted 45 - 3 x 9 = 18 deg a side (a wall
    # needs 3 hits to be occupied, a frame every 9 deg) must reach 108 and 262 deg: clockwise
    # from 0 to -252 deg is the shortest way (anticlockwise: 262 deg)
    assert plan.record["sectors_deg"] == [[90.0, 280.0]]  # start, end anticlockwise
    assert plan.record["turns_deg"] == [-252.0]
    assert plan.record["swept_deg"] == 252.0 < 360.0
    turns = plan.sweep.turns_from(0.0)
    vcfg, dt = b.cfg.vehicle, b.cfg.planner.traj_dt_s
    assert sweep_trajectory(HERE, 0.0, turns, vcfg, dt).duration == pytest.approx(252 / 90 + 1.0)
    assert pan_trajectory(HERE, 0.0, vcfg, dt).duration == pytest.approx(5.0)


def test_partial_skips_the_pan_when_no_frontier_cell_is_in_reach():
    far = frontier(1, cells_on_arc(6.0, 90, 270), HERE + [-1.0, 0, 0])  # beyond 5 m - 0.2 m
    near_but_hidden = frontier(2, cells_on_arc(3.0, 170, 190), HERE + [1.0, 0, 0])
    omap = open_map(GRID, wall_x=-1.5)  # a wall between the drone and the cells behind it
    b = belief([far, near_but_hidden], omap=omap)
    evals, _ = evaluated(b)
    plan = plan_partial(b, evals)
    assert not plan.pan and plan.sweep is None
    assert plan.record["cells_in_reach"] == 0 and plan.record["skipped"] == "no unknown sector in reach"
    assert plan_partial(belief([far, near_but_hidden]), evaluated(belief([far, near_but_hidden]))[0]).pan


def test_the_reach_follows_the_sensor():
    """Cells 3 m away ahead (azimuth -10..10 deg, in the current frame) and behind (90..270): the
    body camera's turn could newly see those behind only; the spinning mount's, both (its current
    frame has seen nothing often enough); a LiDAR's, none (every scan has seen all round). Cells
    raised 21 deg count ahead of the camera only with the mount; at 42 deg they lie outside the
    camera's +-36.85 deg wherever the turn goes."""
    from opal_explore.decision.pan_policy import pan_reach

    back = cells_on_arc(3.0, 90, 270)
    ahead = cells_on_arc(3.0, -10, 10)
    up = np.unique(GRID.flat(GRID.index_of(HERE + [[2.3, 0, 0.9], [-2.3, 0, 0.9]])))  # atan(0.9 / 2.3) = 21 deg
    high = np.unique(GRID.flat(GRID.index_of(HERE + [[0.7, -0.7, 0.9], [-0.7, 0.7, 0.9]])))  # 42 deg
    fr = [frontier(1, back, HERE + [-1.0, 0, 0]), frontier(2, ahead, HERE + [1.0, 0, 0]),
          frontier(3, up, HERE + [1.0, 0, 0]), frontier(4, high, HERE + [1.0, 0, 0])]

    def reach(*sets):
        b = belief(fr, cfg=make_config(sets=list(sets)))
        r = pan_reach(b, evaluated(b)[0])
        return {k: round(v * r.cells[k]) for k, v in r.seen_share.items()}

    camera = reach()
    assert camera == {1: len(back), 2: 0, 3: 1, 4: 0}  # behind, and the raised cell behind
    assert reach("sensor.kind=spinning") == {1: len(back), 2: len(ahead), 3: 2, 4: 0}
    assert reach("sensor.kind=lidar") == {1: 0, 2: 0, 3: 0, 4: 0}
    assert reach("sensor.kind=lidar", "sensor.plan_for_sensor=false") == camera  # the rule before


def test_a_turn_counts_the_view_a_wall_needs_to_settle():
    from opal_explore.decision.pan_policy import half_view, settle_frames

    cfg = Config()
    assert settle_frames(cfg) == 3  # logit(0.8) / logit(0.65) = 2.24 hits
    assert math.degrees(half_view(cfg)) == pytest.approx(45.0 - 27.0)
    wide = make_config(sets=["opal.pan_view_margin_deg=30"])
    assert math.degrees(half_view(wide)) == pytest.approx(15.0)


def test_sectors_merge_bins_and_the_sweep_covers_the_arc_from_the_nearer_end():
    az = np.radians([12.0, 15.0, 25.0, -100.0])
    arcs = sectors(az, math.radians(10.0), 1)
    assert [(round(math.degrees(a)), round(math.degrees(w))) for a, w in arcs] == [(-100, 10), (10, 20)]
    assert sectors(az, math.radians(10.0), 2) == [pytest.approx((math.radians(10.0), math.radians(10.0)))]
    assert sectors(np.zeros(0), math.radians(10.0), 1) == []
    # one arc 60..80 deg, view 40 deg a side: from yaw 0 turn to 40 deg; from 50 deg nothing to turn
    rate, acc = math.radians(90.0), math.radians(90.0)
    one = [(math.radians(60.0), math.radians(20.0))]
    assert [round(math.degrees(t), 6) for t in sweep_plan(one, 0.0, math.radians(40.0), rate, acc)] == [40.0]
    assert sweep_plan(one, math.radians(50.0), math.radians(40.0), rate, acc) == ()
    # arcs on both sides (60..80, -80..-60 deg): out to -40 and back to +40 deg (120 deg, 3.22 s)
    # beats once round clockwise to -260 deg (3.89 s); with the final turn to +90 deg counted,
    # -260 then -10 (4.56 s) beats -40, +80, +50 (4.71 s)
    two = [(math.radians(60.0), math.radians(20.0)), (math.radians(-80.0), math.radians(20.0))]
    deg = [round(math.degrees(t), 6) for t in sweep_plan(two, 0.0, math.radians(40.0), rate, acc)]
    assert deg == [-40.0, 80.0]
    turns = sweep_plan(two, 0.0, math.radians(40.0), rate, acc, final_yaw=math.radians(90.0))
    assert [round(math.degrees(t), 6) for t in turns] == [-260.0]


def test_a_sweep_planned_before_braking_starts_from_where_the_yaw_has_gone():
    sweep = YawSweep(anchor=0.0, yaws=(-1.0, 2.5))
    assert sweep.turns_from(0.0) == pytest.approx((-1.0, 3.5))
    assert sweep.turns_from(0.25) == pytest.approx((-1.25, 3.5))
    assert sweep.turns_from(2 * math.pi - 0.25) == pytest.approx((-0.75, 3.5))  # wrapped, same way round
    assert YawSweep(0.0, ()).turns_from(1.0) == ()


# ---------------------------------------------------------------- gated


def gated_case(c1_cells: np.ndarray, c2_vp) -> tuple:
    c1 = frontier(1, c1_cells, HERE + [1.0, 0, 0])  # cost 0.5 s (1 m at 2 m/s)
    c2 = frontier(2, cells_on_arc(3.0, -10, 10), c2_vp)
    b = belief([c1, c2])
    evals, v = evaluated(b)
    assert [e.id for e in v] == [1, 2]
    return gate(b, evals, v)


def test_gated_skips_the_pan_when_it_could_not_change_the_choice():
    # the lowest-cost candidate's cells are out of reach (6 m), the other's viewpoint 6 m away
    plan = gated_case(cells_on_arc(6.0, 150, 210), HERE + [-6.0, 0, 0])
    assert not plan.pan
    assert plan.record["lowest_seen_share"] == 0.0
    assert plan.record["lower_bounds_s"] == {"2": pytest.approx((6.0 - 0.1) / 2.0, abs=1e-3)}
    assert plan.record["skipped"] == "the pan could not change the choice"


def test_gated_pans_when_the_pan_could_cover_the_lowest_cost_candidate():
    plan = gated_case(cells_on_arc(3.0, 150, 210), HERE + [-6.0, 0, 0])  # in reach, behind the drone
    assert plan.pan and plan.sweep is None  # the full 360-degree pan
    assert plan.record["lowest_seen_share"] == 1.0
    assert plan.record["reason"] == "the pan could cover the lowest-cost candidate"


def test_gated_pans_when_another_candidate_could_undercut_the_choice():
    plan = gated_case(cells_on_arc(6.0, 150, 210), HERE + [0.0, 1.05, 0])  # 1.05 m: 0.525 s, bound 0.475 s
    assert plan.pan
    assert plan.record["reason"] == "candidate 2 could undercut it over a straight line"


def test_gated_partial_sweeps_only_the_sectors_where_the_gate_lets_it_pan():
    behind = cells_on_arc(3.0, 150, 210)
    for cells, action in ((behind, "pan"), (cells_on_arc(6.0, 150, 210), "go")):
        c1 = frontier(1, cells, HERE + [1.0, 0, 0])
        c2 = frontier(2, cells_on_arc(3.0, -10, 10), HERE + [-6.0, 0, 0])
        s = make_strategy("opal-nfp@10+gated-partial")
        d = s.decide(belief([c1, c2]))
        assert d.action == action
        if action == "pan":  # the bins 150..220 deg, seen 18 deg inside the edge: clockwise to 168 deg
            assert d.sweep is not None and d.sweep.turns_from(0.0) == pytest.approx((math.radians(-192.0),))
        else:
            assert d.record["pan_policy"] == "gated-partial"
            assert d.record["pan_sweep"]["skipped"] == "the pan could not change the choice"
    assert s.summary()["pans_skipped"] == 1 and s.summary()["pan_policy"] == "gated-partial"


# ---------------------------------------------------------------- in-flight yaw sweeps


def check_limits(traj, vcfg) -> None:
    rate_max, acc_max = yaw_limits(vcfg)
    assert np.abs(traj.yaw_rate).max() <= rate_max * (1 + 1e-9)
    assert np.abs(traj.yaw_acc).max() <= acc_max * (1 + 1e-9)
    dt = np.diff(traj.t)
    assert np.all(np.abs(np.diff(traj.yaw)) <= rate_max * dt * (1 + 1e-9) + 1e-12)


def test_a_sweep_on_the_way_stays_within_the_yaw_limits_and_ends_at_the_target_yaw():
    cfg = Config()
    vcfg, pcfg = cfg.vehicle, cfg.planner
    path = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    plain = time_parametrize(path, 0.0, 0.5, vcfg, pcfg)
    swept = time_parametrize(path, 0.0, 0.5, vcfg, pcfg, yaw_turns=(math.radians(-230.0),))
    check_limits(swept, vcfg)
    assert swept.yaw[-1] == pytest.approx(0.5 - 2 * math.pi)  # through -230 deg, then on to 0.5 rad
    assert swept.duration >= 230 / 90 + 1.0 > plain.duration  # the translation waits for the sweep
    # spliced from a moving, turning state
    traj = time_parametrize(np.array([[0.0, 0.0, 1.0], [4.0, 0.0, 1.0]]), 0.0, 1.5, vcfg, pcfg)
    t_now = 1.0
    lead = lead_point(traj, t_now, vcfg, pcfg)
    new = continue_trajectory(traj, t_now, np.array([lead, [4.0, 2.0, 1.0]]), -1.0, vcfg, pcfg,
                              yaw_turns=(2.0,))
    assert new is not None
    check_limits(new, vcfg)
    assert math.remainder(new.yaw[-1] + 1.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------- missions


def fly(scene, method: str):
    start = scene_starts(scene, n=25, seed=0)[0]
    m = Mission(scene=scene, cfg=Config(), strategy=make_strategy(method), start_xyz=np.asarray(start, float),
                seed=0, start_index=0, method=method)
    return m, m.run()


def test_full_flies_today_s_mission(office_small):
    m, r = fly(office_small, "opal-nfp@10+full")
    assert m.distance_m == pytest.approx(FULL_DISTANCE_M, abs=1e-6)
    assert r.metrics.pans == r.metrics.branch_points == 39
    s = r.metrics.strategy
    assert (s["pan_policy"], s["pans_asked"], s["pans_skipped"], s["pan_swept_deg"]) == ("full", 39, 0, 39 * 360.0)
    panned = [d for d in r.decisions if d["pan"]]
    assert len(panned) == 39 and all(d["pan_policy"] == "full" and d["pan_sweep"]["swept_deg"] == 360.0
                                     for d in panned)


def test_in_flight_never_stops_to_pan_and_sweeps_within_the_yaw_rate_limit(office_small):
    m, r = fly(office_small, "opal-nfp@10+in-flight")
    met = r.metrics
    assert met.time_pan_s == 0.0 and met.pans == 0
    assert not (r.trajectory[:, 5] == STATE_CODES["pan"]).any()
    s = met.strategy
    assert s["pan_policy"] == "in-flight" and s["in_flight_sweeps"] > 0 and s["in_flight_swept_deg"] > 0
    swept = [d for d in r.decisions if d.get("pan_policy") == "in-flight"]
    recorded = sum("skipped" not in d["pan_sweep"] for d in swept)  # a decision in flight that keeps
    assert 0 < recorded <= s["in_flight_sweeps"] <= recorded + met.in_flight_keeps  # its target: no record
    assert met.coverage_pct >= 95.0 and met.collisions == 0
    t, yaw = r.trajectory[:, 0], r.trajectory[:, 4]
    moving = np.diff(t) > 1e-9  # frames of motion (hovering for a decision moves no yaw)
    rate = np.abs(np.diff(np.unwrap(yaw)))[moving] / np.diff(t)[moving]
    assert rate.max() <= math.radians(Config().vehicle.yaw_rate_max_dps) * (1 + 1e-3)


# ---------------------------------------------------------------- names and bad input


def test_the_policy_is_part_of_an_opal_name_and_otherwise_the_settings():
    assert canonical_method("OPAL-NFP@10.0+Partial") == "opal-nfp@10+partial"
    assert make_strategy("opal-nfp@10+gated").pan_policy == "gated"
    s = make_strategy("opal-nfp@10")
    assert s.pan_policy is None and s.policy(make_config(sets=["opal.pan_policy=in-flight"])) == "in-flight"
    assert PAN_POLICIES == ("full", "partial", "gated", "in-flight", "gated-partial")


@pytest.mark.parametrize("bad", [
    lambda: make_strategy("opal-nfp@10+spin"),
    lambda: make_config(sets=["opal.pan_policy=spin"]),
])
def test_an_unknown_policy_lists_the_choices(bad):
    with pytest.raises(OpalInputError, match=r"unknown pan policy 'spin' \(choices: full, partial, gated, in-flight, "
                                             r"gated-partial\)"):
        bad()


def test_a_method_that_does_not_pan_takes_no_policy():
    with pytest.raises(OpalInputError, match="does not pan"):
        make_strategy("opal-nf@10+partial")


@pytest.mark.parametrize("args", [["--method", "opal-nfp@10+spin"], ["--set", "opal.pan_policy=spin"]])
def test_an_unknown_policy_on_the_command_line_is_one_line_and_exit_2(tmp_path, capsys, args):
    out = tmp_path / "run"
    code = main(["explore", "--scene", "office-small", *args, "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln]
    assert code == 2 and len(err) == 1 and err[0].startswith("opal: error:")
    assert "choices: full, partial, gated, in-flight, gated-partial" in err[0]
    assert not out.exists()


# ---------------------------------------------------------------- the experiment and its figure


def test_the_pan_policies_experiment_flies_every_policy_against_full_eden_and_fuel():
    from opal_explore.evaluation.experiments import check_methods, load_experiment

    exp = load_experiment("pan-policies")
    assert exp.methods == ("opal-nfp@10+full", "opal-nfp@10+partial", "opal-nfp@10+gated",
                           "opal-nfp@10+in-flight", "opal-nfp@10+gated-partial", "eden", "fuel")
    assert exp.reference == "opal-nfp@10+full" and exp.figures[0] == "elapsed_vs_auc"
    assert check_methods(exp.methods) == (exp.methods, {})


def test_an_unknown_figure_is_named():
    from opal_explore.evaluation.experiments import parse_experiment

    with pytest.raises(OpalInputError, match=r"unknown figure 'scatter' \(known: .*elapsed_vs_auc\)"):
        parse_experiment("name: x\nscenes: [office-small]\nmethods: [eden]\nfigures: [scatter]\n", where="x")


def policy_store(out, config: dict) -> None:
    """Two maps, two policies, two runs each: AUC and elapsed per (map, method) below."""
    from opal_explore.evaluation.store import N_STARTS, ResultStore, SceneEntry, SweepDefinition
    from opal_explore.io import write_csv

    values = {("a", "opal-nfp@10+full"): (5000.0, 260.0), ("a", "opal-nfp@10+partial"): (4900.0, 170.0),
              ("b", "opal-nfp@10+full"): (9000.0, 600.0), ("b", "opal-nfp@10+partial"): (8800.0, 380.0)}
    scenes = {s: SceneEntry(s, s, "0" * 64, [[0.0, 0.0, 1.0]] * N_STARTS) for s in ("a", "b")}
    definition = SweepDefinition(config=config, scenes=scenes, methods=["opal-nfp@10+full", "opal-nfp@10+partial"],
                                 runs=2, reference="opal-nfp@10+full", table=["auc", "elapsed"],
                                 figures=["elapsed_vs_auc", "auc"])
    store = ResultStore(out)
    store.lock()
    store.write_definition(definition)
    header = ["scene", "method", "run", "status", "coverage_pct", "distance_m", "d_max_m", "auc_pct_m",
              "time_elapsed_s", "time_pan_s", "time_compute_s", "time_elapsed_minus_pan_s", "error"]
    rows = []
    for (scene, method), (auc, elapsed) in values.items():
        for run, delta in ((0, -10.0), (1, 10.0)):
            rows.append([scene, method, run, "done", 99.0, 60.0, 70.0, auc + delta, elapsed + delta, 100.0, 1.0,
                         elapsed + delta - 100.0, ""])
            folder = store.run_dir(scene, method, run)
            folder.mkdir(parents=True)
            write_csv(folder / "curve.csv", ["distance_m", "time_s", "coverage_pct"],
                      [(d, d, 20.0 + d) for d in np.linspace(0.0, 60.0, 5)])
    write_csv(out / "results.csv", header, rows)
    store.unlock()


def test_the_report_draws_elapsed_against_auc_and_names_the_policies(tmp_path):
    from opal_explore.evaluation.report import latex_method, write_report

    out = tmp_path / "sweep"
    policy_store(out, {"opal": {"pan_policy": "gated"}})
    rep = write_report(out)
    pngs = sorted(p.name for p in rep.files if p.suffix == ".png")
    assert pngs == ["bars_auc.png", "curves_a.png", "curves_b.png", "elapsed_vs_auc.png"]
    assert (rep.folder / "elapsed_vs_auc.png").stat().st_size > 5000
    assert "|  | opal-nfp@10+partial gain/loss w.r.t. opal-nfp@10+full | 0.7x | 0.6x | 0.6x |" in rep.markdown
    assert "pan policy gated (opal.pan_policy) for every OPAL method that pans without a +POLICY" in rep.markdown
    assert latex_method("opal-nfp@10+in-flight") == "OPAL-NFP$_{10}$ (in-flight)"
    policy_store(tmp_path / "full", {"opal": {"pan_policy": "full"}})
    assert "pan policy" not in write_report(tmp_path / "full", figures=False).markdown
