"""``oracle``: the one strategy that reads the ground truth — the yardstick for distance.

Before the flight (:meth:`GroundTruthOracle.read_ground_truth`, called by ``sim.run.explore``):

1. Viewpoints: the observable set's sampled poses (``world/observable.py``), each seeing its
   panorama (every yaw, the camera's range and vertical field of view).
2. Set cover, greedy and lazy: the start's panorama first (the drone pans there), then, while
   less than ``oracle.cover_fraction`` of the observable set is seen, the pose whose panorama
   adds most (a pose's gain only shrinks, so the observable set's cached gains are upper
   bounds and only the best candidate is re-rendered, with rays every ``oracle.ray_step_deg``);
   stop early when the best adds fewer than ``oracle.min_gain_voxels``.
3. Tour: path lengths on the ground-truth free space with the planner's clearance: shortest
   paths over the graph of the sampled poses (neighbouring cubes joined where the straight
   segment is traversable on ``world.observable.truth_map``; scipy's Dijkstra), and a grid
   Dijkstra of ``planning/search.py`` for a viewpoint that graph does not join; then an open
   tour from the start by LKH (``planning/tsp.py``), a nearest-neighbour tour when LKH fails
   or times out.

In flight it goes through the normal mission loop: a ``go`` to the next viewpoint, a ``pan``
there. The mission plans on the robot's belief, so each leg goes to the farthest point of the
ground-truth path that the belief map already reaches, facing along the path; the drone then
sees further and the next decision goes on. The set cover does not know what the camera sees
on the way, so before each leg the next viewpoint's panorama is rendered against what the map
already knows: one that would add fewer than ``oracle.min_gain_voxels`` is skipped
(``seen_on_the_way`` in metrics.json). A leg that makes no progress gets a look-around pan;
still none, the viewpoint is skipped (``skipped_viewpoints``). When the tour is done and the
map knows less than ``oracle.finish_fraction`` of the observable set (the oracle can tell), the
pose that adds most to the map is appended (``extra_viewpoints``), until it does or no pose
adds ``oracle.min_gain_voxels``: the planned cover stops at ``oracle.cover_fraction``,
because the frames taken on the way see much of what the last, costliest viewpoints add.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.strategies.base import Belief, Decision, Strategy, Target

ARRIVE_TOL_M = 0.05
# thresholded lazy greedy: a re-rendered candidate is taken when its gain is at least this share
# of the best upper bound left (the classic lazy greedy takes 1.0: ~7x more renders on a
# 40 x 40 m building for a cover a few viewpoints smaller)
ACCEPT_SHARE = 0.8


def greedy_cover(obs, pano, start: np.ndarray, cover_fraction: float, min_gain: int
                 ) -> tuple[list[int], float, int]:
    """Indices into ``obs.positions`` chosen (in order of choice), the share of the observable
    set that they and the start's panorama see, and the number of panorama renders."""
    mask = obs.mask.ravel()
    total = int(mask.sum())
    covered = (~mask).astype(np.uint8)  # voxels outside the observable set count as covered
    seen = int(pano.render(start[None, :], seen=covered, covered=covered)[0])
    goal = cover_fraction * total
    heap = [(-int(g), i) for i, g in enumerate(obs.gains)]
    heapq.heapify(heap)
    chosen: list[int] = []
    renders = 1
    while heap and seen < goal:
        _, i = heapq.heappop(heap)
        g = int(pano.render(obs.positions[i][None, :], covered=covered)[0])
        renders += 1
        if heap and g < ACCEPT_SHARE * -heap[0][0]:
            heapq.heappush(heap, (-g, i))
            continue
        if g < min_gain:
            break
        pano.render(obs.positions[i][None, :], seen=covered, covered=covered)
        renders += 1
        seen += g
        chosen.append(i)
    return chosen, seen / max(1, total), renders


def pose_graph(truth, positions: np.ndarray, spacing_m: float):
    """Sparse graph over the sampled poses: poses of neighbouring cubes (26-neighbourhood) are
    joined, with their Euclidean distance, where the segment between them is traversable."""
    from scipy.sparse import coo_matrix

    from opal_explore.planning.search import segment_free

    b = spacing_m
    cube = np.floor((positions - truth.grid.origin_array) / b).astype(np.int64)
    index = {tuple(c): i for i, c in enumerate(cube)}
    rows, cols, lens = [], [], []
    offsets = [(di, dj, dk) for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1)
               if (di, dj, dk) > (0, 0, 0)]
    for i, c in enumerate(cube):
        for o in offsets:
            j = index.get((c[0] + o[0], c[1] + o[1], c[2] + o[2]))
            if j is None:
                continue
            if segment_free(truth, positions[i], positions[j], escape_radius_m=0.0):
                rows.append(i)
                cols.append(j)
                lens.append(float(np.linalg.norm(positions[i] - positions[j])))
    n = len(positions)
    g = coo_matrix((lens, (rows, cols)), shape=(n, n)).tocsr()
    return g + g.T


def viewpoint_distances(truth, planner, positions: np.ndarray, chosen: list[int], start: np.ndarray,
                        spacing_m: float, escape_radius_m: float) -> tuple[np.ndarray, int]:
    """Symmetric path lengths (m) between the start (node 0) and the chosen poses, and how many
    grid Dijkstras it took (the start's, and one per pose the pose graph leaves unjoined)."""
    from scipy.sparse.csgraph import dijkstra

    grid = truth.grid
    pts = np.vstack([start[None, :], positions[chosen]]) if chosen else start[None, :]
    n = len(pts)
    dist = np.full((n, n), np.inf)
    np.fill_diagonal(dist, 0.0)
    n_grid = 0
    if chosen:
        graph = pose_graph(truth, positions, spacing_m)
        d = dijkstra(graph, directed=False, indices=np.asarray(chosen))
        dist[1:, 1:] = d[:, chosen]
    flats = grid.flat(grid.index_of(pts))
    for a in range(n):  # the start, and poses the graph does not join to the others
        if a > 0 and np.isfinite(dist[a, 1:]).sum() >= 0.5 * (n - 1):
            continue
        field = planner.distance_field(truth, pts[a], targets=flats, escape_radius_m=escape_radius_m)
        dist[a] = np.minimum(dist[a], field.lengths(flats))
        n_grid += 1
    dist = np.minimum(dist, dist.T)
    return dist, n_grid


class GroundTruthOracle(Strategy):
    """Reads the Scene (ground truth), by name and by design; every other strategy reads only
    the Belief. Settings: ``cfg.oracle`` (given with the scene)."""

    name = "oracle"
    reads_ground_truth = True

    def __init__(self) -> None:
        self.tour: np.ndarray | None = None  # (N, 3) viewpoints in visiting order, start first
        self._i = 0
        self._looked = False
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (pose, goal) of the last leg
        self._truth = None
        self._planner = None
        self.info: dict[str, Any] = {}
        self.counters = {"extra_viewpoints": 0, "seen_on_the_way": 0, "skipped_viewpoints": 0, "partial_legs": 0, "look_pans": 0, "viewpoint_pans": 0}

    # -- before the flight --------------------------------------------------------------------

    def read_ground_truth(self, scene, cfg, start_xyz, say=None) -> None:
        """Choose the viewpoints and the tour (see the module docstring); ``say`` hears a line
        before and after (planning takes seconds to minutes, before the mission's clock)."""
        from opal_explore.planning.search import GridPlanner
        from opal_explore.planning.tsp import solve_open_tour
        from opal_explore.world.observable import Panoramas, compute_observable, truth_map

        t0 = time.perf_counter()
        start = np.asarray(start_xyz, dtype=np.float64).reshape(3)
        obs = compute_observable(scene, cfg, start, say=say)
        t_obs = time.perf_counter() - t0
        if len(obs.positions) == 0:
            raise OpalInputError(f"scene {scene.name}: the oracle finds no viewpoint (no reachable pose)")
        if say is not None:
            say(f"oracle: choosing viewpoints and a tour on the ground truth of {scene.name}")
        oc = cfg.oracle
        pano = Panoramas(scene, replace(cfg, observable=replace(cfg.observable, ray_step_deg=oc.ray_step_deg)))
        t1 = time.perf_counter()
        chosen, planned, renders = greedy_cover(obs, pano, start, oc.cover_fraction, oc.min_gain_voxels)
        t_cover = time.perf_counter() - t1
        points = np.vstack([start[None, :], obs.positions[chosen]]) if chosen else start[None, :]
        truth = truth_map(scene, cfg)
        planner = GridPlanner(scene.grid)
        t2 = time.perf_counter()
        dist, n_grid = viewpoint_distances(truth, planner, obs.positions, chosen, start,
                                           cfg.observable.pose_spacing_m, cfg.planner.escape_radius_m)
        t_paths = time.perf_counter() - t2
        t3 = time.perf_counter()
        tsp_cfg = replace(cfg.tsp, lkh_runs=oc.lkh_runs, lkh_max_nodes=max(cfg.tsp.lkh_max_nodes, len(dist)))
        tour = solve_open_tour(dist, tsp_cfg, timeout_s=oc.tsp_timeout_s)
        order = [0, *tour.order]
        solver = tour.solver if tour.fallback is None else f"greedy ({tour.fallback})"
        t_tour = time.perf_counter() - t3
        self.tour = points[order]
        self._truth, self._planner = truth, planner
        self._escape_m = cfg.planner.escape_radius_m
        self._min_progress_m = oc.min_progress_m
        self._min_gain = oc.min_gain_voxels
        self._pano = pano
        self._unobservable = ~obs.mask.ravel()
        self._obs_mask = obs.mask.ravel()
        self._obs_total = max(1, int(obs.count))
        self._positions = obs.positions
        self._finish = oc.finish_fraction
        self._extra_heap = [(-int(g), i) for i, g in enumerate(obs.gains)]
        heapq.heapify(self._extra_heap)
        self.info = {"viewpoints": len(chosen), "planned_cover_pct": round(100.0 * planned, 3),
                     "tour_solver": solver, "planned_tour_m": round(tour.cost, 3),
                     "renders": renders, "observable_s": round(t_obs, 3), "cover_s": round(t_cover, 3),
                     "paths_s": round(t_paths, 3), "grid_dijkstras": n_grid, "tour_s": round(t_tour, 3),
                     "plan_s": round(time.perf_counter() - t0, 3)}
        if say is not None:
            say(f"oracle: {len(chosen)} viewpoints, planned cover {100.0 * planned:.1f} %, tour "
                f"{tour.cost:.1f} m ({solver}), planned in {self.info['plan_s']:.1f} s")

    # -- in flight ----------------------------------------------------------------------------

    def decide(self, belief: Belief) -> Decision:
        if self.tour is None:
            raise OpalInputError("the oracle needs the ground truth: run it through sim.run.explore")
        here = belief.pose.xyz
        known = None
        while self._i < len(self.tour) or self._extend(belief):
            vp = self.tour[self._i]
            if self._i > 0 and not self._looked:
                if known is None:
                    known = ((belief.omap.state != 0) | self._unobservable).astype(np.uint8)
                if self._pano.render(vp[None, :], covered=known)[0] < self._min_gain:
                    self.counters["seen_on_the_way"] += 1
                    self._i += 1
                    continue
            if np.linalg.norm(here - vp) <= ARRIVE_TOL_M:
                self._i += 1
                self._looked = False
                self.counters["viewpoint_pans"] += 1
                return Decision(action="pan")
            leg = self._leg(belief, vp)
            if leg is not None:
                self._looked = False
                return leg
            if not self._looked:
                self._looked = True
                self.counters["look_pans"] += 1
                return Decision(action="pan")
            self.counters["skipped_viewpoints"] += 1
            self._i += 1
            self._looked = False
        return Decision(action="finish", reason="tour_done",
                        record={"method": self.name, "action": "finish", "reason": "tour_done"})

    def _extend(self, belief: Belief) -> bool:
        """Append the pose that adds most to the map while it knows less than the finish share
        (thresholded lazy greedy over upper bounds that stay valid: the map only grows)."""
        known = (belief.omap.state != 0)
        if (known & self._obs_mask).sum() >= self._finish * self._obs_total:
            return False
        covered = (known | self._unobservable).astype(np.uint8)
        heap = self._extra_heap
        while heap:
            _, i = heapq.heappop(heap)
            g = int(self._pano.render(self._positions[i][None, :], covered=covered)[0])
            if heap and g < ACCEPT_SHARE * -heap[0][0]:
                heapq.heappush(heap, (-g, i))
                continue
            if g < self._min_gain:
                return False
            assert self.tour is not None
            self.tour = np.vstack([self.tour, self._positions[i][None, :]])
            self.counters["extra_viewpoints"] += 1
            return True
        return False

    def _leg(self, belief: Belief, vp: np.ndarray) -> Decision | None:
        """Go to the farthest point of the ground-truth path to ``vp`` that the belief already
        reaches (planned on the belief map, like every method's flight)."""
        assert self._planner is not None
        here = belief.pose.xyz
        path = self._planner.search(self._truth, here, vp, escape_radius_m=self._escape_m)
        if path is None or len(path) == 0:
            return None
        path = np.vstack([path, vp[None, :]])
        grid = belief.omap.grid
        flats = grid.flat(grid.index_of(path))
        field = belief.planner.distance_field(belief.omap, here, targets=flats,
                                              escape_radius_m=self._escape_m)
        reached = np.flatnonzero(field.reached(flats))
        if len(reached) == 0:
            return None
        j = int(reached[-1])
        full = j == len(path) - 1
        goal = path[j]
        leg_m = float(field.length(int(flats[j])))
        if not full and leg_m < self._min_progress_m:
            return None
        if (self._last is not None and np.linalg.norm(self._last[0] - here) < 1e-6
                and np.linalg.norm(self._last[1] - goal) < 1e-6):
            return None  # the same leg from the same pose again: the mission could not fly it
        self._last = (here.copy(), goal.copy())
        if full:
            yaw = belief.pose.yaw
        else:
            ahead = path[min(j + 3, len(path) - 1)] - goal
            yaw = math.atan2(ahead[1], ahead[0]) if np.hypot(ahead[0], ahead[1]) > 1e-9 else belief.pose.yaw
            self.counters["partial_legs"] += 1
        target = Target(kind="look", position=goal.copy(), yaw=float(yaw), path=field.path(int(flats[j])))
        rec = {"method": self.name, "action": "go", "viewpoint": int(self._i), "full_leg": bool(full),
               "target": [round(float(v), 4) for v in goal], "leg_m": round(leg_m, 4)}
        return Decision(action="go", target=target, record=rec)

    def summary(self) -> dict[str, Any]:
        return {**self.info, **self.counters}
