"""Time-parametrised trajectories: blended corners, speed profile, yaw profile (DESIGN.md "Trajectory").

A waypoint path becomes a rest-to-rest trajectory in three steps:

1. Geometry: each interior corner is blended by a circular arc tangent to both segments; its
   trim (corner to tangent point) is at most half of each adjacent segment and its deviation
   from the corner at most ``planner.corner_deviation_m``. A reversal (a turn within
   ``planner.stop_turn_margin_deg`` of 180 deg) is a stop point instead.
2. Speed along the arc length ``s``: ``v <= v_max``, ``v <= sqrt(k a_max r)`` on arcs (the
   centripetal part stays below ``k a_max``), tangential acceleration ``<= sqrt(1 - k^2) a_max``
   on arcs and ``<= a_max`` on lines, so that the total acceleration never exceeds ``a_max``.
   A forward and a backward pass over a fine discretisation of ``s`` (``planner.profile_step_m``)
   give the knot speeds; between knots the tangential acceleration is constant, so the limits
   hold between samples too.
3. Yaw: a rest-to-rest trapezoid (or triangle) along the shortest wrap, at the yaw-rate and
   yaw-acceleration limits, stretched in time over the translation (rates scale by 1/c,
   accelerations by 1/c^2). When the turn needs longer than the translation, the translation is
   slowed to last as long (``planner.slow_for_yaw``, FUEL's and FALCON's ``time_lb``): the
   largest cruise speed cap that makes it so, found by bisection, with a moving start braking
   down to the cap. Without that setting the drone holds its final position until the yaw is done.

``continue_trajectory`` splices a new path onto a moving drone (the periodic re-plan to the same
target): it starts from the current speed instead of rest, straight ahead along the current
velocity to a lead point, and its yaw starts from the current yaw and yaw rate.

Everything is sampled on a uniform grid of ``planner.traj_dt_s`` (last sample exactly at the
end) from the analytic profile: ``vel``, ``acc``, ``yaw_rate`` and ``yaw_acc`` are exact.
Yaw values are continuous (not wrapped), so a full pan reads ``yaw0 -> yaw0 + 2 pi``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from opal_explore.config import PlannerConfig, VehicleConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import wrap_angle
from opal_explore.planning.speed_profile import (
    PathProfile,
    build_profile,
    clean_waypoints,
    knot_times,
    polyline_profile,
)
from opal_explore.planning.yaw_profile import (
    AnyYaw,
    ContinuedYaw,
    DecelYaw,
    YawProfile,
    YawSequence,
    YawTrack,
    yaw_limits,
)


def _time_grid(duration: float, dt: float) -> np.ndarray:
    """Uniform samples 0, dt, 2 dt, ... with the last one exactly at ``duration``."""
    if not (dt > 0 and math.isfinite(dt)):
        raise OpalInputError(f"trajectory time step must be a positive number, got {dt!r}")
    if duration <= 0.0:
        return np.zeros(1)
    n = int(math.floor(duration / dt + 1e-9))
    t = np.arange(n + 1, dtype=np.float64) * dt
    if duration - t[-1] > 1e-9:
        t = np.append(t, duration)
    else:
        t[-1] = duration
    return t


# ---------------------------------------------------------------------------------------------
# Trajectory
# ---------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """A sampled, time-parametrised trajectory with yaw.

    Samples are uniform in time (``planner.traj_dt_s``; the last is exactly at the end). ``yaw``
    is continuous (not wrapped). ``s`` is the arc length travelled along the path. Trajectories
    built here start at ``t = 0``; ``segment`` keeps the time stamps of its parent.
    """

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray  # (N, 3) m/s
    acc: np.ndarray  # (N, 3) m/s^2
    yaw: np.ndarray  # (N,) rad, continuous
    yaw_rate: np.ndarray  # (N,) rad/s
    yaw_acc: np.ndarray | None = None  # (N,) rad/s^2 (None: finite differences of yaw_rate)
    s: np.ndarray | None = None  # (N,) m travelled along the path
    profile: PathProfile | None = field(default=None, repr=False, compare=False)
    yaw_track: YawTrack | None = field(default=None, repr=False, compare=False)  # exact yaw profile

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        """Path length flown (m)."""
        if self.s is not None:
            return float(self.s[-1] - self.s[0])
        return float(np.sum(np.linalg.norm(np.diff(self.pos, axis=0), axis=1)))

    @property
    def translation_s(self) -> float:
        """How long the translation lasts (a yaw turn may go on at rest after it)."""
        return self.profile.duration if self.profile is not None else self.duration

    @cached_property
    def final_braking_s(self) -> float:
        """How long the translation's last deceleration lasts (the run of braking intervals
        that ends at rest); 0 without a path profile."""
        prof = self.profile
        if prof is None:
            return 0.0
        i = prof.ka.shape[0]
        while i > 0 and prof.ka[i - 1] < -1e-9:
            i -= 1
        return float(prof.kt[-1] - prof.kt[i])

    def length_after(self, t: float) -> float:
        """Path length (m) still to fly after time t."""
        if self.profile is not None:
            return float(self.profile.ks[-1]) - self.profile.speed_at(float(t))[1]
        if self.s is not None:
            return float(self.s[-1] - np.interp(t, self.t, self.s))
        return 0.0

    def _interp(self, t: float) -> tuple[int, float, float]:
        """(sample index i, h, fraction) of time t, clamped to the ends."""
        n = self.t.shape[0]
        t = min(max(float(t), float(self.t[0])), float(self.t[-1]))
        i = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, max(0, n - 2)))
        if n == 1:
            return 0, 0.0, 0.0
        h = float(self.t[i + 1] - self.t[i])
        return i, h, (t - float(self.t[i])) / h if h > 0 else 0.0

    def sample(self, t: float) -> tuple[np.ndarray, float]:
        """(pos (3,), yaw) at time t, clamped to the ends: exact from the path and yaw profiles
        when the trajectory has them, else cubic Hermite between samples."""
        if self.profile is not None and self.yaw_track is not None:
            tt = np.array([min(max(float(t), float(self.t[0])), float(self.t[-1]))])
            return self.profile.state(tt)[0][0], float(self.yaw_track.at(tt)[0][0])
        i, h, x = self._interp(t)
        if self.t.shape[0] == 1:
            return self.pos[0].copy(), float(self.yaw[0])
        h00 = 2 * x**3 - 3 * x**2 + 1
        h10 = x**3 - 2 * x**2 + x
        h01 = -2 * x**3 + 3 * x**2
        h11 = x**3 - x**2
        pos = (h00 * self.pos[i] + h10 * h * self.vel[i] + h01 * self.pos[i + 1]
               + h11 * h * self.vel[i + 1])
        yaw = (h00 * self.yaw[i] + h10 * h * self.yaw_rate[i] + h01 * self.yaw[i + 1]
               + h11 * h * self.yaw_rate[i + 1])
        return pos, float(yaw)

    def segment(self, t0: float, t1: float) -> Trajectory:
        """The part between t0 and t1 (clamped), with interpolated end samples and the parent's
        time stamps."""
        lo, hi = float(self.t[0]), float(self.t[-1])
        t0 = min(max(float(t0), lo), hi)
        t1 = min(max(float(t1), t0), hi)
        inner = np.nonzero((self.t > t0 + 1e-12) & (self.t < t1 - 1e-12))[0]
        ts = np.concatenate([[t0], self.t[inner], [t1]]) if t1 > t0 else np.array([t0])
        yaw = np.array([self.sample(t)[1] for t in ts])

        def lin(a: np.ndarray | None) -> np.ndarray | None:
            if a is None:
                return None
            if a.ndim == 1:
                return np.interp(ts, self.t, a)
            return np.stack([np.interp(ts, self.t, a[:, c]) for c in range(a.shape[1])], axis=1)

        if self.profile is not None:  # exact states on the path
            pos, vel, acc, s = self.profile.state(ts)
        else:
            pos = np.array([self.sample(t)[0] for t in ts])
            vel, acc, s = lin(self.vel), lin(self.acc), lin(self.s)
        return Trajectory(t=ts, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=lin(self.yaw_rate),
                          yaw_acc=lin(self.yaw_acc), s=s, profile=self.profile, yaw_track=self.yaw_track)


def _assemble(t: np.ndarray, pos, vel, acc, s, yaw0: float, yaw_prof: AnyYaw,
              profile: PathProfile | None) -> Trajectory:
    track = YawTrack(float(yaw0), yaw_prof)
    yaw, rate, yacc = track.at(t)
    return Trajectory(t=t, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=rate, yaw_acc=yacc,
                      s=s, profile=profile, yaw_track=track)


def state_at(traj: Trajectory, t: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(position, velocity, yaw, yaw rate) of a trajectory at time t: exact from its path and yaw
    profiles when it has them (see ``Trajectory.sample``), else interpolated from the samples."""
    t = min(max(float(t), float(traj.t[0])), float(traj.t[-1]))
    tt = np.array([t])
    pos, yaw = traj.sample(t)
    if traj.profile is not None:
        vel = traj.profile.state(tt)[1][0]
    else:
        vel = np.array([np.interp(t, traj.t, traj.vel[:, c]) for c in range(3)])
    if traj.yaw_track is not None:
        rate = float(traj.yaw_track.at(tt)[1][0])
    else:
        rate = float(np.interp(t, traj.t, traj.yaw_rate))
    return pos, vel, yaw, rate


def _hold(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
    n = t.shape[0]
    return np.repeat(p[None, :], n, axis=0), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)


def _sweep_then(turns, yaw_start: float, yaw_end: float, rate_now: float, rate_max: float,
                acc_max: float) -> YawSequence:
    """The yaw of an in-flight pan: (a turning yaw braked to rest,) the sweep's ``turns``, then
    the shortest turn to ``yaw_end``."""
    head = YawSequence.through(turns, rate_max, acc_max, rate_now)
    last = wrap_angle(float(yaw_end) - (float(yaw_start) + head.delta))
    return YawSequence((*head.pieces, YawProfile.fastest(float(last), rate_max, acc_max)))


def time_parametrize(waypoints, yaw_start: float, yaw_end: float, vehicle_cfg: VehicleConfig,
                     planner_cfg: PlannerConfig, corner_dev: np.ndarray | None = None,
                     yaw_turns: tuple[float, ...] = ()) -> Trajectory:
    """Rest-to-rest trajectory through ``waypoints`` (N, 3) from ``yaw_start`` to ``yaw_end``.

    Corners are blended (see the module docstring); v_max, a_max, the yaw rate and the yaw
    acceleration hold everywhere. Duration = max(translation, yaw turn). A single waypoint
    gives a turn in place. ``corner_dev``: per waypoint, see :func:`refit_corners`.
    ``yaw_turns`` (signed rad): an in-flight pan's sweep, turned at the limits from the start
    before the turn to ``yaw_end`` (not stretched; a translation shorter than it is slowed
    with ``planner.slow_for_yaw``).
    """
    p = clean_waypoints(waypoints)
    for name, val in (("yaw_start", yaw_start), ("yaw_end", yaw_end)):
        if not math.isfinite(float(val)):
            raise OpalInputError(f"{name} must be a finite angle, got {val!r}")
    rate_max, acc_max = yaw_limits(vehicle_cfg)
    yaw_prof: AnyYaw
    if yaw_turns:
        yaw_prof = _sweep_then(yaw_turns, yaw_start, yaw_end, 0.0, rate_max, acc_max)
    else:
        yaw_prof = YawProfile.fastest(wrap_angle(float(yaw_end) - float(yaw_start)), rate_max, acc_max)
    t_lb = yaw_prof.duration if planner_cfg.slow_for_yaw else 0.0
    profile = build_profile(p, vehicle_cfg, planner_cfg, 0.0, corner_dev, t_lb) if p.shape[0] >= 2 else None
    t_trans = profile.duration if profile is not None else 0.0
    duration = max(t_trans, yaw_prof.duration)
    yaw_prof = yaw_prof.stretched(t_trans)
    t = _time_grid(duration, planner_cfg.traj_dt_s)
    if profile is None:
        pos, vel, acc, s = _hold(p[0], t)
    else:
        pos, vel, acc, s = profile.state(t)
    return _assemble(t, pos, vel, acc, s, float(yaw_start), yaw_prof, profile)


def pan_trajectory(pos, yaw_start: float, vehicle_cfg: VehicleConfig, dt: float,
                   angle_rad: float = 2.0 * math.pi) -> Trajectory:
    """Turn in place by ``angle_rad`` (signed, counter-clockwise positive) with the yaw trapezoid
    at the yaw-rate and yaw-acceleration limits (falcon-sim: 360 deg in 5.0 s)."""
    p = np.asarray(pos, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OpalInputError(f"pan position must be 3 finite numbers, got {pos!r}")
    rate_max, acc_max = yaw_limits(vehicle_cfg)
    yaw_prof = YawProfile.fastest(float(angle_rad), rate_max, acc_max)
    t = _time_grid(yaw_prof.duration, dt)
    return _assemble(t, *_hold(p, t), float(yaw_start), yaw_prof, None)


def sweep_trajectory(pos, yaw_start: float, turns: tuple[float, ...], vehicle_cfg: VehicleConfig,
                     dt: float) -> Trajectory:
    """Turn in place by each of ``turns`` (signed rad) in order, each a rest-to-rest trapezoid at
    the yaw limits (a partial pan: the turns that see the unknown sectors)."""
    p = np.asarray(pos, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OpalInputError(f"pan position must be 3 finite numbers, got {pos!r}")
    rate_max, acc_max = yaw_limits(vehicle_cfg)
    yaw_prof = YawSequence.through(turns, rate_max, acc_max)
    t = _time_grid(yaw_prof.duration, dt)
    return _assemble(t, *_hold(p, t), float(yaw_start), yaw_prof, None)


def refit_corners(build: Callable[[np.ndarray | None], Trajectory | None],
                  blocked: Callable[[np.ndarray], np.ndarray],
                  planner_cfg: PlannerConfig | None = None) -> tuple[Trajectory | None, bool]:
    """The trajectory ``build(corner_dev)`` whose samples ``blocked`` (a mask per sample) all
    accept, and whether some corner had to blend less than the setting.

    A blended corner cuts inside the polyline and so may enter the clearance the grid path kept.
    Only the corners whose arcs hold blocked samples are refitted, each blending
    ``planner.corner_refit_factor`` as much (a quarter), then (below
    ``planner.corner_min_blend_m``, 1 cm) stopping at its waypoint; the other corners keep their
    arcs, so a door frame does not slow the turns in the open room around it. ``build(None)``
    uses the setting everywhere; None from ``build`` (an infeasible splice) is returned as is.
    ``planner_cfg``: the mission's planner settings (default: ``PlannerConfig()``'s)."""
    pcfg = PlannerConfig() if planner_cfg is None else planner_cfg
    factor, min_blend = float(pcfg.corner_refit_factor), float(pcfg.corner_min_blend_m)
    traj = build(None)
    fell_back = False
    while traj is not None and traj.profile is not None:
        mask = np.asarray(blocked(traj.pos), dtype=bool)
        if not mask.any():
            break
        prof = traj.profile
        hit = prof.corner[prof.piece_at(traj.t[mask])]
        hit = np.unique(hit[hit >= 0])  # an arc's corner has a deviation above 0
        if hit.size == 0:  # a line leaves the clearance: the polyline itself, not a blend
            break
        dev = prof.dev.copy()
        dev[hit] = np.where(dev[hit] * factor >= min_blend, dev[hit] * factor, 0.0)
        fell_back = True
        traj = build(dev)
    return traj, fell_back


def lead_point(traj: Trajectory, t_now: float, vehicle_cfg: VehicleConfig,
               planner_cfg: PlannerConfig | None = None) -> np.ndarray:
    """Where a splice at ``t_now`` leaves the current heading: straight ahead along the current
    velocity by the braking distance v^2 / (2 a_max) plus ``planner.splice_lead_margin_m`` (for
    the corner blended there; ``planner_cfg`` default: ``PlannerConfig()``'s), so that the drone
    can stop at it; the current position when at rest."""
    margin = float((PlannerConfig() if planner_cfg is None else planner_cfg).splice_lead_margin_m)
    pos, vel, _, _ = state_at(traj, t_now)
    v = float(np.linalg.norm(vel))
    if v <= 1e-9:
        return pos
    return pos + vel / v * (v * v / (2.0 * float(vehicle_cfg.a_max_mps2)) + margin)


def continue_trajectory(traj: Trajectory, t_now: float, path, yaw_end: float,
                        vehicle_cfg: VehicleConfig, planner_cfg: PlannerConfig,
                        corner_dev: np.ndarray | None = None,
                        yaw_turns: tuple[float, ...] = ()) -> Trajectory | None:
    """Leave ``traj`` at ``t_now`` without stopping: from its state there (position, velocity,
    yaw, yaw rate, all continuous) through ``path`` (N, 3) to rest at ``path[-1]`` with ``yaw_end``.

    While moving, ``path[0]`` must lie straight ahead along the current velocity (else
    OpalInputError): :func:`lead_point` gives one far enough to stop at. Corners
    are blended as in :func:`time_parametrize`; v_max, a_max and the yaw limits hold everywhere.
    The yaw goes from the current yaw and rate to ``yaw_end`` (shortest wrap) at rest, stretched
    over the translation when it is faster; when slower, the translation is slowed to match
    (``planner.slow_for_yaw``; else the drone holds its final position until it is done). Starts at t = 0. Returns None when the current speed cannot be kept at the
    start (the first leg is too short to slow down for what follows): the splice is infeasible.
    ``corner_dev``: per waypoint of the cleaned path with the current position first, see
    :func:`refit_corners`. ``yaw_turns``: an in-flight pan's sweep (see :func:`time_parametrize`),
    after the current yaw rate is braked to rest.
    """
    if not math.isfinite(float(yaw_end)):
        raise OpalInputError(f"yaw_end must be a finite angle, got {yaw_end!r}")
    p_now, vel, yaw_now, rate_now = state_at(traj, t_now)
    v0 = float(np.linalg.norm(vel))
    p = clean_waypoints(np.vstack([p_now, clean_waypoints(path)]))
    if v0 > 1e-9:
        first = p[1] - p[0] if p.shape[0] >= 2 else np.zeros(3)
        n = float(np.linalg.norm(first))
        if n == 0.0 or float(first @ vel) / (n * v0) < 1.0 - 1e-9:
            raise OpalInputError("continue_trajectory: path[0] must lie ahead along the current velocity")
    rate_max, acc_max = yaw_limits(vehicle_cfg)
    delta = wrap_angle(float(yaw_end) - yaw_now)
    sweep = _sweep_then(yaw_turns, yaw_now, yaw_end, rate_now, rate_max, acc_max) if yaw_turns else None
    t_yaw = (sweep.duration if sweep is not None
             else ContinuedYaw.shortest_duration(delta, rate_now, rate_max, acc_max))
    profile = None
    if p.shape[0] >= 2:
        profile = build_profile(p, vehicle_cfg, planner_cfg, v0, corner_dev,
                                 t_yaw if planner_cfg.slow_for_yaw else 0.0)
        if profile.kv[0] < v0 * (1.0 - 1e-9):
            return None
    t_trans = profile.duration if profile is not None else 0.0
    duration = max(t_trans, t_yaw)
    yaw_prof = sweep if sweep is not None else ContinuedYaw.solve(delta, rate_now, duration, rate_max, acc_max)
    assert yaw_prof is not None  # duration is at least the shortest one
    t = _time_grid(duration, planner_cfg.traj_dt_s)
    if profile is None:
        pos, vel_s, acc, s = _hold(p[0], t)
    else:
        pos, vel_s, acc, s = profile.state(t)
    return _assemble(t, pos, vel_s, acc, s, yaw_now, yaw_prof, profile)


def braking_trajectory(traj: Trajectory, t_now: float, vehicle_cfg: VehicleConfig,
                       dt: float) -> Trajectory:
    """Stop along the remaining path from the state at ``t_now``, as hard as the limits allow
    (a_max on lines, the tangential share on arcs, so the total stays <= a_max), and bring a
    turning yaw to rest at the yaw-acceleration limit. Starts at t = 0.

    If the path ran out first (numerically only: the rest-to-rest plan always leaves room) it
    stops at the path end. Trajectories without a path profile (pans, hand-made ones) brake along
    their sampled positions.
    """
    t_now = min(max(float(t_now), float(traj.t[0])), float(traj.t[-1]))
    p_now, _, yaw_now, rate_now = state_at(traj, t_now)
    _, yaw_acc_max = yaw_limits(vehicle_cfg)
    yaw_prof = YawProfile(0.0, 0.0, 0.0, 0.0, 0.0)
    if abs(rate_now) > 1e-12:
        t_y = abs(rate_now) / yaw_acc_max
        delta = math.copysign(0.5 * abs(rate_now) * t_y, rate_now)
        yaw_prof = DecelYaw(delta, t_y, 0.0, abs(rate_now), yaw_acc_max)

    prof = traj.profile
    if prof is not None:
        i, s_now, v_now = prof.speed_at(t_now)
        base = prof
    else:
        v_now = float(np.linalg.norm(np.array([np.interp(t_now, traj.t, traj.vel[:, c])
                                               for c in range(3)])))
        ahead = traj.pos[traj.t > t_now]
        base = polyline_profile(np.vstack([p_now[None, :], ahead]), v_now,
                                 float(vehicle_cfg.a_max_mps2)) if v_now > 1e-9 and len(ahead) else None
        i, s_now = 0, 0.0

    if base is None or v_now <= 1e-9:
        t = _time_grid(yaw_prof.duration, dt)
        return _assemble(t, *_hold(np.asarray(p_now), t), yaw_now, yaw_prof, None)

    # knots from s_now: decelerate at each interval's tangential limit until at rest
    ks = [s_now]
    kv = [v_now]
    klim: list[float] = []
    kpiece: list[int] = []
    m = base.ks.shape[0]
    j = i
    while True:
        lim = float(base.klim[j])
        s_next = float(base.ks[j + 1])
        ds = s_next - ks[-1]
        v2 = kv[-1] ** 2 - 2.0 * lim * ds
        klim.append(lim)
        kpiece.append(int(base.kpiece[j]))
        if v2 <= 0.0:
            ks.append(ks[-1] + kv[-1] ** 2 / (2.0 * lim))
            kv.append(0.0)
            break
        if j + 1 >= m - 1:  # path end reached while still moving: stop at its end
            ks.append(s_next)
            kv.append(0.0)
            break
        ks.append(s_next)
        kv.append(math.sqrt(v2))
        j += 1
    ks_a, kv_a = np.asarray(ks), np.asarray(kv)
    kt, ka = knot_times(ks_a, kv_a)
    brake = PathProfile(kind=base.kind, s0=base.s0, length=base.length, p0=base.p0, d=base.d,
                           center=base.center, u=base.u, w=base.w, radius=base.radius, ks=ks_a, kv=kv_a,
                           kt=kt, ka=ka, klim=np.asarray(klim), kpiece=np.asarray(kpiece, dtype=np.int64),
                           corner=base.corner, dev=base.dev)
    duration = max(brake.duration, yaw_prof.duration)
    t = _time_grid(duration, dt)
    pos, vel, acc, s = brake.state(t)
    return _assemble(t, pos, vel, acc, s - s_now, yaw_now, yaw_prof, brake)


def check_limits(traj: Trajectory, vehicle_cfg: VehicleConfig, tol: float = 1e-6,
                 finite_differences: bool = False) -> dict:
    """Largest speed, acceleration, yaw rate and yaw acceleration of a trajectory, and whether
    they stay within the vehicle's limits (relative tolerance ``tol``).

    Analytic arrays by default; ``finite_differences=True`` uses differences of the samples
    (mean values over each step, so they are bounded by the analytic maxima).
    """
    if finite_differences or traj.yaw_acc is None:
        h = np.diff(traj.t)
        h = np.where(h > 0, h, np.inf)
    if finite_differences:
        speed = np.linalg.norm(np.diff(traj.pos, axis=0), axis=1) / h
        acc = np.linalg.norm(np.diff(traj.vel, axis=0), axis=1) / h
        yaw_rate = np.abs(np.diff(traj.yaw)) / h
        yaw_acc = np.abs(np.diff(traj.yaw_rate)) / h
    else:
        speed = np.linalg.norm(traj.vel, axis=1)
        acc = np.linalg.norm(traj.acc, axis=1)
        yaw_rate = np.abs(traj.yaw_rate)
        yaw_acc = np.abs(traj.yaw_acc) if traj.yaw_acc is not None else np.abs(np.diff(traj.yaw_rate)) / h

    def peak(a: np.ndarray) -> float:
        return float(a.max()) if a.size else 0.0

    out = {
        "max_speed_mps": peak(speed),
        "max_acc_mps2": peak(acc),
        "max_yaw_rate_dps": math.degrees(peak(yaw_rate)),
        "max_yaw_acc_dps2": math.degrees(peak(yaw_acc)),
    }
    limits = {
        "max_speed_mps": vehicle_cfg.v_max_mps,
        "max_acc_mps2": vehicle_cfg.a_max_mps2,
        "max_yaw_rate_dps": vehicle_cfg.yaw_rate_max_dps,
        "max_yaw_acc_dps2": vehicle_cfg.yaw_acc_max_dps2,
    }
    violations = [k for k, lim in limits.items() if out[k] > lim * (1.0 + tol) + tol]
    out["violations"] = violations
    out["ok"] = not violations
    return out
