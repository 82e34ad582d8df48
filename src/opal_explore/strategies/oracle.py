"""``oracle``: the one strategy that reads the ground truth — the yardstick for distance.

Before the flight (:meth:`GroundTruthOracle.read_ground_truth`, called by ``sim.run.explore``):

1. Viewpoints: the observable set's sampled poses (``world/observable.py``), each seeing its
   panorama (every yaw, the camera's range and vertical field of view).
2. Set cover, greedy and lazy: the start's panorama first (the drone pans there), then, while
   less than ``oracle.cover_fraction`` of the observable set is seen, the pose whose panorama
   adds most (a pose's gain only shrinks, so the cached gains are upper bounds and only the
   best candidate is re-rendered); stop early when the best adds fewer than
   ``oracle.min_gain_voxels``.
3. Tour: path lengths on the ground-truth free space with the planner's clearance (Dijkstra
   of ``planning/search.py`` on ``world.observable.truth_map``), an open tour from the start
   by LKH (``planning/tsp.py``), a nearest-neighbour tour when LKH fails or times out.

In flight it goes through the normal mission loop: a ``go`` to the next viewpoint, a ``pan``
there. The mission plans on the robot's belief, so each leg follows the ground-truth path as
far as the belief already knows it to be traversable, facing along the path; the drone then
sees further and the next decision goes on. A leg that makes no progress gets a look-around
pan; still none, the viewpoint is skipped (counted in metrics.json).
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.strategies.base import Belief, Decision, Strategy, Target

ARRIVE_TOL_M = 0.05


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
        if heap and g < -heap[0][0]:
            heapq.heappush(heap, (-g, i))
            continue
        if g < min_gain:
            break
        pano.render(obs.positions[i][None, :], seen=covered, covered=covered)
        renders += 1
        seen += g
        chosen.append(i)
    return chosen, seen / max(1, total), renders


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
        self.counters = {"skipped_viewpoints": 0, "partial_legs": 0, "look_pans": 0, "viewpoint_pans": 0}

    # -- before the flight --------------------------------------------------------------------

    def read_ground_truth(self, scene, cfg, start_xyz) -> None:
        """Choose the viewpoints and the tour (see the module docstring)."""
        from opal_explore.planning.search import GridPlanner
        from opal_explore.planning.tsp import open_tour, tour_length
        from opal_explore.world.observable import Panoramas, compute_observable, truth_map

        t0 = time.perf_counter()
        start = np.asarray(start_xyz, dtype=np.float64).reshape(3)
        obs = compute_observable(scene, cfg, start)
        t_obs = time.perf_counter() - t0
        if len(obs.positions) == 0:
            raise OpalInputError(f"scene {scene.name}: the oracle finds no viewpoint (no reachable pose)")
        oc = cfg.oracle
        pano = Panoramas(scene, cfg)
        t1 = time.perf_counter()
        chosen, planned, renders = greedy_cover(obs, pano, start, oc.cover_fraction, oc.min_gain_voxels)
        t_cover = time.perf_counter() - t1
        points = np.vstack([start[None, :], obs.positions[chosen]]) if chosen else start[None, :]
        truth = truth_map(scene, cfg)
        planner = GridPlanner(scene.grid)
        grid = scene.grid
        flats = grid.flat(grid.index_of(points))
        t2 = time.perf_counter()
        n = len(points)
        dist = np.zeros((n, n))
        for a in range(n):
            field = planner.distance_field(truth, points[a], targets=flats,
                                           escape_radius_m=cfg.planner.escape_radius_m)
            dist[a] = field.lengths(flats)
        dist = np.minimum(dist, dist.T)  # from the start, the escape zone makes it one-way
        t_paths = time.perf_counter() - t2
        t3 = time.perf_counter()
        order, solver = open_tour(dist, timeout_s=oc.tsp_timeout_s, runs=oc.lkh_runs)
        t_tour = time.perf_counter() - t3
        self.tour = points[order]
        self._truth, self._planner = truth, planner
        self._escape_m = cfg.planner.escape_radius_m
        self._min_progress_m = oc.min_progress_m
        self.info = {"viewpoints": len(chosen), "planned_cover_pct": round(100.0 * planned, 3),
                     "tour_solver": solver, "planned_tour_m": round(tour_length(dist, order), 3),
                     "renders": renders, "observable_s": round(t_obs, 3), "cover_s": round(t_cover, 3),
                     "paths_s": round(t_paths, 3), "tour_s": round(t_tour, 3),
                     "plan_s": round(time.perf_counter() - t0, 3)}

    # -- in flight ----------------------------------------------------------------------------

    def decide(self, belief: Belief) -> Decision:
        if self.tour is None:
            raise OpalInputError("the oracle needs the ground truth: run it through sim.run.explore")
        here = belief.pose.xyz
        while self._i < len(self.tour):
            vp = self.tour[self._i]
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

    def _leg(self, belief: Belief, vp: np.ndarray) -> Decision | None:
        """Go along the ground-truth path to ``vp`` as far as the belief knows it traversable."""
        assert self._planner is not None
        here = belief.pose.xyz
        path = self._planner.search(self._truth, here, vp, escape_radius_m=self._escape_m)
        if path is None or len(path) == 0:
            return None
        path = np.vstack([path, vp[None, :]])
        omap = belief.omap
        grid = omap.grid
        ok = omap.traversable_flat(grid.flat(grid.index_of(path)))
        near = np.linalg.norm(path - here, axis=1) <= self._escape_m
        ok |= near & (omap.state_at(path) == 1)  # the escape zone around the drone (FREE)
        ok[0] = True
        bad = np.flatnonzero(~ok)
        j = len(path) if len(bad) == 0 else int(bad[0])
        prefix = path[:j]
        full = j == len(path)
        seg = np.linalg.norm(np.diff(np.vstack([here[None, :], prefix]), axis=0), axis=1).sum()
        if not full and seg < self._min_progress_m:
            return None
        goal = prefix[-1]
        if (self._last is not None and np.linalg.norm(self._last[0] - here) < 1e-6
                and np.linalg.norm(self._last[1] - goal) < 1e-6):
            return None  # the same leg from the same pose again: the mission could not fly it
        self._last = (here.copy(), goal.copy())
        if full:
            yaw = belief.pose.yaw
        else:
            ahead = path[min(j, len(path) - 1)] - goal
            yaw = math.atan2(ahead[1], ahead[0]) if np.hypot(ahead[0], ahead[1]) > 1e-9 else belief.pose.yaw
            self.counters["partial_legs"] += 1
        target = Target(kind="look", position=goal.copy(), yaw=float(yaw), path=prefix.copy())
        rec = {"method": self.name, "action": "go", "viewpoint": int(self._i), "full_leg": bool(full),
               "target": [round(float(v), 4) for v in goal], "leg_m": round(float(seg), 4)}
        return Decision(action="go", target=target, record=rec)

    def summary(self) -> dict[str, Any]:
        return {**self.info, **self.counters}
