"""Time-parametrised trajectories: limits everywhere, blended corners, yaw, pans, braking and
splices onto a moving drone."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.config import PlannerConfig, VehicleConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.geometry import wrap_angle
from opal_explore.planning import (
    braking_trajectory,
    check_limits,
    pan_trajectory,
    time_parametrize,
)
from opal_explore.planning.trajectory import continue_trajectory, lead_point

SIM = VehicleConfig()  # falcon-sim: 2 m/s, 3 m/s^2, 90 deg/s, 90 deg/s^2
REAL = make_config("falcon-real").vehicle
PCFG = PlannerConfig()


def turn_path(angle_deg: float, leg_m: float = 3.0) -> np.ndarray:
    """Two legs at a corner turning by angle_deg (0 = straight on)."""
    a = math.radians(angle_deg)
    p1 = np.array([leg_m, 0.0, 1.0])
    return np.array([[0.0, 0.0, 1.0], p1, p1 + leg_m * np.array([math.cos(a), math.sin(a), 0.0])])


def zigzag(seed: int = 0, n: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = rng.uniform(-1.5, 1.5, size=(n - 1, 3)) * [1.0, 1.0, 0.2]
    return np.vstack([[0.0, 0.0, 1.0], np.cumsum(steps, axis=0) + [0.0, 0.0, 1.0]])


def dense(traj, step_s: float = 0.002) -> np.ndarray:
    ts = np.arange(traj.t[0], traj.t[-1], step_s)
    return np.array([traj.sample(t)[0] for t in np.append(ts, traj.t[-1])])


def point_polyline_distance(p: np.ndarray, poly: np.ndarray) -> float:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    x = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    return float(np.min(np.linalg.norm(a + x[:, None] * ab - p, axis=1)))


def assert_within_limits(traj, vcfg):
    for fd in (False, True):
        lim = check_limits(traj, vcfg, tol=1e-6, finite_differences=fd)
        assert lim["ok"], (fd, lim)


# ------------------------------------------------------------------------------ time_parametrize


def test_a_straight_line_is_a_rest_to_rest_trapezoid_at_the_limits():
    traj = time_parametrize([[0, 0, 1], [10, 0, 1]], 0.0, 0.0, SIM, PCFG)
    # accelerate 2/3 s over 2/3 m, cruise 8.667 m at 2 m/s, decelerate 2/3 s
    assert traj.duration == pytest.approx(2 / 3 + 8.6667 / 2 + 2 / 3, abs=0.03)
    assert traj.length == pytest.approx(10.0)
    assert np.linalg.norm(traj.vel, axis=1).max() == pytest.approx(2.0)
    assert np.abs(traj.acc).max() == pytest.approx(3.0)
    assert_within_limits(traj, SIM)


@pytest.mark.parametrize("angle_deg", [30.0, 90.0, 135.0, 170.0, 180.0])
@pytest.mark.parametrize("vcfg", [SIM, REAL], ids=["falcon-sim", "falcon-real"])
def test_limits_hold_everywhere_including_sharp_corners(angle_deg, vcfg):
    traj = time_parametrize(turn_path(angle_deg), 0.0, 2.5, vcfg, PCFG)
    assert_within_limits(traj, vcfg)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_limits_hold_on_a_random_3d_path(seed):
    traj = time_parametrize(zigzag(seed), -2.0, 2.0, SIM, PCFG)
    assert_within_limits(traj, SIM)


def test_starts_and_ends_at_rest_at_the_first_and_last_waypoint():
    wp = zigzag(3)
    traj = time_parametrize(wp, 0.5, -1.0, SIM, PCFG)
    assert np.allclose(traj.pos[0], wp[0]) and np.allclose(traj.pos[-1], wp[-1], atol=1e-9)
    for i in (0, -1):
        assert np.allclose(traj.vel[i], 0.0) and traj.yaw_rate[i] == pytest.approx(0.0)
    assert traj.yaw[0] == pytest.approx(0.5)
    assert wrap_angle(traj.yaw[-1] - (-1.0)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("angle_deg", [45.0, 90.0, 170.0])
def test_blended_corners_pass_within_the_corner_deviation(angle_deg):
    wp = turn_path(angle_deg)
    traj = time_parametrize(wp, 0.0, 0.0, SIM, PCFG)
    pts = dense(traj)
    dev = PCFG.corner_deviation_m
    assert np.min(np.linalg.norm(pts - wp[1], axis=1)) <= dev + 1e-4
    # never farther than the deviation from the waypoint polyline
    assert max(point_polyline_distance(p, wp) for p in pts[::5]) <= dev + 1e-6


def test_a_short_leg_limits_the_blend_to_half_of_it():
    wp = np.array([[0, 0, 1], [2, 0, 1], [2, 0.1, 1], [4, 0.1, 1]], dtype=float)
    traj = time_parametrize(wp, 0.0, 0.0, SIM, PCFG)
    pts = dense(traj)
    assert max(point_polyline_distance(p, wp) for p in pts[::5]) <= PCFG.corner_deviation_m + 1e-6
    assert_within_limits(traj, SIM)


def test_the_time_grid_is_uniform_and_ends_exactly_at_the_end():
    traj = time_parametrize(zigzag(4), 0.0, 1.0, SIM, PCFG)
    dt = np.diff(traj.t)
    assert np.allclose(dt[:-1], PCFG.traj_dt_s)
    assert 0 < dt[-1] <= PCFG.traj_dt_s + 1e-12
    assert traj.t[0] == 0.0 and traj.t[-1] == traj.duration


def test_a_long_turn_slows_the_translation_to_end_with_it():
    # the yaw trapezoid at 90 deg/s and 90 deg/s^2: pi / (pi/2) + 1 s, the 0.3 m alone 0.63 s
    t_yaw = (math.pi - 1e-3) / (math.pi / 2) + 1.0
    traj = time_parametrize([[0, 0, 1], [0.3, 0, 1]], 0.0, math.pi - 1e-3, SIM, PCFG)
    assert traj.duration == pytest.approx(t_yaw, abs=1e-6)
    assert traj.profile.duration == pytest.approx(t_yaw, rel=1e-6)  # the translation as long
    moving = (traj.t > 0.2) & (traj.t < traj.duration - 0.2)
    speed = np.linalg.norm(traj.vel, axis=1)
    assert speed[moving].min() > 0.03 and speed.max() < 0.3  # a slow 0.3 m, not a dash and a wait
    assert traj.yaw_rate.max() == pytest.approx(math.pi / 2, rel=1e-3)
    assert_within_limits(traj, SIM)


def test_a_long_turn_holds_position_after_the_translation_without_slow_for_yaw():
    pcfg = PlannerConfig(slow_for_yaw=False)
    traj = time_parametrize([[0, 0, 1], [0.3, 0, 1]], 0.0, math.pi - 1e-3, SIM, pcfg)
    assert traj.duration == pytest.approx((math.pi - 1e-3) / (math.pi / 2) + 1.0, abs=1e-9)
    late = traj.t > 1.0
    assert np.allclose(traj.pos[late], [0.3, 0, 1]) and np.allclose(traj.vel[late], 0.0)
    assert traj.yaw_rate.max() == pytest.approx(math.pi / 2)
    assert_within_limits(traj, SIM)


def test_a_splice_with_a_long_turn_brakes_to_a_slower_cruise_instead_of_waiting():
    traj = time_parametrize([[0, 0, 1], [6, 0, 1]], 0.0, 0.0, SIM, PCFG)
    t_now = 2.0  # cruising at 2 m/s
    here = traj.sample(t_now)[0]
    goal = here + [2.5, 0.0, 0.0]
    new = continue_trajectory(traj, t_now, [lead_point(traj, t_now, SIM), goal], math.pi - 1e-3, SIM, PCFG)
    assert new is not None
    assert new.profile.duration == pytest.approx(new.duration, rel=1e-6)  # no wait at the end
    speed = np.linalg.norm(new.vel, axis=1)
    assert speed[0] == pytest.approx(2.0, abs=1e-6)
    assert speed[(new.t > 1.0) & (new.t < new.duration - 0.5)].min() > 0.1
    fast = continue_trajectory(traj, t_now, [lead_point(traj, t_now, SIM), goal], math.pi - 1e-3, SIM,
                               PlannerConfig(slow_for_yaw=False))
    assert fast.duration == pytest.approx(new.duration, abs=0.06)  # the same turn either way
    assert fast.profile.duration < new.profile.duration - 1.0
    assert_within_limits(new, SIM)


def test_a_short_turn_is_stretched_over_the_translation():
    traj = time_parametrize([[0, 0, 1], [6, 0, 1]], 0.0, -0.5, SIM, PCFG)
    assert traj.duration == pytest.approx(2 / 3 + 4.6667 / 2 + 2 / 3, abs=0.03)
    assert traj.yaw[-1] == pytest.approx(-0.5)
    # the yaw moves over the whole flight, not only at the start
    assert traj.sample(traj.duration / 2)[1] == pytest.approx(-0.25, abs=1e-4)
    assert_within_limits(traj, SIM)


def test_a_single_waypoint_is_a_turn_in_place_along_the_shortest_wrap():
    traj = time_parametrize([[1, 2, 1]], 3.0, -3.0, SIM, PCFG)
    assert np.allclose(traj.pos, [1, 2, 1])
    assert traj.yaw[-1] - traj.yaw[0] == pytest.approx(2 * math.pi - 6.0)
    assert_within_limits(traj, SIM)
    still = time_parametrize([[1, 2, 1], [1, 2, 1]], 0.2, 0.2, SIM, PCFG)
    assert still.duration == 0.0 and len(still.t) == 1


def test_sample_interpolates_and_clamps_to_the_ends():
    traj = time_parametrize(zigzag(5), 0.0, 1.0, SIM, PCFG)
    p, y = traj.sample(-1.0)
    assert np.allclose(p, traj.pos[0]) and y == traj.yaw[0]
    p, y = traj.sample(1e6)
    assert np.allclose(p, traj.pos[-1]) and y == pytest.approx(traj.yaw[-1])
    i = len(traj.t) // 2
    p, y = traj.sample(traj.t[i])
    assert np.allclose(p, traj.pos[i]) and y == pytest.approx(traj.yaw[i])
    # between samples: close to the exact profile
    t_mid = 0.5 * (traj.t[i] + traj.t[i + 1])
    exact = traj.profile.state(np.array([t_mid]))[0][0]
    assert np.linalg.norm(traj.sample(t_mid)[0] - exact) < 1e-4


def test_segment_keeps_the_parents_time_stamps():
    traj = time_parametrize(zigzag(6), 0.0, 1.0, SIM, PCFG)
    seg = traj.segment(1.01, 2.53)
    assert seg.t[0] == pytest.approx(1.01) and seg.t[-1] == pytest.approx(2.53)
    assert seg.duration == pytest.approx(1.52)
    assert np.allclose(seg.pos[0], traj.sample(1.01)[0], atol=1e-4)
    assert np.allclose(seg.pos[-1], traj.sample(2.53)[0], atol=1e-4)


def test_bad_waypoints_raise_input_errors():
    with pytest.raises(OpalInputError, match="waypoints"):
        time_parametrize(np.zeros((0, 3)), 0.0, 0.0, SIM, PCFG)
    with pytest.raises(OpalInputError, match="non-finite"):
        time_parametrize([[0, 0, 0], [np.nan, 0, 0]], 0.0, 0.0, SIM, PCFG)
    with pytest.raises(OpalInputError, match="yaw_end"):
        time_parametrize([[0, 0, 0], [1, 0, 0]], 0.0, math.inf, SIM, PCFG)


# ------------------------------------------------------------------------------ pan


def test_the_pan_takes_five_seconds_and_turns_exactly_a_full_circle():
    dt = PCFG.traj_dt_s
    pan = pan_trajectory([1.0, 2.0, 1.0], 0.7, SIM, dt)
    assert pan.duration == pytest.approx(5.0, abs=dt)
    assert pan.yaw[-1] - pan.yaw[0] == pytest.approx(2 * math.pi, abs=1e-12)
    assert np.allclose(pan.pos, [1.0, 2.0, 1.0]) and np.allclose(pan.vel, 0.0)
    assert_within_limits(pan, SIM)
    # falcon-real: 60 deg/s, 60 deg/s^2 -> 6 s + 1 s
    assert pan_trajectory([0, 0, 1], 0.0, REAL, dt).duration == pytest.approx(7.0, abs=dt)
    back = pan_trajectory([0, 0, 1], 0.0, SIM, dt, angle_rad=-math.pi / 2)
    assert back.yaw[-1] == pytest.approx(-math.pi / 2)


# ------------------------------------------------------------------------------ braking


@pytest.mark.parametrize("t_now", [0.3, 1.4, 2.2, 3.1, 4.0])
def test_braking_stays_on_the_path_ends_at_rest_and_respects_a_max(t_now):
    wp = turn_path(120.0, leg_m=3.0)
    traj = time_parametrize(wp, 0.0, 2.0, SIM, PCFG)
    brake = braking_trajectory(traj, t_now, SIM, PCFG.traj_dt_s)
    p0, yaw0 = traj.sample(t_now)
    assert brake.t[0] == 0.0
    assert np.allclose(brake.pos[0], p0, atol=1e-4) and brake.yaw[0] == pytest.approx(yaw0, abs=1e-4)
    v_now = traj.profile.speed_at(t_now)[2]
    assert np.linalg.norm(brake.vel[0]) == pytest.approx(v_now)
    assert np.allclose(brake.vel[-1], 0.0) and brake.yaw_rate[-1] == pytest.approx(0.0)
    assert_within_limits(brake, SIM)
    reference = dense(traj, 0.001)
    for p in dense(brake, 0.01):
        assert point_polyline_distance(p, reference) < 1e-3
    # it stops no later than the plan would, and at least as hard as the plan decelerates
    assert brake.length <= traj.length - traj.profile.speed_at(t_now)[1] + 1e-9


def test_braking_on_a_straight_line_decelerates_at_a_max():
    traj = time_parametrize([[0, 0, 1], [10, 0, 1]], 0.0, 0.0, SIM, PCFG)
    brake = braking_trajectory(traj, 3.0, SIM, PCFG.traj_dt_s)  # cruising at 2 m/s
    assert brake.duration == pytest.approx(2.0 / 3.0)
    assert brake.length == pytest.approx(4.0 / 6.0)
    assert np.allclose(brake.acc[:-1], [-3.0, 0, 0])


def test_braking_while_hovering_or_panning_holds_position():
    traj = time_parametrize([[0, 0, 1], [2, 0, 1]], 0.0, 0.0, SIM, PCFG)
    end = braking_trajectory(traj, traj.duration, SIM, PCFG.traj_dt_s)
    assert end.duration == 0.0 and np.allclose(end.pos, [2, 0, 1])
    pan = pan_trajectory([0, 0, 1], 0.0, SIM, PCFG.traj_dt_s)
    stop = braking_trajectory(pan, 2.5, SIM, PCFG.traj_dt_s)  # turning at 90 deg/s
    assert stop.duration == pytest.approx(1.0)  # 90 deg/s at 90 deg/s^2
    assert stop.yaw[-1] - stop.yaw[0] == pytest.approx(math.pi / 4)
    assert np.allclose(stop.pos, [0, 0, 1])
    assert_within_limits(stop, SIM)


# ------------------------------------------------------------------------------ splice


def splice_at(traj, t_now, goal, yaw_end, vcfg=SIM):
    lead = lead_point(traj, t_now, vcfg)
    return continue_trajectory(traj, t_now, [lead, goal], yaw_end, vcfg, PCFG)


@pytest.mark.parametrize("t_now", [0.4, 1.0, 2.71, 3.05, 4.2])  # speeding up, cruising, on the arc, slowing
@pytest.mark.parametrize("vcfg", [SIM, REAL], ids=["falcon-sim", "falcon-real"])
def test_a_splice_keeps_position_velocity_and_yaw_continuous(t_now, vcfg):
    traj = time_parametrize(turn_path(90.0, leg_m=4.0), 0.0, 2.5, vcfg, PCFG)
    t_now = t_now * traj.duration / 6.0
    goal = np.array([1.0, 3.0, 1.4])
    new = splice_at(traj, t_now, goal, -2.0, vcfg)
    assert new is not None and new.t[0] == 0.0
    p_old, yaw_old = traj.sample(t_now)
    _, v_old, _, _ = traj.profile.state(np.array([t_now]))
    assert np.allclose(new.pos[0], p_old, atol=1e-6)
    assert np.allclose(new.vel[0], v_old[0], atol=1e-6) and np.linalg.norm(v_old[0]) > 0.1
    assert new.yaw[0] == pytest.approx(yaw_old, abs=1e-6)
    rate_old = traj.yaw_track.at(np.array([t_now]))[1][0]  # exact, between samples too
    assert abs(rate_old) > 0.05 and new.yaw_rate[0] == pytest.approx(rate_old, abs=1e-9)
    assert_within_limits(new, vcfg)
    assert np.allclose(new.pos[-1], goal, atol=1e-9) and np.allclose(new.vel[-1], 0.0)
    assert new.yaw_rate[-1] == pytest.approx(0.0, abs=1e-9)
    assert wrap_angle(new.yaw[-1] + 2.0) == pytest.approx(0.0, abs=1e-9)


def test_a_splice_while_turning_the_other_way_brakes_the_yaw_within_its_limits():
    traj = time_parametrize([[0, 0, 1], [8, 0, 1]], 0.0, 3.0, SIM, PCFG)
    t_now = 1.5  # turning counter-clockwise, towards +3 rad
    assert traj.yaw_rate[np.searchsorted(traj.t, t_now)] > 0.3
    new = splice_at(traj, t_now, [6.0, 0.0, 1.0], -1.5)  # now clockwise: the rate must reverse
    assert new.yaw_rate[0] == pytest.approx(traj.yaw_track.at(np.array([t_now]))[1][0], abs=1e-9)
    assert new.yaw_rate.min() < 0.0
    assert new.yaw[-1] == pytest.approx(traj.sample(t_now)[1] + wrap_angle(-1.5 - traj.sample(t_now)[1]))
    assert_within_limits(new, SIM)


def test_the_lead_point_leaves_room_to_stop_straight_ahead():
    traj = time_parametrize([[0, 0, 1], [10, 0, 1]], 0.0, 0.0, SIM, PCFG)
    assert np.allclose(lead_point(traj, 3.0, SIM), traj.sample(3.0)[0] + [4.0 / 6.0 + 0.3, 0, 0])
    # a reversal at the lead point: stop there, come back
    new = splice_at(traj, 3.0, [2.0, 0.0, 1.0], 0.0)
    assert new is not None and np.linalg.norm(new.vel[0]) == pytest.approx(2.0)
    assert dense(new, 0.001)[:, 0].max() == pytest.approx(lead_point(traj, 3.0, SIM)[0], abs=1e-5)
    assert_within_limits(new, SIM)
    # at rest (the end of the trajectory) the splice starts from rest where it stands
    assert np.allclose(lead_point(traj, traj.duration, SIM), [10, 0, 1])
    still = splice_at(traj, traj.duration, [10.0, 2.0, 1.0], 1.0)
    assert np.allclose(still.vel[0], 0.0) and np.allclose(still.pos[-1], [10, 2, 1])


def test_the_planner_settings_shape_the_knots_the_reversals_and_the_lead_point():
    line = [[0, 0, 1], [1, 0, 1]]
    coarse = time_parametrize(line, 0.0, 0.0, SIM, replace(PCFG, profile_step_m=0.25)).profile
    assert len(coarse.ks) == 5 and np.allclose(np.diff(coarse.ks), 0.25)  # 1 m in steps of 0.25 m
    short = time_parametrize([[0, 0, 1], [0.01, 0, 1]], 0.0, 0.0, SIM,
                             replace(PCFG, profile_min_piece_intervals=5)).profile
    assert len(short.ks) == 6  # a 1 cm line still gets five intervals
    sharp = turn_path(170.0)  # a 170 deg turn: blended by default, a stop within 15 deg of a reversal
    blended = time_parametrize(sharp, 0.0, 0.0, SIM, PCFG)
    stopped = time_parametrize(sharp, 0.0, 0.0, SIM, replace(PCFG, stop_turn_margin_deg=15.0))
    assert (blended.profile.radius > 0).any() and not (stopped.profile.radius > 0).any()
    assert (stopped.profile.kv[1:-1] == 0.0).sum() == 1 and (blended.profile.kv[1:-1] > 0.0).all()  # at rest at the corner
    traj = time_parametrize([[0, 0, 1], [10, 0, 1]], 0.0, 0.0, SIM, PCFG)  # 2 m/s at t = 3 s: brakes in 2/3 m
    far = lead_point(traj, 3.0, SIM, replace(PCFG, splice_lead_margin_m=1.0))
    assert np.allclose(far, traj.sample(3.0)[0] + [4.0 / 6.0 + 1.0, 0, 0])


def test_a_refit_factor_that_never_shrinks_a_corner_is_refused():
    for bad in ("0", "1", "1.5"):
        with pytest.raises(OpalInputError, match="planner.corner_refit_factor must lie in"):
            make_config(sets=[f"planner.corner_refit_factor={bad}"])
    with pytest.raises(OpalInputError, match="planner.profile_step_m must be a positive number"):
        make_config(sets=["planner.profile_step_m=0"])


def test_an_infeasible_splice_is_refused():
    traj = time_parametrize([[0, 0, 1], [10, 0, 1]], 0.0, 0.0, SIM, PCFG)
    here = traj.sample(3.0)[0]  # 2 m/s: 0.67 m to stop
    assert continue_trajectory(traj, 3.0, [here + [0.3, 0, 0], [2.0, 0, 1]], 0.0, SIM, PCFG) is None
    with pytest.raises(OpalInputError, match="ahead along the current velocity"):
        continue_trajectory(traj, 3.0, [here + [1.0, 0.5, 0], [2.0, 0, 1]], 0.0, SIM, PCFG)



def test_the_final_braking_is_the_last_run_of_deceleration():
    traj = time_parametrize([[0, 0, 1], [4, 0, 1]], 0.0, 0.0, SIM, PCFG)
    assert traj.final_braking_s == pytest.approx(SIM.v_max_mps / SIM.a_max_mps2, abs=0.03)  # knots 5 cm apart
    short = time_parametrize([[0, 0, 1], [0.5, 0, 1]], 0.0, 0.0, SIM, PCFG)  # no cruise: half of it brakes
    assert short.final_braking_s == pytest.approx(0.5 * short.profile.duration, abs=0.02)
    assert time_parametrize([[0, 0, 1]], 0.0, 1.0, SIM, PCFG).final_braking_s == 0.0  # a turn in place
