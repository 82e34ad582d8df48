"""FUEL-style exploration (Zhou et al., RA-L 2021) on the shared stack.

At every decision:
1. Global tour: an asymmetric TSP from the drone (the depot, free return) through the best
   viewpoint of every active cluster. The depot row is the shared planner cost from one grid
   search from the pose; viewpoint-to-viewpoint costs ``max(L / v_max, |dyaw| / yaw_rate)`` are
   cached per pair of clusters (FUEL's ``updateFrontierCostMatrix``: only new clusters get new
   entries), L by line of sight when the segment is free, else by a search bounded at
   ``fuel.pair_search_max_m`` (FUEL: A* with a time limit), else the lower bound
   ``max(straight line, bound)``. Solved with LKH (planning/tsp.py).
2. Local refinement (FUEL's ``refineLocalTour``): for the first ``fuel.refined_num`` clusters
   along the tour (stopping past ``fuel.refined_radius_m`` once two are in), choose one of each
   cluster's good viewpoints (coverage >= ``max_decay`` of its best) minimising the chained cost;
   the first hop exact from the pose search, the later hops by straight line.
3. Fly to the first refined viewpoint. Re-decided when the target is covered, blocked, invalid
   or reached, and every ``fuel.replan_period_s`` of flight (FUEL's periodic re-plan).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from opal_explore.frontiers.finder import Frontier
from opal_explore.planning.cost import planner_cost
from opal_explore.planning.search import segment_free
from opal_explore.planning.tsp import solve_open_tour
from opal_explore.strategies.base import Belief, Decision, Strategy
from opal_explore.strategies.common import (
    begin_decision,
    finish,
    flats_of,
    viewpoint_target,
)

PairKey = tuple[int, tuple[float, float, float]]


def _key(f: Frontier) -> PairKey:
    p = f.viewpoints[0].pos
    return f.id, (round(float(p[0]), 3), round(float(p[1]), 3), round(float(p[2]), 3))


def good_viewpoints(f: Frontier, top_view_num: int, max_decay: float) -> list[int]:
    """Indices of the viewpoints FUEL's refinement considers: the top ones with coverage at least
    ``max_decay`` of the best (``getViewpointsInfo``)."""
    best = f.viewpoints[0].coverage
    return [i for i, vp in enumerate(f.viewpoints[:top_view_num]) if vp.coverage >= max_decay * best] or [0]


def refine_local(first_cost: np.ndarray, positions: list[np.ndarray], yaws: list[np.ndarray],
                 v_max: float, yaw_rate_dps: float) -> list[int]:
    """Layered shortest path (FUEL's ``refineLocalTour``): layer k holds candidate viewpoints of
    the k-th cluster on the tour; ``first_cost`` holds the costs from the pose to layer 0; later
    hops cost ``max(|p_a - p_b| / v_max, |dyaw| / yaw_rate)``. Returns the chosen index per layer."""
    acc = np.asarray(first_cost, dtype=float)
    back: list[np.ndarray] = []
    for k in range(1, len(positions)):
        d = np.linalg.norm(positions[k - 1][:, None, :] - positions[k][None, :, :], axis=2) / v_max
        dy = np.abs((yaws[k][None, :] - yaws[k - 1][:, None] + math.pi) % (2 * math.pi) - math.pi)
        hop = np.maximum(d, dy / math.radians(yaw_rate_dps))
        tot = acc[:, None] + hop
        back.append(np.argmin(tot, axis=0))
        acc = tot.min(axis=0)
    choice = [int(np.argmin(acc))]
    for b in reversed(back):
        choice.append(int(b[choice[-1]]))
    return choice[::-1]


class FuelStrategy(Strategy):
    name = "fuel"

    def __init__(self) -> None:
        self._pairs: dict[tuple[PairKey, PairKey], float] = {}  # path length between best viewpoints
        self.counters: Counter[str] = Counter()

    def redecide_period_s(self, cfg) -> float:
        return float(cfg.fuel.replan_period_s)

    # -- pair costs ---------------------------------------------------------------------------

    def _update_pairs(self, belief: Belief, fronts: list[Frontier], keys: list[PairKey]) -> None:
        """Lengths between the best viewpoints of every pair of clusters; new clusters only."""
        alive = set(keys)
        self._pairs = {k: v for k, v in self._pairs.items() if k[0] in alive and k[1] in alive}
        known = {k for pair in self._pairs for k in pair}
        bound = belief.cfg.fuel.pair_search_max_m
        grid = belief.omap.grid
        pos = np.array([f.viewpoints[0].pos for f in fronts], dtype=float).reshape(-1, 3)
        esc = belief.cfg.planner.escape_radius_m
        for i, ki in enumerate(keys):
            if ki in known and all((ki, kj) in self._pairs for kj in keys if kj != ki):
                continue
            need: list[int] = []
            for j, kj in enumerate(keys):
                if j == i or (ki, kj) in self._pairs:
                    continue
                d = float(np.linalg.norm(pos[i] - pos[j]))
                if d > bound:
                    self._set_pair(ki, kj, d)
                elif segment_free(belief.omap, pos[i], pos[j], escape_radius_m=esc):
                    self._set_pair(ki, kj, d)
                    self.counters["pair_line_of_sight"] += 1
                else:
                    need.append(j)
            if need:
                self.counters["pair_searches"] += 1
                flats = flats_of(grid, pos[need])
                field = belief.planner.distance_field(belief.omap, pos[i], max_length_m=bound, targets=flats)
                for j, length in zip(need, field.lengths(flats), strict=True):
                    d = float(np.linalg.norm(pos[i] - pos[j]))
                    self._set_pair(ki, keys[j], float(length) if math.isfinite(length) else max(d, bound))

    def _set_pair(self, a: PairKey, b: PairKey, length: float) -> None:
        self._pairs[(a, b)] = length
        self._pairs[(b, a)] = length

    # -- the decision -------------------------------------------------------------------------

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        fc, vcfg, w_dir = cfg.fuel, cfg.vehicle, cfg.planner.w_dir
        grid = belief.omap.grid
        rec, fronts = begin_decision(self, belief)
        if not fronts:
            return finish(rec)
        keys = [_key(f) for f in fronts]
        self._update_pairs(belief, fronts, keys)
        # one search from the pose: exact lengths to every viewpoint the tour or refinement uses
        cands = [good_viewpoints(f, fc.top_view_num, fc.max_decay) for f in fronts]
        all_flats = flats_of(grid, [f.viewpoints[i].pos for f, c in zip(fronts, cands, strict=True) for i in c])
        cuts = np.cumsum([len(c) for c in cands])[:-1]
        flats = np.split(all_flats, cuts)
        field = belief.planner.distance_field(belief.omap, belief.pose.xyz, targets=all_flats)
        first = [field.lengths(fl) for fl in flats]
        reach = [k for k, f in enumerate(fronts) if math.isfinite(first[k][0])]
        if not reach:  # no best viewpoint reachable: the reachable good ones stand in
            reach = [k for k in range(len(fronts)) if np.isfinite(first[k]).any()]
        if not reach:
            rec["clusters"] = len(fronts)
            return finish(rec)
        yaw0 = belief.pose.yaw
        n = len(reach) + 1
        cost = np.zeros((n, n))
        pairs = self._pairs
        lengths = np.array([[0.0 if k == m else pairs[(keys[k], keys[m])] for m in reach] for k in reach])
        yaw = np.array([fronts[k].viewpoints[0].yaw for k in reach], dtype=float)
        dyaw = np.abs((yaw[None, :] - yaw[:, None] + math.pi) % (2 * math.pi) - math.pi)
        cost[1:, 1:] = np.maximum(lengths / vcfg.v_max_mps, dyaw / math.radians(vcfg.yaw_rate_max_dps))
        np.fill_diagonal(cost, 0.0)
        for a, k in enumerate(reach, start=1):
            L0 = first[k][0] if math.isfinite(first[k][0]) else float(np.min(first[k]))
            cost[0, a] = planner_cost(L0, yaw0, fronts[k].viewpoints[0].yaw, vcfg, w_dir)
        tour = solve_open_tour(cost, cfg.tsp)
        self.counters[f"tsp_{tour.solver}"] += 1
        if tour.fallback:
            self.counters["tsp_fallbacks"] += 1
            rec["tsp_fallback"] = tour.fallback
        order = [reach[a - 1] for a in tour.order]
        # local refinement of the first clusters along the tour
        layers = [order[0]]
        if fc.refine_local:
            layers = []
            for k in order[: fc.refined_num]:
                layers.append(k)
                if np.linalg.norm(fronts[k].viewpoints[0].pos - belief.pose.xyz) > fc.refined_radius_m and len(layers) >= 2:
                    break
        pos = [np.array([fronts[k].viewpoints[i].pos for i in cands[k]], dtype=float) for k in layers]
        yaws = [np.array([fronts[k].viewpoints[i].yaw for i in cands[k]], dtype=float) for k in layers]
        c0 = np.array([planner_cost(L, yaw0, y, vcfg, w_dir) for L, y in zip(first[layers[0]], yaws[0], strict=True)])
        choice = refine_local(c0, pos, yaws, vcfg.v_max_mps, vcfg.yaw_rate_max_dps)
        f = fronts[layers[0]]
        vp_index = cands[layers[0]][choice[0]]
        if not math.isfinite(c0[choice[0]]):  # the refined viewpoint is unreachable: best reachable one
            vp_index = cands[layers[0]][int(np.argmin(c0))]
        self.counters["refined_changes"] += int(vp_index != 0)
        by_cost = [cands[layers[0]][i] for i in np.argsort(c0, kind="stable")]
        by_cost += [i for i in range(len(f.viewpoints)) if i not in by_cost]
        rec.update({
            "clusters": len(fronts), "tour_ids": [int(fronts[k].id) for k in order[:12]],
            "tour_cost_s": round(tour.cost, 3), "tsp_solver": tour.solver,
            "refined_ids": [int(fronts[k].id) for k in layers], "viewpoint_index": int(vp_index),
            "chosen_id": int(f.id),
        })
        return Decision(action="go", target=viewpoint_target(f, vp_index, field, grid, order=by_cost), record=rec)

    def summary(self) -> dict[str, Any]:
        return {k: int(v) for k, v in sorted(self.counters.items())}
