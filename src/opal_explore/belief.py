"""What every layer shares about a decision: the robot's :class:`Belief` (everything a strategy
or a decision may read) and the plain-data answer, a :class:`Decision` with its :class:`Target`,
plus the :class:`ReplanTriggers` a strategy names for deciding in flight.

It sits right above the map, the frontiers and the planner that a belief holds, and below the
decision layer, the strategies and the simulator that all read or write these types (the
``Strategy`` interface itself is ``strategies/base.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from opal_explore.config import Config, SimConfig
from opal_explore.frontiers.finder import FrontierFinder
from opal_explore.geometry import Pose, wrap_angle
from opal_explore.mapping.occupancy import OccupancyMap
from opal_explore.planning.search import GridPlanner

# what a decision does: fly to its target, pan 360 degrees where it stands, or end the mission
Action = Literal["go", "pan", "finish"]
# what a target is: a frontier's viewpoint, a relay point of OPAL's tree memory, or a point of
# the oracle's ground-truth leg (``strategies/oracle.py``: it looks from there)
TargetKind = Literal["frontier", "relay", "look"]


@dataclass
class PanFrame:
    """A frame sampled during a 360-degree pan, with the yaw it was taken at: the RGB image and,
    when the strategy asks for it (``Strategy.wants_depth``), the depth camera's frame at the
    same pose (``sensing.raycast.render_depth``)."""

    yaw: float
    image: np.ndarray  # uint8 (rgb_height_px, rgb_width_px, 3)
    depth: np.ndarray | None = None  # float32 (height_px, width_px) z-depth, metres; 0: no hit in range


@dataclass
class Belief:
    """What the robot knows: everything a strategy may read."""

    pose: Pose
    t_s: float  # simulated elapsed time
    omap: OccupancyMap
    frontiers: FrontierFinder
    planner: GridPlanner
    cfg: Config
    given_up: set[int] = field(default_factory=set)  # frontier ids reached repeatedly without effect
    trace: list[np.ndarray] = field(default_factory=list)  # recent positions, oldest first
    pan_frames: list[PanFrame] = field(default_factory=list)  # frames of the last pan (wants_rgb)
    # the frames the sensor's camera gives here without a pan, rendered when called (wants_rgb; None:
    # none, the body camera's): the spinning mount's last turn, a LiDAR's body camera looking ahead
    look_frames: Callable[[], list[PanFrame]] | None = None
    in_flight: bool = False  # a decision taken while flying (see Strategy.triggers)
    velocity: np.ndarray | None = None  # (3,) m/s: the drone's velocity (zeros at rest)
    trigger: str = ""  # what asked for this decision (start, near_end, covered, timer, ...)
    # the mission's log of map-change boxes (inclusive voxel index lo, hi), append-only: a strategy
    # that keeps map-derived state remembers how many it has consumed (None: unknown, rebuild)
    map_changes: list[tuple[np.ndarray, np.ndarray]] | None = None


@dataclass(frozen=True)
class YawSweep:
    """Yaws to turn through, in order (continuous: a turn of more than 180 degrees keeps its
    way round), planned at a pose whose yaw was ``anchor``: a partial pan's turns, or the sweep
    an in-flight pan flies on the way to its target (``decision/pan_policy.py``)."""

    anchor: float
    yaws: tuple[float, ...]

    def turns_from(self, yaw_now: float) -> tuple[float, ...]:
        """The signed turns (rad) from ``yaw_now`` through the yaws: the first counted from the
        anchor, shifted by how far the yaw moved since (a pan decided in flight brakes first)."""
        if not self.yaws:
            return ()
        moved = float(wrap_angle(float(yaw_now) - self.anchor))
        ends = (self.anchor + moved, *self.yaws)
        return tuple(float(b - a) for a, b in zip(ends[:-1], ends[1:], strict=True))


@dataclass
class Target:
    """Where to fly next: a frontier's viewpoint, or a relay point of the tree memory."""

    kind: TargetKind
    position: np.ndarray  # (3,) world xyz of the viewpoint / relay point
    yaw: float
    frontier_id: int | None = None
    cells: np.ndarray | None = None  # the target frontier's cells, to tell when it is covered
    path: np.ndarray | None = None  # (N, 3) grid path from the current pose, when known
    alternatives: list[tuple[np.ndarray, float]] = field(default_factory=list)  # next ranked viewpoints
    node: int | None = None  # tree node a relay returns to
    # cells of further frontiers whose coverage also asks for a new decision in flight
    # (FALCON: any frontier of the local tour 25 % covered); the target's own cells always count
    watch: list[np.ndarray] = field(default_factory=list)
    sweep: YawSweep | None = None  # in-flight pan: yaws to sweep on the way, before turning to ``yaw``

    def __post_init__(self) -> None:
        if self.kind not in get_args(TargetKind):  # a typo would fly as an unknown kind
            raise ValueError(f"Target.kind {self.kind!r} is none of {get_args(TargetKind)}")


@dataclass
class Decision:
    """A strategy's answer. ``record`` is the evidence written to decisions.jsonl (None for pans)."""

    action: Action
    target: Target | None = None
    reason: str = ""  # for "finish"
    record: dict[str, Any] | None = None
    sweep: YawSweep | None = None  # a "pan" through these yaws only (partial); None: the 360-degree pan

    def __post_init__(self) -> None:
        if self.action not in get_args(Action):  # the mission would ignore an unknown action
            raise ValueError(f"Decision.action {self.action!r} is none of {get_args(Action)}")


@dataclass(frozen=True)
class ReplanTriggers:
    """When the mission asks a strategy for a new decision while it flies (its original's FSM).

    Every trigger is checked at the camera's frame ticks, on the simulated motion clock. With
    ``in_flight`` the decision is taken without braking and its trajectory takes over ``lag_s``
    after the tick, from the drone's state then (FUEL's ``replan_time``); without it the drone
    brakes first and decides hovering."""

    in_flight: bool = True
    period_s: float = 0.0  # re-decide every this many seconds of flight (0: never)
    near_end_s: float = 0.0  # re-decide when the flight to the target has less than this left
    near_end_before_braking: bool = False  # count near_end_s back from where the final braking starts
    near_end_repeat_s: float = 0.0  # after a keep, ask near_end again this often until the end (0: once a plan)
    covered_fraction: float | None = None  # share of the target's cells gone (None: frontier.covered_fraction)
    min_time_s: float = 0.0  # no covered check before this long on the trajectory (FUEL thresh_replan2)
    truncate_m: float = 0.0  # re-decide after this much path on one plan (FALCON radius_far; 0: never)
    lag_s: float = SimConfig.decision_lag_s  # the new plan starts this long after the decision tick
