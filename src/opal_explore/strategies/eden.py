"""EDEN-style dual-layer exploration (NKU-MobFly-Robotics/EDEN) on the shared stack.

Global layer: a sparse topological graph of the explored free space (at most one node per cell
of ``eden.node_spacing_m``, at the traversable voxel nearest the cell centre; an edge between
nodes of neighbouring cells where a grid path of at most ``eden.edge_max_diagonals`` cell
diagonals exists, found by one bounded search per new node: EDEN's MR-DTG) routes
between *regions*, the cells of ``eden.region_size_m`` that hold frontiers (EDEN's frontier
grid). Graph distances from the drone and between regions go to a fast approximate ATSP
(nearest neighbour + or-opt, planning/tsp.py).

Local layer (EDEN's ``FindFastExpTarget``): the viewpoints of the first region of the route and
of every region within ``eden.h_near_share`` (0.8) of ``eden.h_thresh_m`` of path are scored
``amp * exp(-lambda_e * t)`` with ``t = max(L / v1, yaw_gain * |dyaw| / yaw_rate_max) + a_cost``
(``GetGainExp1``), ``L`` the grid path length (one search from the pose), ``a_cost`` the time
of the turn from the flight direction (``Belief.velocity``; at rest the last flight direction)
onto the grid path's point ``eden.lookahead_m`` along it (EDEN's ``path_temp[4]``; see
:func:`local_scores`), ``amp`` ``eden.short_path_factor`` for paths under ``eden.short_path_m``
(fewer than four 0.6 m nodes), else 1: a heading change costs time, so the drone keeps going the way it flies. As in EDEN there
is no information-gain factor (its viewpoints all see enough). A target viewpoint the drone came
within ``eden.reach_m`` and ``eden.reach_yaw_rad`` of is removed (``ViewPointsCheck``). The
strategy is asked again in flight by EDEN's FSM numbers (:meth:`EdenStrategy.triggers`). The
graph is updated incrementally (new cells, nodes that stopped being traversable,
blocked edges retried a few at a time every few decisions).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from opal_explore.belief import Belief, Decision, ReplanTriggers
from opal_explore.config import EdenConfig
from opal_explore.frontiers.finder import Frontier
from opal_explore.geometry import wrap_angle
from opal_explore.grid import HALF_NEIGHBOURS, GridSpec, block_view
from opal_explore.planning.search import segment_free
from opal_explore.planning.tsp import solve_open_tour
from opal_explore.strategies.base import CountingStrategy, near_end_flight
from opal_explore.strategies.common import (
    begin_decision,
    finish,
    flat_of,
    last_direction,
    nearest_anywhere,
    viewpoint_target,
    yaw_time_s,
)

_NO_PATH_FACTOR = 10.0  # an unreached pair of EDEN's route costs this times the largest reached one ...
_NO_PATH_M = 1e3  # ... plus this (the route's seconds): after every reached pair, never chosen while one is left (not tuning)
_RECORD_ROUTE_NODES = 8  # the decision record lists the route's first nodes (log size)


class TopoGraph:
    """The sparse topological graph of the explored free space (incremental)."""

    def __init__(self, grid: GridSpec, ec: EdenConfig):
        self.grid = grid
        spacing_m = ec.node_spacing_m
        self.retry_every, self.retry_pairs = int(ec.blocked_retry_every), int(ec.blocked_retry_pairs)
        self.attach_tries, self.attach_reach_cells = int(ec.attach_tries), float(ec.attach_reach_cells)
        self.c = max(1, int(round(spacing_m / grid.resolution)))  # cell side in voxels
        self.node_cell: dict[tuple[int, int, int], int] = {}
        self.pos: dict[int, np.ndarray] = {}
        self.flat: dict[int, int] = {}
        self.edges: dict[int, dict[int, float]] = {}
        self.blocked_pairs: set[tuple[int, int]] = set()
        self._next_id = 0
        self._updates = 0
        self.searches = 0
        self.edge_max_m = ec.edge_max_diagonals * math.sqrt(3.0) * spacing_m  # longest path an edge may stand for

    def update(self, omap, planner) -> None:
        self._updates += 1
        # drop nodes that are no longer traversable
        if self.flat:
            ids = np.array(list(self.flat), dtype=np.int64)
            ok = omap.traversable_flat(np.array([self.flat[i] for i in ids], dtype=np.int64))
            for i in ids[~ok]:
                self._remove(int(i))
        mask = omap.traversable_mask()
        c = self.c
        blocks = block_view(mask, c, fill=False, dtype=bool)
        anyc = blocks.any(axis=(1, 3, 5))
        new: list[int] = []
        for cell in map(tuple, np.argwhere(anyc)):
            if cell in self.node_cell:
                continue
            local = np.argwhere(blocks[cell[0], :, cell[1], :, cell[2], :])
            centre = (np.minimum(np.array(cell) * c + c / 2.0, np.array(mask.shape)) - np.array(cell) * c) - 0.5
            best = local[int(np.argmin(np.sum((local - centre) ** 2, axis=1)))] + np.array(cell) * c
            nid = self._next_id
            self._next_id += 1
            self.node_cell[cell] = nid
            self.pos[nid] = self.grid.center_of(best[None, :])[0]
            self.flat[nid] = int(self.grid.flat(best[None, :])[0])
            self.edges[nid] = {}
            new.append(nid)
        cell_of = {v: k for k, v in self.node_cell.items()}
        todo: dict[int, set[int]] = {}
        for nid in new:
            cc = cell_of[nid]
            for d in HALF_NEIGHBOURS:
                for sgn in (1, -1):
                    other = self.node_cell.get((cc[0] + sgn * d[0], cc[1] + sgn * d[1], cc[2] + sgn * d[2]))
                    if other is not None:
                        todo.setdefault(nid, set()).add(other)
        if self._updates % self.retry_every == 0:  # blocked pairs may have opened up (a few nodes a time)
            for a, b in sorted(self.blocked_pairs)[: self.retry_pairs]:
                todo.setdefault(a, set()).add(b)
        for a, others in todo.items():
            self._connect(omap, planner, a, sorted(o for o in others if o in self.pos and o not in self.edges[a]))

    def _connect(self, omap, planner, a: int, others: list[int]) -> None:
        """Edges from node ``a`` to ``others`` where a grid path no longer than ``edge_max_m``
        exists (one bounded search), with the path length as weight."""
        if not others:
            return
        flats = np.array([self.flat[o] for o in others], dtype=np.int64)
        field = planner.distance_field(omap, self.pos[a], max_length_m=self.edge_max_m, targets=flats,
                                       escape_radius_m=0.0)
        self.searches += 1
        for o, length in zip(others, field.lengths(flats), strict=True):
            pair = (min(a, o), max(a, o))
            if math.isfinite(length):
                self.edges[a][o] = float(length)
                self.edges[o][a] = float(length)
                self.blocked_pairs.discard(pair)
            else:
                self.blocked_pairs.add(pair)

    def _remove(self, nid: int) -> None:
        for o in self.edges.pop(nid, {}):
            self.edges[o].pop(nid, None)
        self.pos.pop(nid, None)
        self.flat.pop(nid, None)
        self.node_cell = {k: v for k, v in self.node_cell.items() if v != nid}
        self.blocked_pairs = {p for p in self.blocked_pairs if nid not in p}

    def matrix(self) -> tuple[list[int], csr_matrix]:
        ids = sorted(self.pos)
        index = {n: i for i, n in enumerate(ids)}
        rows, cols, vals = [], [], []
        for a, nb in self.edges.items():
            for b, w in nb.items():
                rows.append(index[a])
                cols.append(index[b])
                vals.append(w)
        n = len(ids)
        return ids, csr_matrix((vals, (rows, cols)), shape=(n, n))

    def attach(self, omap, p: np.ndarray, ids: list[int], positions: np.ndarray) -> int | None:
        """Index (into ``ids``) of the nearest of the ``eden.attach_tries`` nearest nodes within
        ``eden.attach_reach_cells`` node cells that ``p`` sees (else the nearest of them); None
        when no node is near."""
        if not ids:
            return None
        d = np.linalg.norm(positions - p, axis=1)
        reach = self.attach_reach_cells * self.c * self.grid.resolution
        near = [int(i) for i in np.argsort(d)[:self.attach_tries] if d[i] <= reach]
        for i in near:
            if segment_free(omap, p, positions[i]):
                return i
        return near[0] if near else None  # routing is approximate: the local layer searches exactly


def route_regions(drone_to: np.ndarray, between: np.ndarray, cfg_tsp) -> list[int]:
    """Visiting order of the regions (indices) from the drone: the fast approximate open ATSP on
    graph distances ``drone_to`` (R,) and ``between`` (R, R); unreachable regions (inf) last."""
    r = len(drone_to)
    ok = [i for i in range(r) if math.isfinite(drone_to[i])]
    if not ok:
        return []
    cost = np.zeros((len(ok) + 1, len(ok) + 1))
    cost[0, 1:] = drone_to[ok]
    sub = between[np.ix_(ok, ok)]
    big = float(np.nanmax(np.where(np.isfinite(sub), sub, 0))) * _NO_PATH_FACTOR + _NO_PATH_M
    cost[1:, 1:] = np.where(np.isfinite(sub), sub, big)
    tour = solve_open_tour(cost, cfg_tsp, use_lkh=False)
    return [ok[a - 1] for a in tour.order]


def local_scores(lengths: np.ndarray, offsets: np.ndarray, yaw_times: np.ndarray, prev_dir: np.ndarray | None,
                 v_max: float, a_max: float, lambda_e: float, lambda_a: float, acc_gain: float,
                 yaw_gain: float) -> np.ndarray:
    """EDEN's local score ``exp(-lambda_e * t)`` per viewpoint (0 where unreachable), as in
    ``MultiDtgPlus::GetGainExp1``: ``t = max(L / v1, yaw_gain * t_yaw) + a_cost``. Hovering
    (``prev_dir`` None): ``a_cost = 0``, ``v1 = v_max``. Moving: the turn from the velocity to the
    viewpoint's direction is an arc of angle ``theta = 2 acos(d . v)`` through the viewpoint,
    radius ``r = |offset| / sin(theta / 2)`` (``offset``: from the drone to the grid path's point
    ``eden.lookahead_m`` along, EDEN's ``path_temp[4]``), turned at ``omega = sqrt(a_max lambda_a / r)``:
    ``a_cost = acc_gain * theta / omega`` and ``v1 = min(r omega, v_max)``. There is no
    information-gain factor: EDEN's viewpoints all have enough gain, the score is time alone."""
    n = np.linalg.norm(offsets, axis=1)
    a_cost = np.zeros(len(lengths))
    v1 = np.full(len(lengths), float(v_max))
    if prev_dir is not None:
        d = offsets / np.maximum(n, 1e-9)[:, None]
        cos = np.clip(d @ np.asarray(prev_dir, dtype=float), -1.0, 1.0)
        theta = 2.0 * np.arccos(cos)
        turn = (theta > 1e-6) & (n > 1e-9)
        half = np.sin(theta[turn] * 0.5)
        r = n[turn] / np.maximum(half, 1e-12)
        omega = np.sqrt(a_max * lambda_a / r)
        a_cost[turn] = acc_gain * theta[turn] / omega
        v1[turn] = np.minimum(r * omega, v_max)
    t = np.maximum(lengths / v1, yaw_gain * yaw_times) + a_cost
    out = np.exp(-lambda_e * t)
    return np.where(np.isfinite(lengths), out, 0.0)


def _vp_key(fid: int, pos) -> tuple[int, tuple[float, float, float]]:
    p = np.asarray(pos, dtype=float)
    return int(fid), (round(float(p[0]), 3), round(float(p[1]), 3), round(float(p[2]), 3))


def lookahead_points(field, flats: np.ndarray, pts: np.ndarray, lengths: np.ndarray, lookahead_m: float) -> np.ndarray:
    """Per candidate, the point its grid path from the drone reaches ``lookahead_m`` along it (EDEN's
    ``path_temp[4]``: the fifth node of the low-resolution path, nodes of 0.6 m), the candidate
    itself when the path is shorter or unknown."""
    out = np.array(pts, dtype=float, copy=True).reshape(-1, 3)
    for n in range(len(out)):
        if not (math.isfinite(lengths[n]) and lengths[n] > lookahead_m):
            continue
        idx = field.path_indices(int(flats[n]))
        if idx is None:
            continue
        along = field.lengths(idx)
        k = min(int(np.searchsorted(along, lookahead_m)), len(idx) - 1)  # lengths grow along the path
        out[n] = field.grid.center_of(field.grid.unflat(idx[k:k + 1]))[0]
    return out


def moving_direction(belief: Belief) -> np.ndarray | None:
    """Unit direction of ``Belief.velocity`` when the drone moves (EDEN's ``vs``: below
    ``eden.hover_speed_mps``, 0.01 m/s, it hovers); at rest the last flight direction stands in,
    as the mission brakes before it decides (see :func:`last_direction`)."""
    v = belief.velocity
    if v is not None:
        n = float(np.linalg.norm(v))
        if n >= belief.cfg.eden.hover_speed_mps:
            return np.asarray(v, dtype=float) / n
    return last_direction(belief)


class EdenStrategy(CountingStrategy):
    name = "eden"

    def __init__(self) -> None:
        super().__init__()
        self.graph: TopoGraph | None = None
        self._last: tuple[int, np.ndarray, float] | None = None  # last target: frontier id, position, yaw
        self._reached: set[tuple[int, tuple[float, float, float]]] = set()  # viewpoints dropped as reached

    def triggers(self, cfg) -> ReplanTriggers:
        """EDEN's FSM (eden_fsm.cpp, eden.cpp): re-plan ``Exp/replan_duration`` after the
        trajectory starts or 0.15 s before it ends, whichever is first, and when the target
        viewpoint is seen (``ViewPointsCheck``: here its frontier covered, the default
        ``frontier.covered_fraction``); a plan starts ``Exp/reach_out_t`` after the decision."""
        ec = cfg.eden
        return ReplanTriggers(in_flight=True, period_s=ec.replan_period_s, near_end_s=ec.near_end_s,
                              lag_s=ec.replan_lag_s, **near_end_flight(cfg, ec.near_end_before_braking))

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        ec, vcfg = cfg.eden, cfg.vehicle
        grid = belief.omap.grid
        omap = belief.omap
        rec, fronts = begin_decision(self, belief)
        self._check_reached(belief)
        if not fronts:
            return finish(rec)
        if self.graph is None:
            self.graph = TopoGraph(grid, ec)
        g = self.graph
        g.update(omap, belief.planner)
        ids, mat = g.matrix()
        positions = np.array([g.pos[i] for i in ids], dtype=float).reshape(-1, 3)
        here = belief.pose.xyz
        src = g.attach(omap, here, ids, positions)
        rec["graph_nodes"] = len(ids)
        # regions: frontier-grid cells holding frontiers, attached to the graph
        regions: dict[tuple[int, ...], list[Frontier]] = {}
        for f in fronts:
            key = tuple(int(v) for v in np.floor((f.average - grid.origin_array) / ec.region_size_m))
            regions.setdefault(key, []).append(f)
        keys = sorted(regions)
        order: list[int] = []
        if src is not None:
            att, extra = [], []
            for k in keys:
                best = None
                for f in regions[k]:
                    a = g.attach(omap, np.asarray(f.viewpoints[0].pos, float), ids, positions)
                    if a is not None:
                        best = (a, float(np.linalg.norm(positions[a] - f.viewpoints[0].pos)))
                        break
                att.append(best)
                extra.append(0.0 if best is None else best[1])
            nodes = sorted({a[0] for a in att if a is not None} | {src})
            dist = dijkstra(mat, directed=False, indices=nodes)
            row = {n: i for i, n in enumerate(nodes)}
            r = len(keys)
            drone_to = np.full(r, np.inf)
            between = np.full((r, r), np.inf)
            for i, a in enumerate(att):
                if a is None:
                    continue
                drone_to[i] = (dist[row[src], a[0]] + extra[i] + float(np.linalg.norm(positions[src] - here)))
                for j, b in enumerate(att):
                    if b is not None and i != j:
                        between[i, j] = dist[row[a[0]], b[0]] + extra[i] + extra[j]
            order = route_regions(drone_to / vcfg.v_max_mps, between / vcfg.v_max_mps, cfg.tsp)
            rec["route"] = [list(keys[i]) for i in order[:_RECORD_ROUTE_NODES]]
            rec["route_m"] = None if not order else round(float(drone_to[order[0]]), 3)
        if not order:
            self.counters["unrouted"] += 1
            return nearest_anywhere(belief, rec)
        return self._local(belief, [regions[keys[i]] for i in order], float(drone_to[order[0]]), rec)

    def _check_reached(self, belief: Belief) -> None:
        """EDEN's ``ViewPointsCheck``: the last target is reached when the drone is within
        ``eden.reach_m`` of it with its yaw within ``eden.reach_yaw_rad``; a reached viewpoint is
        removed (``RemoveVp``): never a candidate again."""
        if self._last is None:
            return
        fid, pos, yaw = self._last
        ec = belief.cfg.eden
        dyaw = abs(wrap_angle(yaw - belief.pose.yaw))
        if float(np.linalg.norm(pos - np.asarray(belief.pose.xyz, dtype=float))) < ec.reach_m and dyaw < ec.reach_yaw_rad:
            self._reached.add(_vp_key(fid, pos))
            self.counters["reached_removed"] += 1
            self._last = None

    def _local(self, belief: Belief, routed: list[list[Frontier]], route_m: float, rec: dict) -> Decision:
        """EDEN's ``FindFastExpTarget``: the candidates are the viewpoints of the first region of
        the route and of every region whose nearest viewpoint is within ``h_near_share * h_thresh_m`` of
        path; the highest score wins. When none is reachable, the next region of the route."""
        cfg = belief.cfg
        ec, vcfg = cfg.eden, cfg.vehicle
        grid = belief.omap.grid
        here = np.asarray(belief.pose.xyz, dtype=float)
        prev = moving_direction(belief)
        ring = cfg.frontier.viewpoint_ring_max_m
        near_m = ec.h_near_share * ec.h_thresh_m
        # regions that may lie within near_m of path (straight line is a lower bound)
        near = [k for k, reg in enumerate(routed)
                if min(float(np.linalg.norm(np.asarray(vp.pos) - here)) for f in reg for vp in f.viewpoints) <= near_m]
        for start in range(len(routed)):
            regs = [start] + [k for k in near if k != start]
            cand = [(k, f, i) for k in regs for f in routed[k] for i in range(len(f.viewpoints))
                    if _vp_key(f.id, f.viewpoints[i].pos) not in self._reached]
            if not cand:
                continue
            pts = np.array([f.viewpoints[i].pos for _, f, i in cand], dtype=float)
            flats = np.array([flat_of(grid, p) for p in pts], dtype=np.int64)
            bound = max(ec.local_search_factor * (route_m + ring) + ec.local_search_slack_m, near_m) if start == 0 else None
            field = belief.planner.distance_field(belief.omap, here, max_length_m=bound, targets=flats)
            lengths = field.lengths(flats)
            region = np.array([k for k, _, _ in cand])
            best_of = {k: float(np.min(lengths[region == k], initial=np.inf)) for k in regs}
            ok = np.array([k == start or best_of[k] <= near_m for k in region])
            lengths = np.where(ok, lengths, np.inf)
            if not np.isfinite(lengths).any():
                continue
            yt = np.array([yaw_time_s(belief.pose.yaw, f.viewpoints[i].yaw, vcfg.yaw_rate_max_dps)
                           for _, f, i in cand])
            aim = lookahead_points(field, flats, pts, lengths, ec.lookahead_m)
            score = local_scores(lengths, aim - here, yt, prev, vcfg.v_max_mps, vcfg.a_max_mps2,
                                 ec.lambda_e, ec.lambda_a, ec.acc_gain, ec.yaw_gain)
            score = score * np.where(lengths < ec.short_path_m, ec.short_path_factor, 1.0)  # EDEN's amp
            j = int(np.argmax(score))
            _, f, i = cand[j]
            rec.update({"local_candidates": int(np.isfinite(lengths).sum()), "local_regions": len(regs),
                        "score": round(float(score[j]), 4), "chosen_id": int(f.id), "viewpoint_index": int(i),
                        "route_skip": start})
            self._last = (int(f.id), np.asarray(f.viewpoints[i].pos, dtype=float).copy(), float(f.viewpoints[i].yaw))
            return Decision(action="go", target=viewpoint_target(f, i, field, grid), record=rec)
        self.counters["local_empty"] += 1
        return nearest_anywhere(belief, rec)

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        if self.graph is not None:
            out["graph_nodes"] = len(self.graph.pos)
            out["graph_edges"] = sum(len(v) for v in self.graph.edges.values()) // 2
            out["graph_searches"] = self.graph.searches
        return out
