"""The mission loop: an FSM over a simulated clock that flies a strategy through a scene.

States: ``plan`` (a decision epoch, the drone hovers), ``pan`` (360-degree turn in place),
``execute`` (flying a trajectory), ``recover`` (a look-around turn when nothing is reachable),
``finish``. Time accounting follows the paper (Sec. IV-D) and DESIGN.md:

    T_elapsed = T_exec + T_pan + T_compute

``T_exec`` and ``T_pan`` are simulated from the trajectories; ``T_compute`` is the measured wall
time of the decision epochs the drone hovers for. A strategy also decides *in flight*, on its
triggers (``Strategy.triggers``: a timer, the target nearly reached or its frontier covered, a
long plan truncated): the new plan is spliced on from the moving state at a time the simulation
fixes, and that planning overlaps the motion (``time_planning_in_flight_s``, not T_compute); a
pan or a finish decided in flight brakes first. Map integration and frontier updates during
motion, and re-plans to the same target (when blocked: a splice, else brake and plan from rest;
every ``planner.replan_period_s``: splice a shorter path on without stopping), are timed apart as
``time_onboard_s``. Depth frames are taken on the *motion* clock (every 1/rate s of flight or
pan), so no motion ever depends on wall time: a run is reproducible from its seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numba.core import event as numba_event

from opal_explore.belief import Belief, Decision, PanFrame, Target, YawSweep
from opal_explore.camera import CameraModel, LidarModel
from opal_explore.config import Config, require_rgb_camera, rgb_camera, sensor_view
from opal_explore.frontiers.finder import FrontierFinder
from opal_explore.geometry import Pose, wrap_angle
from opal_explore.mapping.occupancy import OccupancyMap
from opal_explore.observable import compute_observable
from opal_explore.planning.search import GridPlanner, escape_voxels, segment_free, shortcut
from opal_explore.planning.trajectory import (
    Trajectory,
    braking_trajectory,
    continue_trajectory,
    lead_point,
    pan_trajectory,
    refit_corners,
    state_at,
    sweep_trajectory,
    time_parametrize,
)
from opal_explore.planning.yaw_profile import YawSequence
from opal_explore.sensing.raycast import render_depth, render_rgb
from opal_explore.sim.collision import CollisionChecker
from opal_explore.sim.mission_metrics import MissionMetrics
from opal_explore.sim.sensor import LidarSensor, TurnSensor, mount_yaw, render_into_map, turn_weight
from opal_explore.strategies.base import Strategy
from opal_explore.world.scene import Scene


def llm_metrics(llm: dict[str, Any] | None) -> dict[str, Any]:
    """metrics.json's model fields: queries, fallbacks, the fallback share (fallbacks / queries) and
    its flag (share above ``llm.fallback_flag_share``) for every method (0 without a model);
    provider, model, cache hits, tokens (where the server reports them) and latency with one."""
    if not llm:
        return {"llm_queries": 0, "llm_fallbacks": 0, "llm_fallback_share": 0.0, "llm_fallback_flag": False}
    return {"llm_queries": llm["queries"], "llm_fallbacks": llm["fallbacks"],
            "llm_fallback_share": llm["fallback_share"], "llm_fallback_flag": llm["fallback_flag"],
            "llm_provider": llm["provider"], "llm_model": llm["model"], "llm_cache_hits": llm["cache_hits"],
            "llm_prompt_tokens": llm["prompt_tokens"], "llm_completion_tokens": llm["completion_tokens"],
            "llm_latency_s": llm["latency_s"]}


class MissionObserver(Protocol):
    """Watches a mission (viz.rerun_log logs it to rerun). Called outside the mission's clocks:
    an observer's wall time counts in ``wall_s`` only, never in a simulated or onboard time."""

    def frame(self, mission: Mission, pose: Pose, state: str, depth: np.ndarray) -> None:
        """After each depth frame is integrated (state: execute, pan or recover)."""

    def pan(self, mission: Mission, xyz: np.ndarray) -> None:
        """When a 360-degree pan starts at ``xyz``."""

    def decision(self, mission: Mission, record: dict[str, Any], traj: Trajectory | None) -> None:
        """After each recorded decision (the decisions.jsonl entry) with the trajectory flown."""


def fit_trajectory(path: np.ndarray, yaw_start: float, yaw_end: float, vcfg, pcfg,
                   blocked: Callable[[np.ndarray], np.ndarray],
                   yaw_turns: tuple[float, ...] = ()) -> tuple[Trajectory, bool]:
    """The trajectory through the waypoints ``path`` whose samples ``blocked`` (a mask per
    sample) all accept, and whether some corner had to blend less than
    ``planner.corner_deviation_m``: a blended corner that cuts into the clearance the grid path
    kept would make the check in flight brake and re-plan the same corner again and again, so
    that corner alone is refitted (:func:`~opal_explore.planning.trajectory.refit_corners`; the
    shortcut polyline itself is traversable). ``yaw_turns``: an in-flight pan's sweep on the way."""
    traj, fell_back = refit_corners(
        lambda dev: time_parametrize(path, yaw_start, yaw_end, vcfg, pcfg, dev, yaw_turns), blocked, pcfg)
    assert traj is not None  # a rest-to-rest trajectory always exists
    return traj, fell_back


@dataclass
class MissionResult:
    metrics: MissionMetrics
    curve: np.ndarray  # (N, 3): distance_m, time_s, coverage_pct, one row per integrated frame
    trajectory: np.ndarray  # (M, 6): t_s, x, y, z, yaw, state code, one row per frame
    decisions: list[dict[str, Any]]
    pan_positions: np.ndarray  # (P, 3)
    omap: OccupancyMap
    evidence: dict[str, dict[str, bytes]] = field(default_factory=dict)  # evidence/<folder>/<file>


@dataclass
class _Clock:
    exec_s: float = 0.0
    pan_s: float = 0.0
    compute_s: float = 0.0
    onboard_s: float = 0.0

    @property
    def elapsed_s(self) -> float:
        return self.exec_s + self.pan_s + self.compute_s

    @property
    def motion_s(self) -> float:
        return self.exec_s + self.pan_s


STATE_CODES = {"execute": 0, "pan": 1, "recover": 2}


@dataclass
class _Leg:
    """What the in-flight triggers have asked already on the plan being flown."""

    start_motion_s: float
    start_distance_m: float
    period_s: float
    near_end_asked: bool = False
    near_end_again_motion_s: float = math.inf  # after a keep: near_end asks again from then
    covered_asked: bool = False
    truncate_asked: bool = False
    next_timer_motion_s: float = math.inf

    def __post_init__(self) -> None:
        self.decided(self.start_motion_s)

    def decided(self, motion_s: float) -> None:
        """A decision was taken at ``motion_s``: the timer counts from there (FUEL's t_cur)."""
        self.next_timer_motion_s = motion_s + self.period_s if self.period_s > 0 else math.inf


class _CompileCounter(numba_event.Listener):
    """Counts numba compilations (a kernel loaded from the cache is not one)."""

    def __init__(self) -> None:
        self.compiled = 0

    def on_start(self, event: numba_event.Event) -> None:
        self.compiled += 1

    def on_end(self, event: numba_event.Event) -> None:
        """Nothing to count at a compilation's end (numba's Listener asks for both hooks)."""


def _same_target(a: Target, b: Target) -> bool:
    """Whether a decision in flight keeps the target being flown to (nothing to re-plan)."""
    return (a.kind == b.kind and a.frontier_id == b.frontier_id and a.node == b.node
            and bool(np.linalg.norm(np.asarray(a.position, dtype=float) - np.asarray(b.position, dtype=float)) < 1e-6))


@dataclass
class Mission:
    scene: Scene
    cfg: Config
    strategy: Strategy
    start_xyz: np.ndarray
    seed: int = 0
    start_index: int | None = None
    method: str = ""
    progress: Callable[[float, float, float], None] | None = None  # (coverage %, distance m, t s)
    observer: MissionObserver | None = None
    _curve: list[tuple[float, float, float]] = field(default_factory=list, init=False)
    _traj: list[tuple[float, ...]] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.cfg = cfg = replace(self.cfg, frontier=self.strategy.frontier_settings(self.cfg))  # a method's own finder
        grid = self.scene.grid
        self.camera = CameraModel(cfg.camera)
        self.omap = OccupancyMap(grid, cfg.map)
        self.finder = FrontierFinder(grid, cfg.frontier, cfg.camera, cfg.map, view=sensor_view(cfg))
        self.planner = GridPlanner(grid)
        self.collision = CollisionChecker(self.scene, cfg.vehicle.body_radius_m)
        self.observable = compute_observable(self.scene, cfg, self.start_xyz)
        obs = self.observable.mask.ravel()
        self._observable = obs
        self._observable_total = int(obs.sum())
        self._observable_known = 0
        rng = np.random.default_rng(self.seed)
        self.pose = Pose.from_xyz(np.asarray(self.start_xyz, dtype=float), float(rng.uniform(-math.pi, math.pi)))
        self.clock = _Clock()
        self.distance_m = 0.0
        self.sensor_kind = cfg.sensor.kind  # camera | spinning | lidar (config.SensorConfig)
        self._lidar = LidarSensor(LidarModel(cfg.sensor)) if self.sensor_kind == "lidar" else None
        self._frame_dt = 1.0 / (cfg.sensor.lidar_rate_hz if self._lidar is not None else cfg.camera.rate_hz)
        self._next_frame_motion_s = self._frame_dt
        self._pending_box: tuple[np.ndarray, np.ndarray] | None = None
        self.map_changes: list[tuple[np.ndarray, np.ndarray]] = []  # every refreshed change box, in order
        self._epoch_ms: list[float] = []  # compute of each decision epoch (ms), for the per-decision median
        self._last_frontier_motion_s = 0.0
        self._next_replan_motion_s = math.inf  # motion time of the next periodic re-plan
        self.triggers = self.strategy.triggers(cfg)
        self._planning_in_flight_s = 0.0  # wall time of the decisions taken in flight (overlaps motion)
        self._in_flight_triggers: dict[str, int] = {}  # decisions in flight by trigger
        self._arrived_for: Target | None = None  # the target whose arrival was reported last
        self._moving = False  # faster than sim.stop_speed_mps (for counting stops)
        self._braking = False  # flying a braking manoeuvre (a stop then is a "brake")
        self._stop_causes = {"arrival": 0, "reversal": 0, "brake": 0}
        self.decisions: list[dict[str, Any]] = []
        self.pan_positions: list[np.ndarray] = []
        self.given_up: set[int] = set()
        self._attempts: dict[int, int] = {}
        self._look_positions: list[np.ndarray] = []
        self._trace: list[np.ndarray] = []
        self._pan_frames: list[PanFrame] = []
        self._waypoints = np.zeros((0, 3))  # of the last trajectory planned (_trajectory_to)
        self.counts = {"pans": 0, "collisions": 0, "frames": 0, "replans": 0,
                       "replans_periodic": 0, "corner_fallbacks": 0, "look_arounds": 0,
                       "decision_epochs": 0, "validation_fallbacks": 0, "stops": 0,
                       "decisions_in_flight": 0, "in_flight_keeps": 0, "in_flight_switches": 0,
                       "in_flight_turnbacks": 0,
                       "in_flight_stops": 0, "splice_failures": 0, "replans_in_flight": 0,
                       "frames_unchanged": 0}
        self._colliding = False
        weight = (turn_weight(self.camera, cfg.vehicle.yaw_rate_max_dps, cfg.camera.rate_hz)
                  if cfg.sim.panorama_weighted else 1.0)
        self._turn = (TurnSensor(self.camera, cfg.sim.panorama_col_oversample, cfg.sim.panorama_row_oversample,
                                 weight) if cfg.sim.pan_panorama and self.sensor_kind == "camera" else None)
        self._free_pans = 0  # pans asked of a 360-degree LiDAR (zero time; OPAL's own skips are the strategy's)
        self._look_render_s = 0.0  # wall time of look_frames rendered inside a decision: sensing, not T_compute
        if self.strategy.wants_rgb:  # a selector reading RGB frames needs a camera on board
            require_rgb_camera(cfg, f"method {self.method or self.strategy.name}")
        self._sensed: tuple[Pose, np.ndarray | None] | None = None  # the last pose sensed, its depth frame
        self._rays_cast = 0  # rays rendered into the map

    # -- sensing ------------------------------------------------------------------------------

    def _absorb(self, upd) -> None:
        if upd.box_lo is not None:
            lo, hi = np.asarray(upd.box_lo), np.asarray(upd.box_hi)
            if self._pending_box is None:
                self._pending_box = (lo.copy(), hi.copy())
            else:
                self._pending_box = (np.minimum(self._pending_box[0], lo), np.maximum(self._pending_box[1], hi))
        if len(upd.newly_known):
            self._observable_known += int(self._observable[upd.newly_known].sum())

    def changed_box_since(self, n_changes: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The inclusive voxel box holding every map change after the first ``n_changes``
        entries of ``map_changes``, the change not yet refreshed included (None: no change).
        An observer logs the map incrementally with it (viz.rerun_log.MapTiles)."""
        boxes = self.map_changes[n_changes:] + ([self._pending_box] if self._pending_box is not None else [])
        if not boxes:
            return None
        return (np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0))

    @property
    def coverage_pct(self) -> float:
        return 100.0 * self._observable_known / max(1, self._observable_total)

    def _frame(self, pose: Pose, state: str, turn: TurnSensor | None = None) -> None:
        """Render a depth frame at the pose, integrate it, record curve and trajectory rows. A
        frame at the pose sensed last is not rendered again (it would add no known voxel); one of
        a turn in place with ``turn`` adds what it sees beyond the turn's earlier frames."""
        t0 = time.perf_counter()
        body = pose
        if self.sensor_kind == "spinning":  # the camera looks where the mount turned it
            pose = Pose(pose.x, pose.y, pose.z, pose.yaw + mount_yaw(self.clock.motion_s, self.cfg.sensor.mount_rate_dps))
        if self._sensed is not None and self._sensed[0] == pose:
            self.counts["frames_unchanged"] += 1
        elif self._lidar is not None:
            _, update = self._lidar.sense(self.scene, pose, self.omap)
            self._absorb(update)
            self._sensed = (pose, None)
        else:
            update = turn.sense(self.scene, pose, self.omap) if turn is not None else None
            depth = None
            if update is None:
                depth, update = render_into_map(self.scene, self.camera, pose, self.omap)
                self._rays_cast += self.camera.n_rays
            self._absorb(update)
            self._sensed = (pose, depth)
        self.clock.onboard_s += time.perf_counter() - t0
        self.counts["frames"] += 1
        t = self.clock.elapsed_s
        self._curve.append((self.distance_m, t, self.coverage_pct))
        self._traj.append((t, body.x, body.y, body.z, body.yaw, STATE_CODES[state]))
        self._trace.append(body.xyz)
        if len(self._trace) > self.cfg.sim.trace_len:
            del self._trace[: len(self._trace) - self.cfg.sim.trace_len]
        if self.progress is not None:
            self.progress(self.coverage_pct, self.distance_m, t)
        if self.observer is not None:
            depth = self._sensed[1]
            if depth is None:  # a turn's frame or a LiDAR scan: the observer sees the camera's (outside the clocks)
                depth = render_depth(self.scene, self.camera, pose)
                self._sensed = (pose, depth)
            self.observer.frame(self, pose, state, depth)

    def _refresh_frontiers(self) -> None:
        if self._pending_box is None:
            return
        lo, hi = self._pending_box
        self._pending_box = None
        self.map_changes.append((lo, hi))
        self.finder.update(self.omap, lo, hi)

    # -- motion -------------------------------------------------------------------------------

    def _advance(self, traj: Trajectory, t_from: float, t_to: float, state: str) -> None:
        """Account motion over [t_from, t_to] of a trajectory: distance, clock, collisions, stops."""
        if t_to <= t_from:
            return
        i0 = int(np.searchsorted(traj.t, t_from, side="right"))
        i1 = int(np.searchsorted(traj.t, t_to, side="left"))
        pts = np.vstack([traj.sample(t_from)[0], traj.pos[i0:max(i0, i1)], traj.sample(t_to)[0]])
        self.distance_m += float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        hits = self.collision.colliding(self.collision.segment_points(pts))
        if hits.any() and not self._colliding:
            self.counts["collisions"] += 1  # one event per entry into an obstacle
        self._colliding = bool(hits[-1])
        self._count_stops(np.append(np.linalg.norm(traj.vel[i0:max(i0, i1)], axis=1),
                                    float(np.linalg.norm(state_at(traj, t_to)[1]))),
                          np.append(traj.t[i0:max(i0, i1)], t_to), traj, state)
        dt = t_to - t_from
        if state == "pan":
            self.clock.pan_s += dt
        else:
            self.clock.exec_s += dt

    def _count_stops(self, speeds: np.ndarray, times: np.ndarray, traj: Trajectory, state: str) -> None:
        """A stop is the drone's speed falling below ``sim.stop_speed_mps`` after it flew faster,
        counted by cause: "arrival" (the end of a plan, where it comes to rest), "reversal" (a
        stop point inside a plan: the path turns back, and the time-optimal way round is through
        rest) or "brake" (a braking manoeuvre: the path ahead blocked, a pan or a finish decided
        in flight)."""
        slow = self.cfg.sim.stop_speed_mps
        t_end = traj.translation_s
        for v, t in zip(speeds, times, strict=True):
            if v >= slow:
                self._moving = True
            elif self._moving:
                self._moving = False
                self.counts["stops"] += 1
                if state != "execute" or self._braking:
                    cause = "brake"
                else:
                    cause = "arrival" if t >= t_end - self.cfg.sim.stop_end_window_s else "reversal"
                self._stop_causes[cause] += 1

    def _fly(self, traj: Trajectory, state: str) -> str:
        """Fly a trajectory without a target (a pan, a look-around, a braking manoeuvre), taking
        frames on the motion clock. Returns "arrived" or "limit"."""
        t_local = 0.0
        m0 = self.clock.motion_s
        turn = self._turn if state in ("pan", "recover") else None  # turns in place
        if turn is not None:
            turn.reset()
        while True:
            t_frame = self._next_frame_motion_s - m0
            if t_frame > traj.duration + 1e-9:
                self._advance(traj, t_local, traj.duration, state)
                p, yaw = traj.sample(traj.duration)
                self.pose = Pose.from_xyz(p, yaw)
                return "arrived"
            self._advance(traj, t_local, t_frame, state)
            t_local = t_frame
            p, yaw = traj.sample(t_local)
            self.pose = Pose.from_xyz(p, yaw)
            self._next_frame_motion_s += self._frame_dt
            self._frame(self.pose, state, turn)
            if self._limit_reason() is not None:
                return "limit"

    def _fly_to(self, traj: Trajectory, target: Target) -> tuple[str, Decision | None, Target]:
        """Fly toward a target, taking frames on the motion clock and deciding again in flight on
        the strategy's triggers (:class:`~opal_explore.strategies.base.ReplanTriggers`).

        A decision in flight that names another target is spliced on ``lag_s`` after the tick
        that asked for it, from the drone's state then (no braking); one that keeps the target
        changes nothing. The flight ends with ``(why, pending)``: "arrived" (at rest at the
        target), "limit", "blocked" (braked: re-plan to the same target from rest), or, braked,
        a decision taken in flight that must be carried out from rest (``pending``: a pan, a
        finish, or a target no splice could reach from the moving state). A strategy whose
        triggers are not ``in_flight`` brakes first and returns the trigger's name."""
        trig = self.triggers
        t_local, m0 = 0.0, self.clock.motion_s
        leg = self._new_leg()
        switch: tuple[float, Trajectory, Target] | None = None
        while True:
            t_frame = self._next_frame_motion_s - m0
            if switch is not None and switch[0] <= min(t_frame, traj.duration) + 1e-12:
                self._advance(traj, t_local, switch[0], "execute")
                _, traj, target = switch
                switch, t_local, m0 = None, 0.0, self.clock.motion_s
                leg = self._new_leg()
                continue
            t_near = self._near_end_at(traj, leg, t_local) if switch is None and trig.in_flight else math.inf
            if t_local + 1e-9 < t_near < min(t_frame, traj.duration) - 1e-9:
                # near-end asks happen when due, between frame ticks (FALCON's 0.05 s window is
                # shorter than a frame period), as in the originals' 100 Hz FSMs (no frame taken)
                self._advance(traj, t_local, t_near, "execute")
                t_local = t_near
                p, yaw = traj.sample(t_local)
                self.pose = Pose.from_xyz(p, yaw)
                why = self._timed_trigger(traj, t_local, leg)
                if why is not None:
                    switch, ended = self._ask_in_flight(traj, t_local, target, why, leg)
                    if ended is not None:
                        return ended
                continue
            if t_frame > traj.duration + 1e-9:
                self._advance(traj, t_local, traj.duration, "execute")
                p, yaw = traj.sample(traj.duration)
                self.pose = Pose.from_xyz(p, yaw)
                return "arrived", None, target
            self._advance(traj, t_local, t_frame, "execute")
            t_local = t_frame
            p, yaw = traj.sample(t_local)
            self.pose = Pose.from_xyz(p, yaw)
            self._next_frame_motion_s += self._frame_dt
            self._frame(self.pose, "execute")
            if self._limit_reason() is not None:
                return "limit", None, target
            if switch is not None:  # a new plan is about to take over
                continue
            why = self._check_target(traj, t_local, target, leg)
            if why == "blocked":
                new = self._splice(traj, t_local, target) if trig.in_flight else None
                if new is None:
                    self._brake(traj, t_local)
                    return "blocked", None, target
                switch = (new[0], new[1], target)
                self.counts["replans_in_flight"] += 1
                continue
            why = why or self._timed_trigger(traj, t_local, leg)
            if why is None:
                new_traj = self._periodic_replan(traj, t_local, target)
                if new_traj is not None:
                    traj, t_local, m0 = new_traj, 0.0, self.clock.motion_s
                continue
            if not trig.in_flight:
                self._brake(traj, t_local)
                return why, None, target
            switch, ended = self._ask_in_flight(traj, t_local, target, why, leg)
            if ended is not None:
                return ended

    def _ask_in_flight(self, traj: Trajectory, t_local: float, target: Target, why: str, leg: _Leg
                       ) -> tuple[tuple[float, Trajectory, Target] | None, tuple[str, Decision | None, Target] | None]:
        """Decide in flight on trigger ``why``: (the splice that will take over, None), or, when
        the decision must be carried out from rest, brake and return (None, how the flight ends)."""
        act, pending, switch = self._decide_in_flight(traj, t_local, target, why)
        leg.decided(self.clock.motion_s)
        if act != "stop":
            return switch, None
        self._brake(traj, t_local)
        assert pending is not None
        return None, ("in_flight_" + pending.action, pending, target)

    def _new_leg(self) -> _Leg:
        """A plan starts now: its triggers' bookkeeping, and the periodic re-plan's clock."""
        self._next_replan_motion_s = self.clock.motion_s + self.cfg.planner.replan_period_s
        return _Leg(self.clock.motion_s, self.distance_m, self.triggers.period_s)

    def _brake(self, traj: Trajectory, t_local: float) -> None:
        brake = braking_trajectory(traj, t_local, self.cfg.vehicle, self.cfg.planner.traj_dt_s)
        if brake.duration > 0:
            self._braking = True
            try:
                self._fly(brake, "execute")
            finally:
                self._braking = False

    def _check_target(self, traj: Trajectory, t_local: float, target: Target, leg: _Leg) -> str | None:
        """At the frontier period while flying: refresh frontiers, then test the target: its
        frontier (or one it watches) covered, the viewpoint no longer traversable, the path
        ahead blocked."""
        if self.clock.motion_s - self._last_frontier_motion_s + 1e-9 < self.cfg.sim.frontier_period_s:
            return None
        self._last_frontier_motion_s = self.clock.motion_s
        t0 = time.perf_counter()
        try:
            self._refresh_frontiers()
            trig = self.triggers
            if not leg.covered_asked and self.clock.motion_s - leg.start_motion_s + 1e-9 >= trig.min_time_s:
                frac = self.cfg.frontier.covered_fraction if trig.covered_fraction is None else trig.covered_fraction
                watched = ([target.cells] if target.kind == "frontier" and target.cells is not None else [])
                for cells in watched + list(target.watch):
                    if self.finder.frontier_fraction_left(cells) <= 1.0 - frac:
                        leg.covered_asked = True
                        return "covered"
            grid = self.scene.grid
            if not self.omap.traversable_flat(grid.flat(grid.index_of(target.position)))[0]:
                return "invalid"
            if self._path_blocked(traj.pos[traj.t > t_local]):
                return "blocked"
            return None
        finally:
            self.clock.onboard_s += time.perf_counter() - t0

    def _near_end_at(self, traj: Trajectory, leg: _Leg, t_local: float) -> float:
        """The local time of the next near-end ask on this plan: where its window opens, or,
        asked and kept, ``near_end_repeat_s`` after the last ask (inf when none is due)."""
        trig = self.triggers
        if trig.near_end_s <= 0:
            return math.inf
        if leg.near_end_asked:
            return t_local + leg.near_end_again_motion_s - self.clock.motion_s
        return max(0.0, self._near_end_from(traj) - trig.near_end_s)

    def _near_end_from(self, traj: Trajectory) -> float:
        """The local time near_end_s counts back from: the translation's end, or where its final
        braking starts (``near_end_before_braking``)."""
        return traj.translation_s - (traj.final_braking_s if self.triggers.near_end_before_braking else 0.0)

    def _timed_trigger(self, traj: Trajectory, t_local: float, leg: _Leg) -> str | None:
        """The triggers read from the motion alone: the target nearly reached (translation time
        left below ``near_end_s``, counted from where the final braking starts with
        ``near_end_before_braking``; asked again every ``near_end_repeat_s`` after a keep),
        ``truncate_m`` of path flown on this plan, the period."""
        trig = self.triggers
        now = self.clock.motion_s
        if trig.near_end_s > 0 and (not leg.near_end_asked or now + 1e-9 >= leg.near_end_again_motion_s):
            if self._near_end_from(traj) - t_local <= trig.near_end_s + 1e-9:
                leg.near_end_asked = True
                leg.near_end_again_motion_s = now + trig.near_end_repeat_s if trig.near_end_repeat_s > 0 else math.inf
                return "near_end"
        if trig.truncate_m > 0 and not leg.truncate_asked and self.distance_m - leg.start_distance_m >= trig.truncate_m:
            leg.truncate_asked = True
            return "truncated"
        if self.clock.motion_s + 1e-9 >= leg.next_timer_motion_s:
            return "timer"
        return None

    def _decide_in_flight(self, traj: Trajectory, t_local: float, target: Target, trigger: str
                          ) -> tuple[str, Decision | None, tuple[float, Trajectory, Target] | None]:
        """Ask the strategy in flight (the belief holds the drone's velocity). Returns
        ("keep", None, None) when it keeps the target, ("switch", None, (t, trajectory, target))
        when a splice from the state at t takes over, ("stop", decision, None) when the drone
        must brake and carry the decision out from rest. Its wall time is planning in flight:
        it overlaps the motion and is not part of T_compute."""
        t0 = time.perf_counter()
        pose0, t_s = self.pose, self.clock.elapsed_s
        self._refresh_frontiers()
        if trigger == "near_end":
            self._report_arrival(target)
        belief = self._belief()
        belief.in_flight, belief.trigger = True, trigger
        belief.velocity = state_at(traj, t_local)[1]
        d = self.strategy.decide(belief)
        charged_s = self.strategy.take_charged_compute_s() - self._take_look_render_s()
        self.counts["decisions_in_flight"] += 1
        self._in_flight_triggers[trigger] = self._in_flight_triggers.get(trigger, 0) + 1
        act, pending, switch, note = "stop", d, None, d.action
        if d.action == "go":
            assert d.target is not None
            if trigger != "invalid" and _same_target(d.target, target):
                act, pending, note = "keep", None, "keep"
            else:
                t_sw = min(t_local + self.triggers.lag_s, traj.duration)
                new = self._splice(traj, t_sw, d.target)
                if new is not None:
                    act, pending, switch, note = "switch", None, (new[0], new[1], d.target), "splice"
                    to = np.asarray(d.target.position, dtype=float)[:2] - np.asarray(pose0.xyz, dtype=float)[:2]
                    if float(np.dot(to, belief.velocity[:2])) < 0.0 and \
                            float(np.linalg.norm(belief.velocity)) > self.cfg.sim.stop_speed_mps:
                        self.counts["in_flight_turnbacks"] += 1  # the target lies behind the drone
                else:
                    note = "splice_failed"
                    self.counts["splice_failures"] += 1
        self.counts[{"keep": "in_flight_keeps", "switch": "in_flight_switches", "stop": "in_flight_stops"}[act]] += 1
        dt = time.perf_counter() - t0 + charged_s
        self._planning_in_flight_s += dt
        if d.record is not None and act != "keep":
            rec = self._decision_record(d, dt, t_s, pose0, trigger)
            rec["in_flight"] = True
            rec["switch"] = note
            if switch is not None:
                rec["plan"] = np.round(self._waypoints, 3).tolist()
            self._append_record(rec, switch[1] if switch is not None else None)
        return act, pending, switch

    def _splice(self, traj: Trajectory, t_sw: float, target: Target) -> tuple[float, Trajectory] | None:
        """A trajectory from the moving state of ``traj`` at ``t_sw`` (or, when no splice fits
        there, up to ``sim.splice_tries - 1`` later times ``sim.splice_step_s`` apart along
        ``traj``) to the target or, as target validation does, its next ranked viewpoints:
        straight ahead to the lead point (the braking distance), then the grid path. None
        when none fits: the caller brakes and plans from rest."""
        grid, pcfg, scfg = self.scene.grid, self.cfg.planner, self.cfg.sim
        options = [(np.asarray(target.position, dtype=float), float(target.yaw))]
        options += [(np.asarray(p, dtype=float), float(y)) for p, y in target.alternatives]
        t0 = time.perf_counter()
        try:
            for k in range(scfg.splice_tries):
                t_try = min(t_sw + k * scfg.splice_step_s, traj.duration)
                here = state_at(traj, t_try)[0]
                lead = lead_point(traj, t_try, self.cfg.vehicle, self.cfg.planner)
                if not (self.omap.traversable_flat(grid.flat(grid.index_of(lead)))[0]
                        and segment_free(self.omap, here, lead, escape_radius_m=pcfg.escape_radius_m)):
                    if t_try >= traj.duration:
                        break
                    continue
                for i, (pos, yaw) in enumerate(options):
                    if target.kind != "relay" and not self.omap.traversable_flat(grid.flat(grid.index_of(pos)))[0]:
                        continue
                    path = self._grid_path(lead, pos, None)
                    if path is None:
                        continue
                    turns = self._sweep_turns(traj, t_try, target)  # an in-flight pan sweeps on the new plan
                    new = self._continue(traj, t_try, path, yaw, turns)
                    if new is None:
                        continue
                    if i > 0:
                        self.counts["validation_fallbacks"] += 1
                        target.position, target.yaw = pos, yaw
                    self._waypoints = np.vstack([here[None, :], path])
                    return t_try, new
                break  # the lead was fine: no target fits from here
            return None
        finally:
            self.clock.onboard_s += time.perf_counter() - t0

    def _sweep_turns(self, traj: Trajectory, t_sw: float, target: Target) -> tuple[float, ...]:
        """An in-flight pan's turns on a splice at ``t_sw``: counted from where the yaw comes to
        rest (``continue_trajectory`` brakes a turning yaw first)."""
        if target.sweep is None:
            return ()
        _, _, yaw, rate = state_at(traj, t_sw)
        acc_max = math.radians(self.cfg.vehicle.yaw_acc_max_dps2)
        return target.sweep.turns_from(yaw + math.copysign(0.5 * rate * rate / acc_max, rate))

    def _continue(self, traj: Trajectory, t_sw: float, path: np.ndarray, yaw: float,
                  yaw_turns: tuple[float, ...] = ()) -> Trajectory | None:
        """``continue_trajectory`` whose samples stay traversable: a blended corner that cuts into
        the clearance is refitted alone (as ``fit_trajectory``); None when no splice fits.
        ``yaw_turns``: an in-flight pan's sweep."""
        vcfg, pcfg = self.cfg.vehicle, self.cfg.planner
        new, _ = refit_corners(lambda dev: continue_trajectory(traj, t_sw, path, yaw, vcfg, pcfg, dev, yaw_turns),
                               self._blocked_mask, pcfg)
        if new is None or self._path_blocked(new.pos):
            return None
        return new

    def _periodic_replan(self, traj: Trajectory, t_local: float, target: Target) -> Trajectory | None:
        """Every ``planner.replan_period_s`` of motion: search again to the same target from the
        lead point ahead (so the drone need not stop) and return the spliced trajectory when all
        of it is traversable and it is shorter than what is left of ``traj`` by more than
        ``planner.replan_min_gain_m``, else None. A re-plan, not a decision: timed as onboard work."""
        pcfg = self.cfg.planner
        if self.clock.motion_s + 1e-9 < self._next_replan_motion_s:
            return None
        prof = traj.yaw_track.prof if traj.yaw_track is not None else None
        if isinstance(prof, YawSequence) and t_local < prof.sweep_s:
            return None  # an in-flight pan is sweeping: re-plan once it is done
        self._next_replan_motion_s = self.clock.motion_s + pcfg.replan_period_s
        t0 = time.perf_counter()
        try:
            here = self.pose.xyz
            lead = lead_point(traj, t_local, self.cfg.vehicle, self.cfg.planner)
            grid = self.scene.grid
            if not (self.omap.traversable_flat(grid.flat(grid.index_of(lead)))[0]
                    and segment_free(self.omap, here, lead, escape_radius_m=pcfg.escape_radius_m)):
                return None
            path = self._grid_path(lead, target.position, None)
            if path is None:
                return None
            new = continue_trajectory(traj, t_local, path, target.yaw, self.cfg.vehicle, pcfg)
            if new is None or new.length >= traj.length_after(t_local) - pcfg.replan_min_gain_m:
                return None
            if self._path_blocked(new.pos):  # a blended corner may cut into the clearance
                return None
            self.counts["replans_periodic"] += 1
            return new
        finally:
            self.clock.onboard_s += time.perf_counter() - t0

    def _path_blocked(self, rest: np.ndarray) -> bool:
        """The path ahead leaves traversable space (see :meth:`_blocked_mask`)."""
        return bool(self._blocked_mask(rest).any())

    def _blocked_mask(self, rest: np.ndarray) -> np.ndarray:
        """Which points of the path ahead lie outside traversable space. A drone inside the
        clearance may leave it through the planner's escape zone (FREE voxels near it with no
        OCCUPIED neighbour)."""
        if not len(rest):
            return np.zeros(0, dtype=bool)
        grid = self.scene.grid
        flat = grid.flat(grid.index_of(rest))
        ok = self.omap.traversable_flat(flat)
        here = grid.flat(grid.index_of(self.pose.xyz))
        if not self.omap.traversable_flat(here)[0]:
            near = np.linalg.norm(rest - self.pose.xyz, axis=1) <= self.cfg.planner.escape_radius_m
            near &= ~ok
            if near.any():
                ok[near] = escape_voxels(self.omap, flat[near])
            ok |= flat == here
        return ~ok

    def _execute(self, traj: Trajectory, target: Target) -> tuple[str, Decision | None, Target]:
        """Fly to a target (deciding in flight on the strategy's triggers); when the path ahead
        gets blocked and no splice fits, brake and plan again to the same target from rest (a
        re-plan, not a new decision: timed as onboard work). Returns why the flight ended, the
        decision taken in flight that is still to be carried out (see :meth:`_fly_to`), and the
        target flown last."""
        while True:
            why, pending, target = self._fly_to(traj, target)
            if why != "blocked":
                return why, pending, target
            t0 = time.perf_counter()
            self.counts["replans"] += 1
            new = self._trajectory_to(target.position, target.yaw, None)
            self.clock.onboard_s += time.perf_counter() - t0
            if new is None:
                return "invalid", None, target
            traj = new

    def _grid_path(self, start: np.ndarray, goal: np.ndarray, path: np.ndarray | None) -> np.ndarray | None:
        """Waypoints start -> goal: the grid path (searched unless given) with its ends pinned to
        start and goal, shortcut by line of sight; None when the goal is unreachable."""
        esc = self.cfg.planner.escape_radius_m
        if path is None:
            path = self.planner.search(self.omap, start, goal, escape_radius_m=esc)
            if path is None:
                return None
        path = np.asarray(path, dtype=float).copy()
        if len(path) == 0:
            path = start[None, :]
        path[0] = start
        path = np.vstack([path, goal[None, :]]) if np.linalg.norm(path[-1] - goal) > 1e-9 else path
        return shortcut(self.omap, path, escape_radius_m=esc)

    def _trajectory_to(self, goal: np.ndarray, yaw: float, path: np.ndarray | None,
                       yaw_turns: tuple[float, ...] = ()) -> Trajectory | None:
        path = self._grid_path(self.pose.xyz, goal, path)
        if path is None:
            return None
        self._waypoints = path  # the decision record keeps the validated target's waypoints
        traj, fell_back = fit_trajectory(path, self.pose.yaw, yaw, self.cfg.vehicle, self.cfg.planner,
                                         self._blocked_mask, yaw_turns)
        self.counts["corner_fallbacks"] += int(fell_back)
        return traj

    def _validated_trajectory(self, target: Target) -> Trajectory | None:
        """Target validation (FALCON's): the chosen viewpoint must still be traversable and
        reachable, else the next ranked one."""
        grid = self.scene.grid
        options = [(target.position, target.yaw, target.path)] + [(p, y, None) for p, y in target.alternatives]
        turns = target.sweep.turns_from(self.pose.yaw) if target.sweep is not None else ()
        for i, (pos, yaw, path) in enumerate(options):
            pos = np.asarray(pos, dtype=float)
            if target.kind != "relay" and not self.omap.traversable_flat(grid.flat(grid.index_of(pos)))[0]:
                continue
            traj = self._trajectory_to(pos, yaw, path, turns)
            if traj is not None:
                if i > 0:
                    self.counts["validation_fallbacks"] += 1
                    target.position, target.yaw = pos, float(yaw)
                return traj
        return None

    # -- the FSM ------------------------------------------------------------------------------

    def _belief(self) -> Belief:
        look = self._look_frames if self.strategy.wants_rgb and self.sensor_kind != "camera" else None
        return Belief(pose=self.pose, t_s=self.clock.elapsed_s, omap=self.omap, frontiers=self.finder,
                      planner=self.planner, cfg=self.cfg, given_up=self.given_up,
                      trace=list(self._trace), pan_frames=self._pan_frames, map_changes=self.map_changes,
                      look_frames=look)

    def _mount_yaws(self) -> list[float]:
        """The camera's yaws over one turn of the spinning mount from now, every
        ``opal.pan_rgb_step_deg``: the body's yaw plus the mount's angle, then a step further each."""
        step = math.radians(self.cfg.opal.pan_rgb_step_deg)
        yaw0 = self.pose.yaw + mount_yaw(self.clock.motion_s, self.cfg.sensor.mount_rate_dps)
        return [yaw0 + k * step for k in range(max(1, int(round(2 * math.pi / step))))]

    def _look_frames(self) -> list[PanFrame]:
        """The frames a sensor's camera gives without a pan (``Belief.look_frames``): the spinning
        mount's last turn (its yaws, from the pose now: in flight the turn was taken over the last
        ``360 / sensor.mount_rate_dps`` s of the path, an approximation of a metre or less), or a
        LiDAR's body camera looking ahead (one frame: nothing turns it). Their rendering is sensing
        (onboard time), not the decision's compute."""
        t0 = time.perf_counter()
        frames = self._sample_pan_rgb(self._mount_yaws() if self.sensor_kind == "spinning" else [self.pose.yaw])
        dt = time.perf_counter() - t0
        self._look_render_s += dt
        self.clock.onboard_s += dt
        return frames

    def _take_look_render_s(self) -> float:
        dt, self._look_render_s = self._look_render_s, 0.0
        return dt

    def _limit_reason(self) -> str | None:
        s = self.cfg.sim
        if self.clock.elapsed_s >= s.max_time_s:
            return "time_limit"
        if self.distance_m >= s.max_distance_m:
            return "distance_limit"
        if self.counts["decision_epochs"] + self.counts["decisions_in_flight"] >= s.max_decisions:
            return "decision_limit"
        return None

    def _turn_in_place(self, state: str) -> None:
        if self.sensor_kind == "spinning":  # the mount turns, the body stays still
            self._hold(360.0 / self.cfg.sensor.mount_rate_dps, state)
        else:
            self._fly(pan_trajectory(self.pose.xyz, self.pose.yaw, self.cfg.vehicle, self.cfg.planner.traj_dt_s),
                      state)
        if state == "pan" and self.strategy.wants_rgb:  # the mount's camera: at the mount's yaws
            self._pan_frames = self._sample_pan_rgb(self._mount_yaws() if self.sensor_kind == "spinning" else None)

    def _hold(self, duration_s: float, state: str) -> None:
        """Hover in place for ``duration_s`` (a spinning mount's turn: the body still), taking
        frames on the motion clock; timed as T_pan for a pan, else T_exec."""
        t_local, m0 = 0.0, self.clock.motion_s
        while True:
            t_frame = self._next_frame_motion_s - m0
            step = min(t_frame, duration_s) - t_local
            if state == "pan":
                self.clock.pan_s += step
            else:
                self.clock.exec_s += step
            if t_frame > duration_s + 1e-9:
                return
            t_local = t_frame
            self._next_frame_motion_s += self._frame_dt
            self._frame(self.pose, state)
            if self._limit_reason() is not None:
                return

    def _sample_pan_rgb(self, yaws=None) -> list[PanFrame]:
        """Frames every ``opal.pan_rgb_step_deg`` of the pan (or at ``yaws``, a partial pan's):
        RGB, and depth when the strategy wants it (``Strategy.wants_depth``: a selector with
        ``wants_pan_frames``)."""
        step = math.radians(self.cfg.opal.pan_rgb_step_deg)
        n = max(1, int(round(2 * math.pi / step)))
        if yaws is None:
            yaws = [self.pose.yaw + k * step for k in range(n)]
        depth = self.strategy.wants_depth
        frames = []
        for yaw in yaws:
            yaw = float(yaw)
            pose = Pose(self.pose.x, self.pose.y, self.pose.z, yaw)
            frames.append(PanFrame(yaw=yaw, image=render_rgb(self.scene, self.camera, pose),
                                   depth=render_depth(self.scene, self.camera, pose) if depth else None))
        return frames

    def _decision_record(self, decision: Decision, epoch_s: float, t_s: float, pose: Pose,
                         trigger: str) -> dict[str, Any]:
        """The decisions.jsonl entry of a decision: when, where, what asked for it, its evidence."""
        assert decision.record is not None
        return {"t": round(t_s, 4), "compute_ms": round(1000.0 * epoch_s, 3),
                "pose": [round(pose.x, 4), round(pose.y, 4), round(pose.z, 4), round(wrap_angle(pose.yaw), 5)],
                "trigger": trigger, **decision.record}

    def _append_record(self, rec: dict[str, Any], traj: Trajectory | None) -> None:
        self.decisions.append(rec)
        if self.observer is not None:
            self.observer.decision(self, rec, traj)

    def _pan(self, sweep: YawSweep | None = None) -> None:
        """A pan: the 360-degree turn in place, or (``sweep``, a partial pan) the turns through
        the sweep's yaws, RGB frames then only over the yaws it turned through; timed as T_pan."""
        if self._lidar is not None:  # a 360-degree scan every frame: nothing to turn for
            self._free_pans += 1
            return
        self.counts["pans"] += 1
        self.pan_positions.append(self.pose.xyz)
        if self.observer is not None:
            self.observer.pan(self, self.pose.xyz)
        if sweep is None or self.sensor_kind == "spinning":  # the mount: one turn whatever the sweep
            self._turn_in_place("pan")
            return
        yaw0 = self.pose.yaw
        turns = sweep.turns_from(yaw0)
        self._fly(sweep_trajectory(self.pose.xyz, yaw0, turns, self.cfg.vehicle, self.cfg.planner.traj_dt_s), "pan")
        if self.strategy.wants_rgb:
            ends = np.cumsum((0.0, *turns))
            step = math.radians(self.cfg.opal.pan_rgb_step_deg)
            self._pan_frames = self._sample_pan_rgb(yaw0 + np.arange(float(ends.min()), float(ends.max()) + 1e-9, step))

    def run(self) -> MissionResult:
        """Fly the mission to its end. Kernels compiled on its clock (none should be: the warm-up
        compiles them first) are counted as ``kernels_compiled_in_mission`` in metrics.json."""
        counter = _CompileCounter()
        with numba_event.install_listener("numba:compile", counter):
            result = self._run()
        result.metrics = replace(result.metrics, kernels_compiled_in_mission=counter.compiled)
        return result

    def _run(self) -> MissionResult:
        wall0 = time.perf_counter()
        t0 = time.perf_counter()
        self._absorb(self.omap.mark_free_sphere(self.pose.xyz, self.cfg.map.start_free_radius_m))
        self._frame(self.pose, "execute")
        self.clock.onboard_s += time.perf_counter() - t0
        trigger = "start"
        reason = None
        pending: Decision | None = None  # decided in flight, carried out from rest after braking
        while reason is None:
            reason = self._limit_reason()
            if reason is not None:
                break
            c0 = time.perf_counter()
            t_epoch, pose_epoch = self.clock.elapsed_s, self.pose
            fresh = pending is None
            if pending is None:
                self.counts["decision_epochs"] += 1
                self._refresh_frontiers()
                belief = self._belief()
                belief.trigger = trigger
                decision = self.strategy.decide(belief)
                # replayed model answers' latency in, the sensor's frames rendered for it out
                charged_s = self.strategy.take_charged_compute_s() - self._take_look_render_s()
            else:
                decision, pending, charged_s = pending, None, 0.0
            if decision.action == "pan":
                if fresh:  # a pan decided in flight was planning in flight
                    self._charge_epoch(time.perf_counter() - c0 + charged_s)
                self._pan(decision.sweep)
                trigger = "pan"
                continue
            traj = None
            if decision.action == "go":
                assert decision.target is not None
                traj = self._validated_trajectory(decision.target)
                if traj is None and decision.target.frontier_id is not None:
                    self.given_up.add(decision.target.frontier_id)
            epoch_s = time.perf_counter() - c0 + charged_s
            self._charge_epoch(epoch_s, count=fresh)  # a plan from rest is waited for either way
            if fresh and decision.record is not None:
                rec = self._decision_record(decision, epoch_s, t_epoch, pose_epoch, trigger)
                if decision.action == "go" and traj is None:
                    rec["validation"] = "failed"
                if traj is not None:  # the planned path: shortcut waypoints, a handful of points
                    rec["plan"] = np.round(self._waypoints, 3).tolist()
                self._append_record(rec, traj)
            if decision.action == "finish":
                if self._look_around_if_unseen():
                    trigger = "look_around"
                    continue
                reason = decision.reason or "finished"
                break
            if traj is None:
                trigger = "invalid"
                continue
            assert decision.target is not None
            why, pending, target = self._execute(traj, decision.target)
            if why == "arrived":
                self._report_arrival(target)
            trigger = why
        self._refresh_frontiers()
        wall = time.perf_counter() - wall0
        return self._result(reason, wall)

    def _charge_epoch(self, epoch_s: float, count: bool = True) -> None:
        """The drone hovers while it waits for this planning: T_compute (the paper's Sec. IV-D)."""
        self.clock.compute_s += epoch_s
        if count:
            self._epoch_ms.append(1000.0 * epoch_s)

    def _look_around_if_unseen(self) -> bool:
        """Before finishing for want of a reachable frontier, turn once in place here (recovery)."""
        here = self.pose.xyz
        if any(np.linalg.norm(p - here) < self.cfg.sim.look_around_spacing_m for p in self._look_positions):
            return False
        if not self.finder.active() or self._lidar is not None:  # a LiDAR has seen all round already
            return False
        self._look_positions.append(here)
        self.counts["look_arounds"] += 1
        self._turn_in_place("recover")
        return True

    def _report_arrival(self, target: Target) -> None:
        """The target is reached (at rest, or nearly, in flight): once per target."""
        if self._arrived_for is target:
            return
        self._arrived_for = target
        self._on_arrival(target)

    def _on_arrival(self, target: Target) -> None:
        self._refresh_frontiers()
        self.strategy.on_arrival(self._belief(), target)
        if target.kind == "frontier" and target.cells is not None and target.frontier_id is not None:
            left = self.finder.frontier_fraction_left(target.cells)
            if left > 1.0 - self.cfg.frontier.covered_fraction:
                fid = target.frontier_id
                self._attempts[fid] = self._attempts.get(fid, 0) + 1
                if self._attempts[fid] >= self.cfg.opal.max_target_attempts:
                    self.given_up.add(fid)

    # -- results ------------------------------------------------------------------------------

    def _sensor_summary(self) -> dict[str, Any]:
        """metrics.json's ``sensor``: what the drone carried and what its pans cost (not written
        for the camera: its runs' files stay as they were)."""
        sn = self.cfg.sensor
        # the branch points whose pan the sensor made unnecessary (the strategy's count: OPAL skips the
        # pan itself), and pans asked of a LiDAR all the same (a no-op here)
        unneeded = int(self.strategy.pans_unneeded) + self._free_pans
        view = sensor_view(self.cfg)
        planned = {"plans_for": view.kind, "plan_vfov_deg": view.vfov_deg, "plan_all_round": view.all_round}
        if self.sensor_kind == "spinning":
            return {"kind": "spinning", "mount_rate_dps": sn.mount_rate_dps,
                    "pan_s_each": round(360.0 / sn.mount_rate_dps, 4), "mount_pans": self.counts["pans"],  # every pan is one
                    "pans_unneeded": unneeded, "pan_body_yaw": "still", "rgb": "mount camera", **planned}
        return {"kind": "lidar", "model": sn.lidar_model, "beams": sn.lidar_beams, "vfov_deg": sn.lidar_vfov_deg,
                "columns": sn.lidar_columns, "rate_hz": sn.lidar_rate_hz, "range_m": sn.lidar_max_range_m,
                "pans_unneeded": unneeded, "pan_s_each": 0.0,
                "rgb": "body camera" if rgb_camera(self.cfg) == "body" else "none", **planned}

    def _result(self, reason: str, wall_s: float) -> MissionResult:
        c = self.clock
        summary = self.strategy.summary()
        metrics: dict[str, Any] = {
            "scene": self.scene.name,
            "method": self.method or self.strategy.name,
            "start_index": self.start_index,
            "start_xyz": [float(v) for v in self.start_xyz],
            "seed": self.seed,
            "coverage_pct": round(self.coverage_pct, 4),
            "observable_voxels": self._observable_total,
            "observable_set_definition": self.observable.definition,
            "observable_set_version": self.observable.version,
            "known_observable_voxels": self._observable_known,
            "distance_m": round(self.distance_m, 4),
            "time_elapsed_s": round(c.elapsed_s, 4),
            "time_exec_s": round(c.exec_s, 4),
            "time_pan_s": round(c.pan_s, 4),
            "time_compute_s": round(c.compute_s, 4),
            "time_onboard_s": round(c.onboard_s, 4),
            "pans": self.counts["pans"],
            "branch_points": summary.get("branch_points", 0),
            "recoveries": summary.get("recoveries", 0),
            "collisions": self.counts["collisions"],
            "finished_reason": reason,
            "wall_s": round(wall_s, 3),
            "decisions": len(self.decisions),
            "decision_epochs": self.counts["decision_epochs"],
            "compute_per_decision_median_ms": round(float(np.median(self._epoch_ms)), 3) if self._epoch_ms else 0.0,
            "frames": self.counts["frames"],
            "frames_unchanged": self.counts["frames_unchanged"],
            "rays_cast": (self._rays_cast + (self._turn.rays_cast if self._turn is not None else 0)
                          + (self._lidar.rays_cast if self._lidar is not None else 0)),
            "replans": self.counts["replans"],
            "replans_periodic": self.counts["replans_periodic"],
            "time_planning_s": round(c.compute_s + self._planning_in_flight_s, 4),
            "time_planning_in_flight_s": round(self._planning_in_flight_s, 4),
            "planning_in_flight_share": round(self._planning_in_flight_s / max(1e-12, c.compute_s + self._planning_in_flight_s), 4),
            "decisions_in_flight": self.counts["decisions_in_flight"],
            "decisions_in_flight_by_trigger": dict(sorted(self._in_flight_triggers.items())),
            "in_flight_keeps": self.counts["in_flight_keeps"],
            "in_flight_switches": self.counts["in_flight_switches"],
            "in_flight_turnbacks": self.counts["in_flight_turnbacks"],
            "in_flight_stops": self.counts["in_flight_stops"],
            "splice_failures": self.counts["splice_failures"],
            "replans_in_flight": self.counts["replans_in_flight"],
            "stops": self.counts["stops"],
            "stops_by_cause": dict(self._stop_causes),
            "stops_per_100m": round(100.0 * self.counts["stops"] / max(1e-9, self.distance_m), 3) if self.distance_m > 0 else 0.0,
            "mean_flight_speed_mps": round(self.distance_m / c.exec_s, 4) if c.exec_s > 0 else 0.0,
            "redecisions_periodic": self._in_flight_triggers.get("timer", 0),
            "redecision_switches": self.counts["in_flight_switches"],
            "time_redecide_s": round(self._planning_in_flight_s, 4),
            "corner_fallbacks": self.counts["corner_fallbacks"],
            "look_arounds": self.counts["look_arounds"],
            "validation_fallbacks": self.counts["validation_fallbacks"],
            "given_up_frontiers": len(self.given_up),
            "selector_answers_outside_v": summary.get("selector_answers_outside_v", 0),
            **llm_metrics(summary.get("llm")),
            "strategy": summary,
            "profile": self.cfg.profile,
        }
        if self.sensor_kind != "camera":
            metrics["sensor"] = self._sensor_summary()
        return MissionResult(
            metrics=MissionMetrics(**metrics),
            curve=np.asarray(self._curve, dtype=float).reshape(-1, 3),
            trajectory=np.asarray(self._traj, dtype=float).reshape(-1, 6),
            decisions=self.decisions,
            pan_positions=np.asarray(self.pan_positions, dtype=float).reshape(-1, 3),
            omap=self.omap,
            evidence=self.strategy.evidence(),
        )
