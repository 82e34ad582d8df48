"""FUEL-style exploration (Zhou et al., RA-L 2021) on the shared stack.

At every decision:
1. Costs, FUEL's ``ViewNode::computeCost``: ``max(L / v_max, |dyaw| / yaw_rate)``, with L from
   ``ViewNode::searchPath``: the straight line when it is traversable, else an A* with a time
   limit (1 ms, ``astar/max_search_time``) and a fallback cost. Here the searches are bounded by
   path length, ``fuel.search_max_m``, never by wall time (no motion decision reads a clock), and
   the fallback is the lower bound ``max(straight line, bound)``.
   - Depot row (pose -> each cluster's best viewpoint, FUEL's ``getFullCostMatrix``): one Dijkstra
     from the pose bounded at ``fuel.search_max_m``, to the good viewpoints of every cluster; a
     viewpoint it does not reach gets the straight length when the segment is traversable, else
     the lower bound.
   - Pairs (FUEL's ``updateFrontierCostMatrix``): cached by (cluster id, best viewpoint), computed
     only for new clusters: line of sight, else A* bounded at ``fuel.search_max_m``, else the
     lower bound.
2. Global tour: an asymmetric TSP from the drone (the depot, free return) through the best
   viewpoint of every cluster, solved with LKH (planning/tsp.py). When the tour starts at a
   cluster whose depot cost is only a lower bound, one search from the pose settles that
   cluster's viewpoints (and every viewpoint nearer) and the tour is solved again, so the first
   move always rests on an exact cost; the other depot entries stay lower bounds, so with an
   optimal tour solver the first cluster is the one the exact depot row would give.
3. Local refinement (FUEL's ``refineLocalTour``): for the first ``fuel.refined_num`` clusters
   along the tour (stopping past ``fuel.refined_radius_m`` once two are in), choose one of each
   cluster's good viewpoints (coverage >= ``max_decay`` of its best) minimising the chained cost;
   the first hop from the pose costs above (a viewpoint with only a lower bound is left out), the
   later hops by straight line.
4. Fly to the first refined viewpoint. Re-decided when the target is covered, blocked, invalid
   or reached, and every ``fuel.replan_period_s`` of flight (FUEL's periodic re-plan).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from opal_explore.frontiers.finder import Frontier
from opal_explore.planning.cost import planner_cost
from opal_explore.planning.search import path_length, segment_free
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


# how a length from the pose is known
SEARCHED = 0  # settled by a search from the pose: exact, with its grid path
LINE_OF_SIGHT = 1  # the straight segment is traversable: its length
LOWER_BOUND = 2  # not reached within the bound: max(straight line, bound)
UNREACHABLE = 3  # an unbounded search did not reach it
MAX_FIRST_SEARCHES = 3  # lower-bounded tour starts settled one at a time; then the whole row at once


class PoseRow:
    """Lengths (m) from the pose to the good viewpoints of every cluster (FUEL's depot row and the
    refinement's first hop), as flat arrays; cluster k owns ``slice(start[k], start[k + 1])``, its
    best viewpoint first. Built from one search bounded at ``bound_m``; :meth:`settle` searches
    further, unbounded, when the tour needs an exact cost."""

    def __init__(self, belief: Belief, fronts: list[Frontier], cands: list[list[int]], bound_m: float):
        self.belief = belief
        self.bound_m = float(bound_m)
        self.esc = belief.cfg.planner.escape_radius_m
        self.pos = np.array([fronts[k].viewpoints[i].pos for k, c in enumerate(cands) for i in c],
                            dtype=float).reshape(-1, 3)
        self.flats = flats_of(belief.omap.grid, self.pos)
        self.start = np.concatenate([[0], np.cumsum([len(c) for c in cands])]).astype(np.int64)
        self.euclid = np.linalg.norm(self.pos - np.asarray(belief.pose.xyz, dtype=float), axis=1)
        n = len(self.pos)
        self.length = np.maximum(self.euclid, self.bound_m)
        self.kind = np.full(n, LOWER_BOUND, dtype=np.int8)
        self.source = np.full(n, -1, dtype=np.int64)  # which search settled it
        self.searches = 0
        self.field = None
        self._search(self.flats, self.bound_m)

    def _search(self, targets: np.ndarray, max_length_m: float | None) -> None:
        b = self.belief
        self.field = b.planner.distance_field(b.omap, b.pose.xyz, max_length_m=max_length_m,
                                              targets=targets, escape_radius_m=self.esc)
        self.searches += 1
        got = self.field.lengths(self.flats)
        hit = np.isfinite(got)
        self.length[hit] = got[hit]
        self.kind[hit] = SEARCHED
        self.source[hit] = self.searches
        if max_length_m is None:  # an unbounded search settles every reachable target
            miss = ~hit & np.isin(self.flats, targets)
            self.kind[miss] = UNREACHABLE
            self.length[miss] = math.inf

    def exact(self, i: int) -> bool:
        """Is length ``i`` exact (searched or straight)? Tries the line of sight of a bound first
        (FUEL's ``searchPath`` does so before any search)."""
        if self.kind[i] == LOWER_BOUND and segment_free(self.belief.omap, self.belief.pose.xyz, self.pos[i],
                                                        escape_radius_m=self.esc):
            self.kind[i] = LINE_OF_SIGHT
            self.length[i] = self.euclid[i]
        return self.kind[i] in (SEARCHED, LINE_OF_SIGHT)

    def cluster(self, k: int) -> slice:
        return slice(int(self.start[k]), int(self.start[k + 1]))

    def settle(self, clusters: list[int]) -> None:
        """One unbounded search from the pose that stops once the good viewpoints of ``clusters``
        are settled (every viewpoint nearer is settled on the way)."""
        idx = np.concatenate([np.arange(self.start[k], self.start[k + 1]) for k in clusters])
        self._search(self.flats[idx], None)

    def path_field(self, i: int):
        """The field holding the grid path to viewpoint ``i``, None when it has none (straight, or
        settled by an earlier search whose field is gone)."""
        return self.field if self.kind[i] == SEARCHED and self.source[i] == self.searches else None


class FuelStrategy(Strategy):
    name = "fuel"

    def __init__(self) -> None:
        self._pairs: dict[tuple[PairKey, PairKey], float] = {}  # path length between best viewpoints
        self.counters: Counter[str] = Counter()

    def redecide_period_s(self, cfg) -> float:
        return float(cfg.fuel.replan_period_s)

    # -- pair costs ---------------------------------------------------------------------------

    def _update_pairs(self, belief: Belief, fronts: list[Frontier], keys: list[PairKey]) -> None:
        """Lengths between the best viewpoints of every pair of clusters, new pairs only
        (FUEL's ``updateFrontierCostMatrix``): line of sight, else A* bounded at
        ``fuel.search_max_m``, else the lower bound ``max(straight line, bound)``."""
        alive = set(keys)
        self._pairs = {k: v for k, v in self._pairs.items() if k[0] in alive and k[1] in alive}
        bound = belief.cfg.fuel.search_max_m
        pos = np.array([f.viewpoints[0].pos for f in fronts], dtype=float).reshape(-1, 3)
        esc = belief.cfg.planner.escape_radius_m
        pairs = self._pairs
        for i, ki in enumerate(keys):
            for j in range(i + 1, len(keys)):
                kj = keys[j]
                if (ki, kj) in pairs:
                    continue
                d = float(np.linalg.norm(pos[i] - pos[j]))
                if d > bound:
                    length = d  # no path within the bound: the straight line is the lower bound
                elif segment_free(belief.omap, pos[i], pos[j], escape_radius_m=esc):
                    length = d
                    self.counters["pair_line_of_sight"] += 1
                else:
                    self.counters["pair_searches"] += 1
                    path = belief.planner.search(belief.omap, pos[i], pos[j], max_length_m=bound,
                                                 escape_radius_m=esc)
                    length = path_length(path) if path is not None else max(d, bound)
                pairs[(ki, kj)] = length
                pairs[(kj, ki)] = length

    # -- the decision -------------------------------------------------------------------------

    def _tour(self, belief: Belief, fronts: list[Frontier], keys: list[PairKey], row: PoseRow, rec: dict):
        """The global tour (cluster indices) over the clusters the pose row does not rule out;
        settles the depot cost of its first cluster (see the module docstring). None: no cluster
        reachable."""
        cfg, vcfg = belief.cfg, belief.cfg.vehicle
        yaw0 = belief.pose.yaw
        first_searches = 0
        while True:
            best = row.start[:-1]
            reach = [k for k in range(len(fronts)) if row.kind[best[k]] != UNREACHABLE]
            vp_of = {k: int(best[k]) for k in reach}
            if not reach:  # no best viewpoint reachable: the reachable good ones stand in
                for k in range(len(fronts)):
                    sl = row.cluster(k)
                    ok = np.flatnonzero(row.kind[sl] != UNREACHABLE)
                    if ok.size:
                        vp_of[k] = sl.start + int(ok[np.argmin(row.length[sl][ok])])
                reach = sorted(vp_of)
            if not reach:
                return None, None
            n = len(reach) + 1
            cost = np.zeros((n, n))
            pairs = self._pairs
            lengths = np.array([[0.0 if k == m else pairs[(keys[k], keys[m])] for m in reach] for k in reach])
            yaw = np.array([fronts[k].viewpoints[0].yaw for k in reach], dtype=float)
            dyaw = np.abs((yaw[None, :] - yaw[:, None] + math.pi) % (2 * math.pi) - math.pi)
            cost[1:, 1:] = np.maximum(lengths / vcfg.v_max_mps, dyaw / math.radians(vcfg.yaw_rate_max_dps))
            np.fill_diagonal(cost, 0.0)
            here, vel = belief.pose.xyz, belief.velocity  # in flight: the heading-change term
            for a, k in enumerate(reach, start=1):
                vp = fronts[k].viewpoints[0]
                cost[0, a] = planner_cost(row.length[vp_of[k]], yaw0, vp.yaw, vcfg, cfg.planner.w_dir,
                                          velocity=vel, direction=vp.pos - here)
            tour = solve_open_tour(cost, cfg.tsp)
            self.counters[f"tsp_{tour.solver}"] += 1
            if tour.fallback:
                self.counters["tsp_fallbacks"] += 1
                rec["tsp_fallback"] = tour.fallback
            order = [reach[a - 1] for a in tour.order]
            if row.exact(vp_of[order[0]]):
                return order, tour
            # the tour starts on a lower bound: settle it (after a few, the whole row) and re-solve
            if first_searches < MAX_FIRST_SEARCHES:
                first_searches += 1
                self.counters["pose_first_searches"] += 1
                row.settle([order[0]])
            else:
                self.counters["pose_full_searches"] += 1
                row.settle(list(range(len(fronts))))

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        fc, vcfg, w_dir = cfg.fuel, cfg.vehicle, cfg.planner.w_dir
        grid = belief.omap.grid
        rec, fronts = begin_decision(self, belief)
        if not fronts:
            return finish(rec)
        keys = [_key(f) for f in fronts]
        self._update_pairs(belief, fronts, keys)
        cands = [good_viewpoints(f, fc.top_view_num, fc.max_decay) for f in fronts]
        row = PoseRow(belief, fronts, cands, fc.search_max_m)
        order, tour = self._tour(belief, fronts, keys, row, rec)
        self.counters["pose_searches"] += row.searches
        wider = [list(range(min(len(f.viewpoints), fc.top_view_num))) for f in fronts] if order is None else cands
        if wider != cands:
            # no good viewpoint of any cluster is reachable, but a cluster's lesser ones may be
            # (its best lies in a pocket of free space the drone cannot enter): rather than end the
            # flight, every viewpoint FUEL keeps (top_view_num) stands in
            self.counters["widened_to_all_viewpoints"] += 1
            cands = wider
            row = PoseRow(belief, fronts, cands, fc.search_max_m)
            order, tour = self._tour(belief, fronts, keys, row, rec)
            self.counters["pose_searches"] += row.searches
        if order is None:
            rec["clusters"] = len(fronts)
            return finish(rec)
        yaw0 = belief.pose.yaw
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
        sl0 = row.cluster(layers[0])
        first = [row.length[i] if row.exact(i) else math.inf for i in range(sl0.start, sl0.stop)]
        here, vel = belief.pose.xyz, belief.velocity
        c0 = np.array([planner_cost(L, yaw0, y, vcfg, w_dir, velocity=vel, direction=p - here)
                       for L, y, p in zip(first, yaws[0], pos[0], strict=True)])
        choice = refine_local(c0, pos, yaws, vcfg.v_max_mps, vcfg.yaw_rate_max_dps)
        f = fronts[layers[0]]
        pick = choice[0]
        if not math.isfinite(c0[pick]):  # the refined viewpoint has no exact cost: best one that has
            pick = int(np.argmin(c0))
        vp_index = cands[layers[0]][pick]
        self.counters["refined_changes"] += int(vp_index != 0)
        by_cost = [cands[layers[0]][i] for i in np.argsort(c0, kind="stable")]
        by_cost += [i for i in range(len(f.viewpoints)) if i not in by_cost]
        field = row.path_field(sl0.start + pick)
        self.counters["target_without_path"] += int(field is None)
        rec.update({
            "clusters": len(fronts), "tour_ids": [int(fronts[k].id) for k in order[:12]],
            "tour_cost_s": round(tour.cost, 3), "tsp_solver": tour.solver,
            "refined_ids": [int(fronts[k].id) for k in layers], "viewpoint_index": int(vp_index),
            "chosen_id": int(f.id), "pose_searches": row.searches,
        })
        return Decision(action="go", target=viewpoint_target(f, vp_index, field, grid, order=by_cost), record=rec)

    def summary(self) -> dict[str, Any]:
        return {k: int(v) for k, v in sorted(self.counters.items())}
