"""The periodic re-plan to the same target: a shorter way seen while flying is taken without
stopping (DESIGN.md "Trajectory": FUEL 1.5 s, FALCON 3.0 s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from opal_explore.belief import Target
from opal_explore.config import Config, PlannerConfig, SimConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE
from opal_explore.sim.mission import Mission
from opal_explore.strategies.registry import make_strategy
from opal_explore.world.scene import Scene

START = np.array([1.0, 1.0, 1.0])
GOAL = np.array([11.0, 1.0, 1.0])
STRAIGHT = 10.0  # m; the known way bumps up around the block: 2 + 4 + 6 + 4 + 2 m before shortcuts


def bump_mission(replan_period_s: float) -> Mission:
    """A 12 m x 6 m hall, free but for a block in its middle. The robot knows only a corridor that
    bumps up around the block; it flies it facing +x, so its camera sees the straight way along
    y = 1 (unknown at the start) open up."""
    grid = GridSpec.from_bounds((0, 0, 0), (12, 6, 2), 0.1)
    occupied = np.zeros(grid.shape, bool)
    occupied[45:65, 25:40, :] = True  # the block: x 4.5-6.5 m, y 2.5-4.0 m
    scene = Scene(name="bump", grid=grid, occupied=occupied, starts=START[None, :])
    cfg = Config(planner=PlannerConfig(replan_period_s=replan_period_s),
                 sim=SimConfig(near_end_s=0.0))  # fly to the goal: no decision in flight on the way
    m = Mission(scene=scene, cfg=cfg, strategy=make_strategy("nearest"), start_xyz=START)
    known = np.zeros(grid.shape, bool)
    known[5:35, 5:15, 5:15] = True  # x 0.5-3.5, y 0.5-1.5: the start of the straight way
    known[75:115, 5:15, 5:15] = True  # x 7.5-11.5: its end
    known[25:35, 5:55, 5:15] = True  # up at x 2.5-3.5 ...
    known[25:95, 45:55, 5:15] = True  # ... across at y 4.5-5.5 ...
    known[85:95, 5:55, 5:15] = True  # ... and down at x 8.5-9.5
    m.omap.set_states(np.flatnonzero(known.ravel()), FREE)
    m.pose = Pose.from_xyz(START, 0.0)
    return m


def fly_to_goal(m: Mission) -> tuple[str, float]:
    """Fly the planned (known) way to the goal: why it stopped, and the planned length."""
    traj = m._trajectory_to(GOAL, 0.0, None)
    assert traj is not None and traj.length > STRAIGHT + 5.0
    return m._execute(traj, Target(kind="relay", position=GOAL, yaw=0.0))[0], traj.length


@pytest.fixture(scope="module")
def with_and_without():
    runs = {}
    for period in (1.5, 1e9):
        m = bump_mission(period)
        runs[period] = (m, fly_to_goal(m))
    return runs


def test_the_periodic_replan_takes_the_shorter_way_seen_in_flight(with_and_without):
    m, (why, planned) = with_and_without[1.5]
    base, (base_why, _) = with_and_without[1e9]
    assert why == base_why == "arrived"
    assert np.allclose(m.pose.xyz, GOAL, atol=1e-6) and np.allclose(base.pose.xyz, GOAL, atol=1e-6)
    assert base.counts["replans_periodic"] == 0
    assert base.distance_m == pytest.approx(planned, abs=0.01)
    assert m.counts["replans_periodic"] >= 1
    assert m.distance_m < base.distance_m - 3.0
    assert m.counts["collisions"] == base.counts["collisions"] == 0
    assert m.counts["replans"] == 0  # nothing blocked the way: no stop
    assert m._result("test", 0.0).metrics.replans_periodic == m.counts["replans_periodic"]


def test_switching_paths_keeps_the_motion_within_the_limits(with_and_without):
    m, _ = with_and_without[1.5]
    rows = np.asarray(m._traj)
    dt = np.diff(rows[:, 0])
    assert np.all(dt > 0)  # the drone never hovered: no compute time between frames
    vel = np.diff(rows[:, 1:4], axis=0) / dt[:, None]
    cfg = m.cfg.vehicle
    assert np.linalg.norm(vel, axis=1).max() <= cfg.v_max_mps * 1.001
    # mean velocities of consecutive frames differ by at most a_max times the frame step
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=1) / dt[1:]
    assert acc.max() <= cfg.a_max_mps2 * 1.001
    yaw_rate = np.abs(np.diff(rows[:, 4])) / dt
    assert yaw_rate.max() <= math.radians(cfg.yaw_rate_max_dps) * 1.001


def test_the_replan_does_not_depend_on_wall_time(with_and_without):
    m, _ = with_and_without[1.5]
    again = bump_mission(1.5)
    fly_to_goal(again)
    np.testing.assert_array_equal(np.asarray(again._traj)[:, 1:], np.asarray(m._traj)[:, 1:])
    assert again.distance_m == m.distance_m


def test_replan_settings_are_validated():
    assert make_config("falcon-real", sets=["planner.replan_period_s=2"]).planner.replan_period_s == 2.0
    with pytest.raises(OpalInputError, match="planner.replan_period_s"):
        make_config(sets=["planner.replan_period_s=0"])
    with pytest.raises(OpalInputError, match="planner.replan_min_gain_m"):
        make_config(sets=["planner.replan_min_gain_m=-1"])
    # numbers YAML 1.1 reads as strings still set a float
    assert make_config(sets=["planner.replan_period_s=1e9"]).planner.replan_period_s == 1e9
    assert make_config(sets=["sim.max_time_s=inf"]).sim.max_time_s == float("inf")
    with pytest.raises(OpalInputError, match="planner.replan_period_s must be float"):
        make_config(sets=["planner.replan_period_s=soon"])
