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
   along the tour (stopping past ``fuel.refined_radius_m`` once two are in, measured to the best
   viewpoint at least ``fuel.min_candidate_dist_m`` away: ``getTopViewpointsInfo``), choose one of
   each cluster's good viewpoints (``getViewpointsInfo``: coverage above ``int(max_decay * best)``,
   those nearer than ``fuel.min_candidate_dist_m`` to the drone skipped unless none is left; the
   last cluster keeps only its first) minimising the chained cost; the first hop from the pose
   costs as above, with the heading change from ``Belief.velocity`` (a viewpoint with only a lower
   bound is left out), the later hops by line of sight, else a grid search bounded at
   ``fuel.search_max_m``, else the lower bound (FUEL's ``ViewNode::searchPath``).
4. Fly to the first refined viewpoint. Re-decided in flight by FUEL's FSM (:meth:`triggers`):
   the trajectory nearly done (``fuel.near_end_s``), any cluster ``fuel.covered_fraction``
   covered after ``fuel.covered_min_time_s`` on the trajectory (the target's cells and
   ``Target.watch``: every other cluster's), every ``fuel.replan_period_s``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from opal_explore.belief import Belief, Decision, ReplanTriggers
from opal_explore.frontiers.finder import Frontier
from opal_explore.geometry import wrap_angle
from opal_explore.planning.cost import planner_cost
from opal_explore.planning.search import GridPlanner, path_length, segment_free
from opal_explore.planning.tsp import solve_open_tour
from opal_explore.strategies.base import CountingStrategy, near_end_flight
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


def good_viewpoints(f: Frontier, top_view_num: int, max_decay: float, here: np.ndarray | None = None,
                    min_dist_m: float = 0.0) -> list[int]:
    """Indices of the viewpoints FUEL's refinement considers (``getViewpointsInfo``): in coverage
    order, at most ``top_view_num``, stopping at the first whose coverage is not above
    ``int(max_decay * best)``; viewpoints nearer than ``min_dist_m`` to ``here`` are skipped, unless
    that leaves none (then the distance limit is ignored)."""
    thresh = int(f.viewpoints[0].coverage * max_decay)

    def scan(limit: bool) -> list[int]:
        out: list[int] = []
        for i, vp in enumerate(f.viewpoints):
            if len(out) >= top_view_num or vp.coverage <= thresh:
                break
            if limit and float(np.linalg.norm(np.asarray(vp.pos, dtype=float) - here)) < min_dist_m:
                continue
            out.append(i)
        return out

    return (scan(True) if here is not None and min_dist_m > 0 else []) or scan(False) or [0]


def top_viewpoint(f: Frontier, here: np.ndarray, min_dist_m: float) -> int:
    """The cluster's viewpoint FUEL's ``getTopViewpointsInfo`` reports: the best one at least
    ``min_dist_m`` from ``here``, else the best."""
    for i, vp in enumerate(f.viewpoints):
        if float(np.linalg.norm(np.asarray(vp.pos, dtype=float) - here)) >= min_dist_m:
            return i
    return 0


def refine_local(first_cost: np.ndarray, positions: list[np.ndarray], yaws: list[np.ndarray],
                 v_max: float, yaw_rate_dps: float, hop_lengths: list[np.ndarray] | None = None) -> list[int]:
    """Layered shortest path (FUEL's ``refineLocalTour``): layer k holds candidate viewpoints of
    the k-th cluster on the tour; ``first_cost`` holds the costs from the pose to layer 0; the hop
    from viewpoint a of layer k-1 to b of layer k costs ``max(L / v_max, |dyaw| / yaw_rate)``
    (``ViewNode::computeCost`` at rest), ``L = hop_lengths[k-1][a, b]`` (straight lines when None).
    Returns the chosen index per layer."""
    acc = np.asarray(first_cost, dtype=float)
    back: list[np.ndarray] = []
    for k in range(1, len(positions)):
        if hop_lengths is None:
            length = np.linalg.norm(positions[k - 1][:, None, :] - positions[k][None, :, :], axis=2)
        else:
            length = hop_lengths[k - 1]
        dy = np.abs(wrap_angle(yaws[k][None, :] - yaws[k - 1][:, None]))
        hop = np.maximum(length / v_max, dy / math.radians(yaw_rate_dps))
        tot = acc[:, None] + hop
        back.append(np.argmin(tot, axis=0))
        acc = tot.min(axis=0)
    choice = [int(np.argmin(acc))]
    for b in reversed(back):
        choice.append(int(b[choice[-1]]))
    return choice[::-1]


def hop_lengths(belief: Belief, src: np.ndarray, dst: np.ndarray, bound_m: float,
                counters: Counter[str] | None = None, planner: GridPlanner | None = None) -> np.ndarray:
    """Path lengths (m) from each of ``src`` (A, 3) to each of ``dst`` (B, 3), as FUEL's
    ``ViewNode::searchPath`` gives them: the straight length when the segment is traversable,
    else a grid search bounded at ``bound_m`` (one bounded distance field per source, on
    ``planner``, default the belief's), else the lower bound ``max(straight line, bound)``.
    Grid path lengths between traversable voxels are symmetric, so the fields start from the
    smaller side (the last refined cluster keeps one viewpoint: one field for that hop)."""
    planner = planner or belief.planner
    if len(dst) < len(src):
        return hop_lengths(belief, dst, src, bound_m, counters, planner).T
    esc = belief.cfg.planner.escape_radius_m
    d = np.linalg.norm(src[:, None, :] - dst[None, :, :], axis=2)
    out = np.maximum(d, bound_m)
    flats = flats_of(belief.omap.grid, dst)
    for a in range(len(src)):
        rest = []
        for b in range(len(dst)):
            if d[a, b] < 1e-9 or segment_free(belief.omap, src[a], dst[b], escape_radius_m=esc):
                out[a, b] = d[a, b]
            elif d[a, b] <= bound_m:
                rest.append(b)
        if rest:
            field = planner.distance_field(belief.omap, src[a], max_length_m=bound_m,
                                           targets=flats[rest], escape_radius_m=esc)
            got = field.lengths(flats[rest])
            ok = np.isfinite(got)
            out[a, np.asarray(rest)[ok]] = got[ok]
            if counters is not None:
                counters["hop_searches"] += 1
    return out


# how a length from the pose is known
SEARCHED = 0  # settled by a search from the pose: exact, with its grid path
LINE_OF_SIGHT = 1  # the straight segment is traversable: its length
LOWER_BOUND = 2  # not reached within the bound: max(straight line, bound)
UNREACHABLE = 3  # an unbounded search did not reach it
_RECORD_TOUR_IDS = 12  # the decision record lists the tour's first clusters (log size)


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


class FuelStrategy(CountingStrategy):
    name = "fuel"

    def __init__(self) -> None:
        super().__init__()
        self._pairs: dict[tuple[PairKey, PairKey], float] = {}  # path length between best viewpoints
        self._hop_planner: GridPlanner | None = None  # the refinement's hop searches (keeps the pose row's field)

    def triggers(self, cfg) -> ReplanTriggers:
        """FUEL's FSM (fast_exploration_fsm.cpp, numbers from algorithm.xml): re-plan when the
        trajectory has under ``thresh_replan1`` left, when any cluster is covered past
        ``thresh_replan2`` (``isFrontierCovered``: the target's and every watched cluster's cells),
        every ``thresh_replan3``; the new plan starts ``replan_time`` after the decision. A path
        longer than ``radius_far`` is flown as its first 5 m (``planExploreMotion``): here a
        re-decision after that much path on one plan."""
        fc = cfg.fuel
        return ReplanTriggers(in_flight=True, period_s=fc.replan_period_s, near_end_s=fc.near_end_s,
                              covered_fraction=fc.covered_fraction, min_time_s=fc.covered_min_time_s,
                              truncate_m=fc.radius_far_m,
                              lag_s=fc.replan_lag_s, **near_end_flight(cfg, fc.near_end_before_braking))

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
            dyaw = np.abs(wrap_angle(yaw[None, :] - yaw[:, None]))
            cost[1:, 1:] = np.maximum(lengths / vcfg.v_max_mps, dyaw / math.radians(vcfg.yaw_rate_max_dps))
            np.fill_diagonal(cost, 0.0)
            here, vel = belief.pose.xyz, belief.velocity  # in flight: the heading-change term
            for a, k in enumerate(reach, start=1):
                vp = fronts[k].viewpoints[0]
                cost[0, a] = planner_cost(row.length[vp_of[k]], yaw0, vp.yaw, vcfg, cfg.planner.w_dir,
                                          velocity=vel, direction=vp.pos - here)
            tour = solve_open_tour(cost, cfg.tsp)
            self.count_tour(tour, rec)
            order = [reach[a - 1] for a in tour.order]
            if row.exact(vp_of[order[0]]):
                return order, tour
            # the tour starts on a lower bound: settle it (after a few, the whole row) and re-solve
            if first_searches < cfg.fuel.max_first_searches:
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
        here = np.asarray(belief.pose.xyz, dtype=float)
        near_m = fc.min_candidate_dist_m
        cands = [good_viewpoints(f, fc.top_view_num, fc.max_decay, here, near_m) for f in fronts]
        row_cands = [[0] + [i for i in c if i != 0] for c in cands]  # the tour's depot row: the best first
        row = PoseRow(belief, fronts, row_cands, fc.search_max_m)
        order, tour = self._tour(belief, fronts, keys, row, rec)
        self.counters["pose_searches"] += row.searches
        if order is None:
            # no good viewpoint of any cluster is reachable, but a cluster's lesser ones may be
            # (its best lies in a pocket of free space the drone cannot enter): rather than end the
            # flight, every viewpoint FUEL keeps (top_view_num) stands in
            wider = [list(range(min(len(f.viewpoints), fc.top_view_num))) for f in fronts]
            if wider != row_cands:
                self.counters["widened_to_all_viewpoints"] += 1
                cands = row_cands = wider
                row = PoseRow(belief, fronts, row_cands, fc.search_max_m)
                order, tour = self._tour(belief, fronts, keys, row, rec)
                self.counters["pose_searches"] += row.searches
        if order is None:
            rec["clusters"] = len(fronts)
            return finish(rec)
        yaw0 = belief.pose.yaw
        # local refinement of the first clusters along the tour (the radius test on the viewpoint
        # getTopViewpointsInfo reports: the best one at least min_candidate_dist away)
        layers = [order[0]]
        if fc.refine_local:
            layers = []
            for k in order[: fc.refined_num]:
                layers.append(k)
                top = fronts[k].viewpoints[top_viewpoint(fronts[k], here, near_m)].pos
                if np.linalg.norm(top - here) > fc.refined_radius_m and len(layers) >= 2:
                    break
        layer_vps = [list(cands[k]) for k in layers]
        if len(layers) > 1:  # FUEL keeps only the first viewpoint of the last cluster refined
            layer_vps[-1] = layer_vps[-1][:1]
        pos = [np.array([fronts[k].viewpoints[i].pos for i in vs], dtype=float) for k, vs in zip(layers, layer_vps, strict=True)]
        yaws = [np.array([fronts[k].viewpoints[i].yaw for i in vs], dtype=float) for k, vs in zip(layers, layer_vps, strict=True)]
        sl0 = row.cluster(layers[0])
        rows0 = [sl0.start + row_cands[layers[0]].index(i) for i in layer_vps[0]]
        first = [row.length[r] if row.exact(r) else math.inf for r in rows0]
        vel = belief.velocity  # FUEL's computeCost: the heading change from the velocity, first hop only
        c0 = np.array([planner_cost(L, yaw0, y, vcfg, w_dir, velocity=vel, direction=p - here)
                       for L, y, p in zip(first, yaws[0], pos[0], strict=True)])
        if len(pos) > 1 and (self._hop_planner is None or self._hop_planner.grid is not grid):
            self._hop_planner = GridPlanner(grid)
        hops = [hop_lengths(belief, pos[k - 1], pos[k], fc.search_max_m, self.counters, self._hop_planner)
                for k in range(1, len(pos))]
        choice = refine_local(c0, pos, yaws, vcfg.v_max_mps, vcfg.yaw_rate_max_dps, hops)
        f = fronts[layers[0]]
        pick = choice[0]
        if not math.isfinite(c0[pick]):  # the refined viewpoint has no exact cost: best one that has
            pick = int(np.argmin(c0))
        vp_index = layer_vps[0][pick]
        self.counters["refined_changes"] += int(vp_index != 0)
        by_cost = [layer_vps[0][i] for i in np.argsort(c0, kind="stable")]
        by_cost += [i for i in range(len(f.viewpoints)) if i not in by_cost]
        field = row.path_field(rows0[pick])
        self.counters["target_without_path"] += int(field is None)
        rec.update({
            "clusters": len(fronts), "tour_ids": [int(fronts[k].id) for k in order[:_RECORD_TOUR_IDS]],
            "tour_cost_s": round(tour.cost, 3), "tsp_solver": tour.solver,
            "refined_ids": [int(fronts[k].id) for k in layers], "viewpoint_index": int(vp_index),
            "chosen_id": int(f.id), "pose_searches": row.searches,
        })
        target = viewpoint_target(f, vp_index, field, grid, order=by_cost)
        # FUEL's isFrontierCovered checks every cluster (dormant ones too), not only the target's
        target.watch = [g.cells for g in belief.frontiers.active() if g.id != f.id]
        return Decision(action="go", target=target, record=rec)

