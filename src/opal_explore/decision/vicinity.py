"""Reachable-vicinity filter (paper Sec. III-A, Eq. 1) and the shared frontier evaluation.

    V_{r_v,t} = { f in F_t : ||a_f - x_t|| <= r_v  and  q_t(f) = 1 }

``a_f`` is the frontier average, ``x_t`` the robot position and ``q_t(f) = 1`` when one of the
frontier's ranked viewpoints is a valid next target: it is traversable (clearance from occupied and
unknown space) and the grid search finds a path to it from the current pose. Only frontiers inside
``r_v`` need the path check; their cost is the shared planner cost of the best admissible viewpoint.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from opal_explore.belief import Belief
from opal_explore.frontiers.finder import Frontier
from opal_explore.planning.cost import planner_cost


@dataclass
class FrontierEval:
    """One active frontier at a decision: what the decision layer knows of it."""

    frontier: Frontier
    distance_m: float  # ||a_f - x_t||
    in_radius: bool
    admissible: bool | None = None  # q_t(f); None where not evaluated (outside r_v)
    cost: float | None = None  # planner cost of the best admissible viewpoint
    viewpoint_index: int | None = None  # which ranked viewpoint that is
    path_length_m: float | None = None

    @property
    def id(self) -> int:
        return self.frontier.id

    def record(self) -> dict:
        """The decisions.jsonl entry for this frontier."""
        f = self.frontier
        vp = f.viewpoints[self.viewpoint_index if self.viewpoint_index is not None else 0] if f.viewpoints else None
        return {
            "id": int(f.id),
            "average": [round(float(v), 3) for v in f.average],
            "viewpoint": None if vp is None else [*(round(float(v), 3) for v in vp.pos), round(float(vp.yaw), 4)],
            "cost": None if self.cost is None else round(float(self.cost), 4),
            "admissible": self.admissible,
            "cells": int(f.n_cells),
        }


def path_budget_m(r_v_m: float | None, belief: Belief) -> float | None:
    """Longest grid path that still makes a frontier inside r_v admissible (None: unbounded).

    A frontier 3 m away behind a wall whose only path is a 40 m detour is not "the immediate next
    move"; the budget keeps the search local and its cost bounded.
    """
    if r_v_m is None:
        return None
    ring = belief.cfg.frontier.viewpoint_ring_max_m
    return belief.cfg.opal.vicinity_path_factor * (r_v_m + ring)


def evaluate_frontiers(belief: Belief, r_v_m: float | None, exclude: set[int] | None = None):
    """Evaluate every active frontier: distance to ``a_f`` for all; q_t(f) and cost inside r_v.

    One grid search from the pose serves every frontier inside r_v. Its viewpoints are the
    targets, grouped by frontier, each with the yaw part of its planner cost as slack
    (``v_max * planner_cost(0, ...)``, in metres): the search stops as soon as no frontier's best
    cost can still drop, which leaves the costs, q_t(f) and the best viewpoints exactly as a
    full search would (GridPlanner.distance_field, group stop).

    Returns ``(evals, field)`` with ``field`` the distance field of the grid search from the pose
    (valid until the planner's next search; exact at every best viewpoint, and complete within
    the budget when no frontier is admissible).
    """
    exclude = (exclude or set()) | belief.given_up
    x_t = belief.pose.xyz
    grid = belief.omap.grid
    vcfg = belief.cfg.vehicle
    w_dir = belief.cfg.planner.w_dir
    evals: list[FrontierEval] = []
    targets: list[int] = []
    groups: list[int] = []
    slack_m: list[float] = []
    for f in belief.frontiers.active():
        if f.id in exclude:
            continue
        d = float(np.linalg.norm(f.average - x_t))
        inside = r_v_m is None or d <= r_v_m
        e = FrontierEval(frontier=f, distance_m=d, in_radius=inside)
        evals.append(e)
        if inside and f.viewpoints:
            pts = np.array([vp.pos for vp in f.viewpoints])
            targets.extend(grid.flat(grid.index_of(pts)).tolist())
            groups.extend([len(evals) - 1] * len(f.viewpoints))
            # hovering: cost * v_max = max(L, v_max * cost at length 0)
            slack_m.extend(vcfg.v_max_mps * planner_cost(0.0, belief.pose.yaw, vp.yaw, vcfg, w_dir)
                           for vp in f.viewpoints)
    group_stop: dict[str, np.ndarray] = {}
    if targets:
        group_stop = {"groups": np.asarray(groups, dtype=np.int64),
                      "target_slack_m": np.asarray(slack_m, dtype=np.float64)}
    field = belief.planner.distance_field(
        belief.omap, x_t, max_length_m=path_budget_m(r_v_m, belief),
        targets=np.asarray(targets, dtype=np.int64) if targets else None, **group_stop,
    )
    for e in evals:
        if not e.in_radius:
            continue
        score_viewpoints(e, field, belief.pose.yaw, vcfg, w_dir, grid)
    return evals, field


def score_viewpoints(e: FrontierEval, field, yaw: float, vcfg, w_dir: float, grid) -> None:
    """Fill ``admissible``, ``cost`` and the best viewpoint of one evaluation from a distance field.

    Viewpoints the field did not reach (inf) are skipped; after a group-stopped search those are
    exactly the ones that could not beat the frontier's best (first index wins ties, as before)."""
    e.admissible = False
    f = e.frontier
    if not f.viewpoints:
        return
    pts = np.array([vp.pos for vp in f.viewpoints])
    lengths = field.lengths(grid.flat(grid.index_of(pts)))
    best = math.inf
    for i, (vp, length) in enumerate(zip(f.viewpoints, lengths, strict=True)):
        if not math.isfinite(length):
            continue
        c = planner_cost(float(length), yaw, vp.yaw, vcfg, w_dir)
        if c < best:
            best, e.viewpoint_index, e.path_length_m = c, i, float(length)
    if math.isfinite(best):
        e.admissible, e.cost = True, best


def _cost_then_id(e: FrontierEval) -> tuple[float | None, int]:
    return (e.cost, e.id)


def by_cost(evals: Iterable[FrontierEval]) -> list[FrontierEval]:
    """The evaluated frontiers lowest planner cost first, ties by the lower id: the one order of
    every lowest-cost choice (NF/NFP, V, the fallbacks), so that they all agree on a tie."""
    return sorted(evals, key=_cost_then_id)


def lowest_cost(evals: Iterable[FrontierEval]) -> FrontierEval:
    """The first of :func:`by_cost` (``evals`` not empty)."""
    return min(evals, key=_cost_then_id)


def vicinity_set(evals: list[FrontierEval]) -> list[FrontierEval]:
    """Eq. 1: the evaluated frontiers inside r_v with q_t(f) = 1, lowest cost first (ties by id)."""
    return by_cost(e for e in evals if e.in_radius and e.admissible)


# the decision gate's outcomes (Sec. III-B)
Gate = Literal["recover", "go", "branch"]


def decision_gate(n_vicinity: int) -> Gate:
    """Sec. III-B: |V| = 0 -> "recover", |V| = 1 -> "go", |V| > 1 -> "branch" (a branch point)."""
    if n_vicinity <= 0:
        return "recover"
    if n_vicinity == 1:
        return "go"
    return "branch"
