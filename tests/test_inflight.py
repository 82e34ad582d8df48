"""Decisions in flight (DESIGN.md "Decision epochs"): a method re-decides on its original's
triggers while it flies; a new target is spliced on from the moving state, without braking, at a
time the simulation fixes; the planning it takes overlaps the motion (not T_compute); a splice
that cannot start from the current state brakes and plans from rest."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.belief import Belief, Decision, ReplanTriggers, Target
from opal_explore.config import Config
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE
from opal_explore.sim.mission import Mission
from opal_explore.strategies.base import Strategy

START = np.array([1.0, 2.0, 1.0])
A = np.array([11.0, 2.0, 1.0])  # straight ahead along y = 2
B = np.array([9.0, 5.0, 1.0])  # off to the side: the in-flight decision's new target
PERIOD_S = 1.5
THINK_S = 0.2  # wall time each in-flight decision sleeps
SLOW_THINK_S = 1.0  # ... in the comparison of thinking at once and thinking slowly


class Scripted(Strategy):
    """Go to A from rest; at the first timer in flight, switch to B; then finish."""

    name = "scripted"

    def __init__(self, think_s: float = THINK_S, switch_to: np.ndarray = B) -> None:
        self.beliefs: list[Belief] = []
        self.think_s = think_s
        self.switch_to = switch_to

    def triggers(self, cfg: Config) -> ReplanTriggers:
        return ReplanTriggers(period_s=PERIOD_S, near_end_s=0.0, lag_s=0.1)

    def decide(self, belief: Belief) -> Decision:
        self.beliefs.append(belief)
        if belief.in_flight:
            time.sleep(self.think_s)
            return Decision("go", Target(kind="relay", position=self.switch_to.copy(), yaw=math.pi / 2),
                            record={"to": "B"})
        if len(self.beliefs) == 1:
            return Decision("go", Target(kind="relay", position=A.copy(), yaw=0.0), record={"to": "A"})
        return Decision("finish", reason="done", record={"to": None})


def hall_mission(strategy: Strategy) -> Mission:
    """A 12 m x 7 m hall the robot already knows to be free."""
    grid = GridSpec.from_bounds((0, 0, 0), (12, 7, 2), 0.1)
    from opal_explore.world.scene import Scene

    scene = Scene(name="hall", grid=grid, occupied=np.zeros(grid.shape, bool), starts=START[None, :])
    m = Mission(scene=scene, cfg=Config(), strategy=strategy, start_xyz=START)
    known = np.zeros(grid.shape, bool)
    known[2:118, 2:68, 4:17] = True
    m.omap.set_states(np.flatnonzero(known.ravel()), FREE)
    m.pose = Pose.from_xyz(START, 0.0)
    return m


@pytest.fixture(scope="module")
def switched():
    strategy = Scripted()
    m = hall_mission(strategy)
    result = m.run()
    return m, strategy, result


def speeds(m: Mission) -> tuple[np.ndarray, np.ndarray]:
    rows = np.asarray(m._traj)
    dt = np.diff(rows[:, 0])
    return rows[1:, 0], np.linalg.norm(np.diff(rows[:, 1:4], axis=0), axis=1) / np.where(dt > 0, dt, np.inf)


def test_a_decision_in_flight_switches_target_without_stopping(switched):
    m, strategy, result = switched
    metrics = result.metrics.to_dict()
    n = metrics["decisions_in_flight"]
    assert n >= 2 and metrics["in_flight_switches"] == 1  # then the timer asked again: B kept
    assert metrics["in_flight_turnbacks"] == 0  # B lies ahead of the drone, off to the side
    assert metrics["in_flight_keeps"] == n - 1 and metrics["decisions_in_flight_by_trigger"] == {"timer": n}
    assert np.linalg.norm(m.pose.xyz - B) < 1e-6  # it flew to B, not A
    in_flight = [b for b in strategy.beliefs if b.in_flight]
    assert len(in_flight) == n and all(b.trigger == "timer" for b in in_flight)
    v = np.linalg.norm(in_flight[0].velocity)
    assert v > 1.5  # the belief holds the drone's velocity (cruising by then)
    t, s = speeds(m)
    t_switch = in_flight[0].t_s
    around = (t > t_switch - 0.5) & (t < t_switch + 1.0)
    assert around.sum() >= 10 and s[around].min() > 0.5  # no braking at the switch
    assert metrics["stops"] == 1  # once, at B
    assert metrics["collisions"] == 0


def test_the_splice_takes_over_at_a_simulated_time_from_the_old_path(switched):
    m, strategy, _ = switched
    t_dec = next(b for b in strategy.beliefs if b.in_flight).t_s
    rows = np.asarray(m._traj)
    before = rows[rows[:, 0] <= t_dec + 0.1 + 1e-9]
    assert np.allclose(before[:, 2], START[1], atol=1e-6)  # still on the straight way to A at the lag
    after = rows[rows[:, 0] > t_dec + 1.0]
    assert after[:, 2].max() > START[1] + 1.0  # then it turned toward B


def test_in_flight_planning_is_not_waited_for(switched):
    _, _, result = switched
    mt = result.metrics.to_dict()
    n = mt["decisions_in_flight"]
    assert mt["time_planning_in_flight_s"] >= n * THINK_S
    # the same flight thinking at once, then thinking slowly again, both in a process that has
    # flown it before (the first flight also loaded the kernels)
    # (thinking 1 s a decision there, so that the wall-time noise of the decisions at rest on a
    # loaded machine stays far below what waiting would add)
    quick = hall_mission(Scripted(think_s=0.0)).run().metrics.to_dict()
    slow = hall_mission(Scripted(think_s=SLOW_THINK_S)).run().metrics.to_dict()
    assert quick["time_exec_s"] == slow["time_exec_s"] == mt["time_exec_s"]
    assert slow["time_compute_s"] - quick["time_compute_s"] < 0.5 * n * SLOW_THINK_S  # not waited for
    assert quick["time_planning_in_flight_s"] < slow["time_planning_in_flight_s"] - 0.5 * n * SLOW_THINK_S
    # all planning: what was waited for at rest and, past it, at least the sleeps in flight
    assert mt["time_planning_s"] - mt["time_compute_s"] >= n * THINK_S - 1e-3
    assert 0.0 < mt["planning_in_flight_share"] <= 1.0
    assert mt["mean_flight_speed_mps"] == pytest.approx(mt["distance_m"] / mt["time_exec_s"], rel=1e-3)


def test_spliced_motion_stays_within_the_vehicle_limits(switched):
    m, _, _ = switched
    rows = np.asarray(m._traj)[1:]  # from the first frame in flight (the start frame precedes the decision)
    dt = np.diff(rows[:, 0])
    vel = np.diff(rows[:, 1:4], axis=0) / dt[:, None]
    cfg = m.cfg.vehicle
    assert np.linalg.norm(vel, axis=1).max() <= cfg.v_max_mps * 1.001
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=1) / dt[1:]
    assert acc.max() <= cfg.a_max_mps2 * 1.001
    assert (np.abs(np.diff(rows[:, 4])) / dt).max() <= math.radians(cfg.yaw_rate_max_dps) * 1.001


def test_the_same_flight_repeats_whatever_the_wall_time(switched):
    m, _, _ = switched
    again = hall_mission(Scripted())
    again.run()
    np.testing.assert_array_equal(np.asarray(again._traj)[:, 1:], np.asarray(m._traj)[:, 1:])


def test_a_splice_that_cannot_start_brakes_and_plans_from_rest(monkeypatch):
    m = hall_mission(Scripted())
    monkeypatch.setattr(m, "_splice", lambda traj, t_sw, target: None)
    result = m.run()
    mt = result.metrics.to_dict()
    assert mt["splice_failures"] == 1 and mt["in_flight_switches"] == 0
    assert mt["in_flight_stops"] == 1  # the failed splice; then B is flown from rest
    rec = next(r for r in result.decisions if r.get("in_flight"))
    assert rec["switch"] == "splice_failed" and rec["to"] == "B"
    assert np.linalg.norm(m.pose.xyz - B) < 1e-6  # carried out from rest
    assert mt["stops"] == 2 and mt["collisions"] == 0


def test_a_lead_point_inside_a_wall_gives_no_splice():
    m = hall_mission(Scripted())
    m.cfg = replace(m.cfg, sim=replace(m.cfg.sim, splice_tries=1))
    # a wall 0.6 m ahead of a drone flying +x at full speed: the braking distance reaches into it
    m.omap.set_states(np.flatnonzero(_box(m, (4.5, 0.2, 0.2), (4.7, 3.5, 1.8))), 2)
    traj = m._trajectory_to(np.array([4.0, 2.0, 1.0]), 0.0, None)
    assert traj is not None
    fast = np.linalg.norm(traj.vel, axis=1) >= 0.99 * m.cfg.vehicle.v_max_mps
    t_fast = float(traj.t[np.flatnonzero(fast)[-1]])  # the end of the cruise: 0.7 m to go
    assert m._splice(traj, t_fast, Target(kind="relay", position=B.copy(), yaw=0.0)) is None
    assert m._splice(traj, traj.duration, Target(kind="relay", position=B.copy(), yaw=0.0)) is not None


def _box(m: Mission, lo, hi) -> np.ndarray:
    grid = m.scene.grid
    mask = np.zeros(grid.shape, bool)
    i0, i1 = grid.index_of(np.array([lo]))[0], grid.index_of(np.array([hi]))[0]
    mask[i0[0]:i1[0] + 1, i0[1]:i1[1] + 1, i0[2]:i1[2] + 1] = True
    return mask.ravel()


def test_the_in_flight_settings_are_validated():
    from opal_explore.config import make_config
    from opal_explore.errors import OpalInputError

    for bad, name in (("sim.splice_tries=0", "sim.splice_tries"), ("sim.stop_speed_mps=0", "sim.stop_speed_mps"),
                      ("sim.near_end_s=-1", "sim.near_end_s"), ("sim.decision_lag_s=-0.1", "sim.decision_lag_s")):
        with pytest.raises(OpalInputError, match=name):
            make_config(sets=[bad])
    from opal_explore.strategies.registry import make_strategy

    t = make_strategy("nearest").triggers(make_config(sets=["sim.decision_lag_s=0.3", "sim.near_end_s=0.7"]))
    assert (t.lag_s, t.near_end_s, t.period_s, t.in_flight) == (0.3, 0.7, 0.0, True)  # no timer of its own


class NearEnd(Scripted):
    """Go to A; at the near-end decision in flight, switch to B; then finish."""

    def __init__(self, before_braking: bool, near_end_s: float = 0.5) -> None:
        super().__init__(think_s=0.0)
        self.before_braking = before_braking
        self.near_end_s = near_end_s

    def triggers(self, cfg: Config) -> ReplanTriggers:
        return ReplanTriggers(near_end_s=self.near_end_s, near_end_before_braking=self.before_braking, lag_s=0.1)


@pytest.mark.parametrize("before_braking", [True, False])
def test_near_end_counts_back_from_the_end_or_from_where_the_braking_starts(before_braking):
    strategy = NearEnd(before_braking)
    m = hall_mission(strategy)
    m.run()
    asked = next(b for b in strategy.beliefs if b.in_flight)
    assert asked.trigger == "near_end"
    v = float(np.linalg.norm(asked.velocity))
    left = float(np.linalg.norm(A - asked.pose.xyz))
    vcfg = m.cfg.vehicle
    brake_m = vcfg.v_max_mps**2 / (2 * vcfg.a_max_mps2)  # 10 m from rest: cruising at v_max
    if before_braking:  # still cruising, 0.5 s of flight before the braking distance
        assert v == pytest.approx(vcfg.v_max_mps, abs=1e-6)
        # asked as the window opens (the braking starts on a speed knot: at most one knot early)
        assert brake_m + 0.5 * vcfg.v_max_mps - 1e-6 <= left <= brake_m + 0.5 * vcfg.v_max_mps + 0.05 + 1e-6
    else:  # 0.5 s before rest: braking, at 1.5 m/s and 0.375 m from A
        assert v / vcfg.a_max_mps2 == pytest.approx(0.5, abs=1e-6)
        assert left == pytest.approx(v * v / (2 * vcfg.a_max_mps2), abs=1e-6)
    assert m.counts["splice_failures"] == 0 and np.linalg.norm(m.pose.xyz - B) < 1e-6


def test_a_near_end_window_shorter_than_a_frame_period_is_not_missed():
    """FALCON's 0.05 s: the 10 Hz frame ticks would step over it (the drone would arrive and
    decide at rest); it is asked as it opens, in flight, 0.05 s before rest."""
    strategy = NearEnd(before_braking=False, near_end_s=0.05)
    m = hall_mission(strategy)
    result = m.run()
    asked = [b for b in strategy.beliefs if b.in_flight]
    assert [b.trigger for b in asked] == ["near_end", "near_end"]  # near A (switch to B), near B (keep)
    v = float(np.linalg.norm(asked[0].velocity))
    assert v / m.cfg.vehicle.a_max_mps2 == pytest.approx(0.05, abs=1e-6)
    at_rest = [b for b in strategy.beliefs if not b.in_flight]
    assert [b.trigger for b in at_rest] == ["start", "arrived", "look_around"]  # none at A
    assert np.linalg.norm(at_rest[1].pose.xyz - B) < 1e-6
    assert result.metrics.decision_epochs == 3


class KeepNearEnd(Scripted):
    """Go to A and keep it at every decision in flight; finish there."""

    def __init__(self, repeat_s: float) -> None:
        super().__init__(think_s=0.0)
        self.repeat_s = repeat_s
        self.target: Target | None = None

    def triggers(self, cfg: Config) -> ReplanTriggers:
        return ReplanTriggers(near_end_s=0.5, near_end_before_braking=True, near_end_repeat_s=self.repeat_s, lag_s=0.1)

    def decide(self, belief: Belief) -> Decision:
        self.beliefs.append(belief)
        if len(self.beliefs) == 1:
            self.target = Target(kind="relay", position=A.copy(), yaw=0.0)
        if belief.in_flight or len(self.beliefs) == 1:
            return Decision("go", self.target, record={"to": "A"})
        return Decision("finish", reason="done", record={"to": None})


@pytest.mark.parametrize("repeat_s, asked", [(0.0, 1), (0.5, 3)])
def test_a_kept_target_is_asked_again_near_the_end(repeat_s, asked):
    strategy = KeepNearEnd(repeat_s)
    m = hall_mission(strategy)
    result = m.run()
    near = [b for b in strategy.beliefs if b.in_flight]
    # the window opens 0.5 s before the 0.67 s of braking: asked then and every 0.5 s until A
    assert [b.trigger for b in near] == ["near_end"] * asked
    assert result.metrics.in_flight_keeps == asked and np.linalg.norm(m.pose.xyz - A) < 1e-6
    if asked > 1:
        assert np.diff([b.t_s for b in near]) == pytest.approx([repeat_s] * (asked - 1), abs=1e-6)


def test_a_switch_to_a_target_behind_counts_as_a_turnback():
    """Flying +x at about 2 m/s past x = 3 m, a switch to (1.5, 5) turns the drone back."""
    result = hall_mission(Scripted(think_s=0.0, switch_to=np.array([1.5, 5.0, 1.0]))).run()
    mt = result.metrics.to_dict()
    assert mt["in_flight_switches"] == 1 and mt["in_flight_turnbacks"] == 1
    assert mt["collisions"] == 0
