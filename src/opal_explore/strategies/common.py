"""Pieces the baselines share: viewpoint voxels, targets from a distance field, the global
nearest-frontier fallback and the last flight direction."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from opal_explore.belief import Belief, Decision, Target
from opal_explore.decision.vicinity import by_cost, evaluate_frontiers
from opal_explore.frontiers.finder import Frontier
from opal_explore.geometry import wrap_angle
from opal_explore.grid import GridSpec


def flat_of(grid: GridSpec, pos) -> int:
    return int(grid.flat(grid.index_of(np.asarray(pos, dtype=float)))[0])


def flats_of(grid: GridSpec, points) -> np.ndarray:
    """Flat voxel indices (int64) of world points (N, 3), in one call."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return grid.flat(grid.index_of(pts)) if len(pts) else np.zeros(0, dtype=np.int64)


def candidate_frontiers(belief: Belief) -> list[Frontier]:
    """Active frontiers with viewpoints that are not given up (by id)."""
    return [f for f in belief.frontiers.active() if f.viewpoints and f.id not in belief.given_up]


def begin_decision(strategy, belief: Belief) -> tuple[dict[str, Any], list[Frontier]]:
    """Count the decision (or the re-decision in flight) in ``strategy.counters`` and start its
    record; returns ``(record, candidate frontiers)``."""
    strategy.counters["redecisions" if belief.in_flight else "decisions"] += 1
    return {"method": strategy.name}, candidate_frontiers(belief)


def finish(rec: dict[str, Any]) -> Decision:
    """No frontier left to go to."""
    return Decision(action="finish", reason="no_reachable_frontier", record=rec)


def viewpoint_target(f: Frontier, index: int, field, grid: GridSpec, order: list[int] | None = None) -> Target:
    """Target at viewpoint ``index`` of ``f`` with the grid path from ``field`` (None: no path, the
    mission searches one); the cluster's other viewpoints (in ``order`` when given) are the
    alternatives target validation tries."""
    vp = f.viewpoints[index]
    rest = order if order is not None else range(len(f.viewpoints))
    others = [(np.asarray(f.viewpoints[i].pos, dtype=float), float(f.viewpoints[i].yaw)) for i in rest if i != index]
    return Target(kind="frontier", position=np.asarray(vp.pos, dtype=float), yaw=float(vp.yaw), frontier_id=f.id,
                  cells=f.cells, path=None if field is None else field.path(flat_of(grid, vp.pos)),
                  alternatives=others)


def nearest_anywhere(belief: Belief, rec: dict) -> Decision:
    """The admissible frontier with the lowest planner cost anywhere (one search), else finish."""
    evals, field = evaluate_frontiers(belief, None)
    reach = by_cost(e for e in evals if e.admissible)
    if not reach:
        return finish(rec)
    best = reach[0]
    rec["chosen_id"] = best.id
    rec["fallback"] = "nearest"
    assert best.viewpoint_index is not None
    return Decision(action="go", target=viewpoint_target(best.frontier, best.viewpoint_index, field,
                                                         belief.omap.grid), record=rec)


def last_direction(belief: Belief, min_step_m: float | None = None) -> np.ndarray | None:
    """Unit xy-z direction of the last flight (from the recent trace, over at least
    ``min_step_m``, default ``planner.last_direction_min_step_m``), None when hovering since the
    start. The drone brakes before every decision, so this stands in for its velocity."""
    if min_step_m is None:
        min_step_m = belief.cfg.planner.last_direction_min_step_m
    tr = belief.trace
    if len(tr) < 2:
        return None
    here = np.asarray(tr[-1], dtype=float)
    for p in reversed(tr[:-1]):
        d = here - np.asarray(p, dtype=float)
        n = float(np.linalg.norm(d))
        if n >= min_step_m:
            return d / n
    return None


def yaw_time_s(yaw_from: float, yaw_to: float, yaw_rate_max_dps: float) -> float:
    d = wrap_angle(float(yaw_to) - float(yaw_from))
    return abs(d) / math.radians(yaw_rate_max_dps)
