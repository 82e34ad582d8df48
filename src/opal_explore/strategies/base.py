"""The one small interface every exploration policy implements: ``Strategy.decide(belief)``.

A strategy sees the robot's belief only (its map, frontiers, pose, planner, history), never the
Scene. It answers with a plain-data :class:`Decision`: go to a target, pan in place, or finish.
The mission loop calls ``decide`` at every decision epoch and once more after a requested pan.
The types it reads and answers (``Belief``, ``Decision``, ``Target``, ``ReplanTriggers``,
``PanFrame``) are ``opal_explore.belief``, below the decision layer that shares them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import Counter
from typing import Any

from opal_explore.belief import Belief, Decision, ReplanTriggers, Target
from opal_explore.config import Config, FrontierConfig


def near_end_flight(cfg: Config, before_braking: bool) -> dict[str, Any]:
    """``ReplanTriggers`` keywords for a near end counted back from where the final braking
    starts (``before_braking``), then asked again every ``sim.near_end_repeat_s`` after a keep
    (an original's FSM re-plans on every tick inside its window); else once, from the end."""
    return {"near_end_before_braking": bool(before_braking),
            "near_end_repeat_s": cfg.sim.near_end_repeat_s if before_braking else 0.0}


class Strategy(ABC):
    """An exploration policy. Settings in the constructor, work in :meth:`decide`."""

    name: str = "strategy"
    wants_rgb: bool = False  # sample RGB frames during pans (language-model selectors)
    wants_depth: bool = False  # with wants_rgb: a depth frame with each of them (a selector's wants_pan_frames)
    pans_unneeded: int = 0  # branch points whose pan the sensor made unnecessary (a LiDAR's scan, a spinning
    #                         mount in flight): metrics.json's sensor.pans_unneeded

    @abstractmethod
    def decide(self, belief: Belief) -> Decision:
        """Choose the next action from the belief."""

    def on_arrival(self, belief: Belief, target: Target) -> None:  # noqa: B027 - optional hook
        """Called when the drone reaches a target (before the next decision)."""

    def triggers(self, cfg: Config) -> ReplanTriggers:
        """When to decide again in flight (see :class:`ReplanTriggers`); the default asks when
        the target is nearly reached or its frontier covered, in flight (and at the period of
        an older strategy's ``redecide_period_s``)."""
        period = 0.0
        if type(self).redecide_period_s is not Strategy.redecide_period_s:
            period = float(self.redecide_period_s(cfg))
        return ReplanTriggers(near_end_s=cfg.sim.near_end_s, period_s=period, lag_s=cfg.sim.decision_lag_s,
                              **near_end_flight(cfg, cfg.sim.near_end_before_braking))

    def frontier_settings(self, cfg: Config) -> FrontierConfig:
        """The frontier finder's settings this method flies with: the shared ``frontier.*``; a
        baseline may take its original's numbers (falcon: FALCON's cluster split size). The
        mission builds its finder, and the belief's ``cfg.frontier``, from them."""
        return cfg.frontier

    def redecide_period_s(self, cfg: Config) -> float:
        """``triggers(cfg).period_s`` (the older spelling; a strategy may still override it)."""
        return self.triggers(cfg).period_s

    def prepare(self, cfg: Config, say=None) -> None:  # noqa: B027 - optional hook
        """Before the mission (evaluation.run.explore): open what the strategy needs beyond the belief,
        e.g. a model client; bad settings raise OpalInputError here, before any clock starts."""

    def take_charged_compute_s(self) -> float:
        """Compute time the last ``decide`` stands for beyond its measured wall time (a model answer
        replayed from the cache costs the latency of the query that gave it); the mission adds it
        to T_compute. Reading it resets it."""
        return 0.0

    def evidence(self) -> dict[str, dict[str, bytes]]:
        """Files of the decisions' evidence for the run folder: ``{folder: {file name: bytes}}``,
        written under ``evidence/`` (the language-model selectors' prompts, images, answers)."""
        return {}

    def summary(self) -> dict[str, Any]:
        """Strategy-specific counters for metrics.json."""
        return {}


class CountingStrategy(Strategy):
    """A strategy that counts its work in ``counters`` (metrics.json's ``strategy``, sorted);
    ``count_tour`` keeps the tour solver's bookkeeping (which solver, fallbacks) in one place."""

    def __init__(self) -> None:
        self.counters: Counter[str] = Counter()

    def count_tour(self, tour, rec: dict[str, Any] | None = None) -> None:
        """Count a solved tour (``planning.tsp.Tour``): its solver, and a fallback with its reason
        (also in the decision record ``rec``, when given)."""
        self.counters[f"tsp_{tour.solver}"] += 1
        if tour.fallback:
            self.counters["tsp_fallbacks"] += 1
            if rec is not None:
                rec["tsp_fallback"] = tour.fallback

    def summary(self) -> dict[str, Any]:
        return {k: int(v) for k, v in sorted(self.counters.items())}
