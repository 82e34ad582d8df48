"""``oracle``: the one strategy that reads the ground truth — the yardstick for distance.

Before the flight (:meth:`GroundTruthOracle.read_ground_truth`, called by ``evaluation.run.explore``):

1. Candidates: the observable set's sampled poses (``opal_explore/observable.py``), thinned to the
   best-seeing one per cube of ``oracle.candidate_spacing_m``; each sees its panorama (every
   yaw, the camera's range and vertical field of view), as at a viewpoint's pan.
2. Path lengths on the ground-truth free space with the planner's clearance
   (:class:`PathLengths`): rows over the graph of the sampled poses (neighbouring cubes joined
   where the straight segment is traversable on ``observable.truth_map``; scipy's
   Dijkstra), a grid Dijkstra of ``planning/search.py`` from the start and for a pose that
   graph does not join.
3. Tour-aware set cover (:func:`tour_aware_cover`): from the start's panorama, the candidate
   that adds most voxels per metre of its cheapest insertion into the tour so far (plus
   ``oracle.stop_cost_m`` per stop), lazy over upper bounds (a gain only shrinks), with rays
   every ``oracle.cover_ray_step_deg``, until ``oracle.cover_fraction`` of the observable set
   is seen.
4. Local search on the simulated flight, at most ``oracle.local_search_rounds`` times: an open
   LKH tour (``planning/tsp.py``); what that flight sees (:meth:`_FlightPlan.simulate`: the
   pans, and each leg flown as the mission flies it, :func:`leg_frames`: the shortcut
   ground-truth path through ``planning/trajectory.py``, the yaw turned over the leg from the
   yaw it arrived at the last viewpoint with to the one it arrives here with, the leg slowed
   for the turn, a frame every ``oracle.leg_frame_period_s``); a viewpoint whose clearance ball
   the sights before it have not seen is unreachable on the belief map, so it is left out and
   never chosen again; move viewpoints to poses their tour neighbours reach by a shorter detour
   while the flight still sees the goal (:meth:`_FlightPlan.swap_viewpoints`); drop the
   viewpoints whose pan alone adds least per metre of detour while the flight still sees the
   goal (:func:`drop_redundant`); top up by the tour-aware cover where it falls short. Steps
   3-4 run once more with ``oracle.second_stop_cost_m`` (and, when set apart from both, once
   more with ``oracle.third_stop_cost_m``: the greedy cover's local optima are brittle); the
   shortest tour that saw the goal is kept and solved again with ``oracle.lkh_runs_final`` LKH
   runs.

In flight it goes through the normal mission loop: a ``go`` to the next viewpoint, a ``pan``
there. The mission plans on the robot's belief, so each leg goes to the farthest point of the
ground-truth path that the belief map already reaches, facing along the path (a full leg with
the planned arrival yaw, :func:`arrival_yaw`); the drone then sees further and the next
decision goes on. The simulation is not the flight, so before each
leg the next viewpoint's panorama is rendered against what the map already knows: one that
would add fewer than ``oracle.min_gain_voxels`` is skipped (``seen_on_the_way`` in
metrics.json). A leg that makes no progress gets a look-around pan; still none, the viewpoint
is skipped (``skipped_viewpoints``). When the tour is done and the map knows less than
``oracle.finish_fraction`` of the observable set (the oracle can tell), the rest is planned
again from where the drone is (tour-aware cover of what the map does not know, LKH tour) and
appended (``extra_viewpoints``).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from opal_explore.belief import Belief, Decision, Target
from opal_explore.errors import OpalInputError
from opal_explore.grid import HALF_NEIGHBOURS
from opal_explore.mapping.occupancy import clearance_ball
from opal_explore.strategies.base import Strategy

UNREACHABLE_M = 1e9  # a path length that stands for "no path" (inf) where lengths are added and compared:
#                      not a setting, any length beyond every real one (a building's metres) does


def frustum_dirs(hfov_deg: float, vfov_deg: float, step_deg: float) -> np.ndarray:
    """Unit rays (R, 3) of one level camera frame looking along +x: every ``step_deg`` over
    ``|azimuth| <= hfov/2`` and ``|elevation| <= vfov/2``."""
    el = np.radians(np.linspace(-vfov_deg / 2, vfov_deg / 2, max(2, int(math.ceil(vfov_deg / step_deg)) + 1)))
    az = np.radians(np.linspace(-hfov_deg / 2, hfov_deg / 2, max(2, int(math.ceil(hfov_deg / step_deg)) + 1)))
    ee, aa = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1)
    return np.ascontiguousarray(d.reshape(-1, 3))


def arrival_yaw(path: np.ndarray, fallback: float, points: int) -> float:
    """The yaw a leg ends with: the direction from its point ``points`` before the end
    (``oracle.arrival_points``) to the end, as the flight's full legs arrive
    (:meth:`GroundTruthOracle._leg`) and the simulated ones too; ``fallback`` when that
    direction is vertical."""
    back = path[-1] - path[max(0, len(path) - points)]
    return math.atan2(back[1], back[0]) if np.hypot(back[0], back[1]) > 1e-9 else float(fallback)


def ahead_yaw(path: np.ndarray, j: int, points: int, fallback: float) -> float:
    """The yaw of a leg cut at ``path[j]`` (where the belief map ends): towards the path's point
    ``points`` further on (``oracle.partial_leg_ahead_points``; its end at most), ``fallback``
    when that direction is vertical."""
    ahead = path[min(j + points, len(path) - 1)] - path[j]
    return math.atan2(ahead[1], ahead[0]) if np.hypot(ahead[0], ahead[1]) > 1e-9 else float(fallback)


def leg_frames(waypoints: np.ndarray, yaw_start: float, yaw_end: float, cfg, period_s: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Frame positions (F, 3) and yaws (F,) of a leg flown as the mission flies it: the
    trajectory of ``planning/trajectory.py`` (blended corners, the yaw turned from ``yaw_start``
    to ``yaw_end`` over the translation, slowed for the turn with ``planner.slow_for_yaw``),
    sampled every ``period_s`` after its start."""
    from opal_explore.planning.trajectory import time_parametrize

    if len(waypoints) < 2 or float(np.linalg.norm(waypoints[-1] - waypoints[0])) < 1e-6:
        return np.zeros((0, 3)), np.zeros(0)
    traj = time_parametrize(waypoints, yaw_start, yaw_end, cfg.vehicle, cfg.planner)
    ts = np.arange(period_s, float(traj.t[-1]) + 1e-9, period_s)
    k = np.minimum(np.searchsorted(traj.t, ts), len(traj.t) - 1)
    return traj.pos[k], traj.yaw[k]


class Sight:
    """What the camera sees of the ground truth, as flat indices of observable voxels: a pose's
    panorama (every yaw, as at a viewpoint's pan) and the camera frames along a leg."""

    def __init__(self, scene, cfg, mask_flat: np.ndarray, ray_step_deg: float):
        from opal_explore.observable import panorama_dirs

        self.grid = scene.grid
        self.occ = np.ascontiguousarray(scene.occupied.ravel().astype(np.uint8))
        self.shape = np.asarray(scene.grid.shape, dtype=np.int64)
        self.s_max = cfg.camera.max_range_m / scene.grid.resolution
        self.pano_dirs = panorama_dirs(cfg.camera.vfov_deg, ray_step_deg)
        self.frame_dirs = frustum_dirs(cfg.camera.hfov_deg, cfg.camera.vfov_deg, ray_step_deg)
        self.mask = mask_flat
        self._stamp = np.zeros(scene.grid.size, dtype=np.int32)
        self._out = np.empty(scene.grid.size, dtype=np.int64)
        self._tag = 0

    def _walk(self, pts: np.ndarray, yaws: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        from opal_explore.observable import sight_walk

        if len(pts) == 0:
            return np.zeros(0, dtype=np.int64)
        self._tag += 1
        if self._tag >= 2**31 - 1:
            self._stamp[:] = 0
            self._tag = 1
        g = np.ascontiguousarray((np.atleast_2d(pts) - self.grid.origin_array) / self.grid.resolution)
        n = sight_walk(self.occ, self.shape, g, np.ascontiguousarray(yaws, dtype=np.float64), dirs,
                       self.s_max, self._stamp, self._tag, self._out)
        idx = self._out[:n]
        return idx[self.mask[idx]].copy()

    def panorama(self, p: np.ndarray) -> np.ndarray:
        return self._walk(np.asarray(p, dtype=np.float64).reshape(1, 3), np.zeros(1), self.pano_dirs)

    def frames(self, pts: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """What the camera frames at ``pts`` (F, 3) facing ``yaws`` (F,) see."""
        return self._walk(pts, yaws, self.frame_dirs)


def pose_graph(truth, positions: np.ndarray, spacing_m: float):
    """Sparse graph over the sampled poses: poses of neighbouring cubes (26-neighbourhood) are
    joined, with their Euclidean distance, where the segment between them is traversable."""
    from scipy.sparse import coo_matrix

    from opal_explore.planning.sight import segment_free

    b = spacing_m
    cube = np.floor((positions - truth.grid.origin_array) / b).astype(np.int64)
    index = {tuple(c): i for i, c in enumerate(cube)}
    rows, cols, lens = [], [], []
    for i, c in enumerate(cube):
        for o in HALF_NEIGHBOURS:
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


class PathLengths:
    """Path lengths (m) on the ground truth between a start and the sampled poses: rows over
    the pose graph (scipy's Dijkstra), a grid Dijkstra (``planning/search.py``) for the start
    and for a pose the graph leaves unjoined to most others; rows are cached."""

    def __init__(self, truth, planner, positions: np.ndarray, start: np.ndarray, spacing_m: float,
                 escape_radius_m: float, joined_share: float):
        self.truth, self.planner, self.positions = truth, planner, positions
        self.escape_m = escape_radius_m
        self.joined_share = joined_share  # oracle.graph_joined_share
        self.graph = pose_graph(truth, positions, spacing_m)
        grid = truth.grid
        self.flats = grid.flat(grid.index_of(positions))
        self.start = start
        self.n_grid = 0
        self._rows: dict[int, np.ndarray] = {}
        self.start_row = self._grid_row(start)

    def from_here(self, p: np.ndarray) -> PathLengths:
        """The same lengths with another start (the drone's position now); rows shared."""
        other = copy.copy(self)
        other.start = np.asarray(p, dtype=np.float64).reshape(3)
        other.start_row = self._grid_row(other.start)
        return other

    def _grid_row(self, p: np.ndarray) -> np.ndarray:
        field = self.planner.distance_field(self.truth, p, targets=self.flats, escape_radius_m=self.escape_m)
        self.n_grid += 1
        return field.lengths(self.flats)

    def rows(self, idx) -> np.ndarray:
        """(len(idx), P) path lengths from poses ``idx`` (-1: the start) to every pose."""
        from scipy.sparse.csgraph import dijkstra

        new = [int(i) for i in dict.fromkeys(idx) if i >= 0 and int(i) not in self._rows]
        if new:
            d = np.atleast_2d(dijkstra(self.graph, directed=False, indices=np.asarray(new)))
            for i, row in zip(new, d, strict=True):
                if np.isfinite(row).sum() < self.joined_share * len(row):  # the graph does not join it
                    row = np.minimum(row, self._grid_row(self.positions[i]))
                self._rows[i] = row
        return np.stack([self.start_row if i < 0 else self._rows[int(i)] for i in idx])

    def matrix(self, chosen: list[int]) -> np.ndarray:
        """Symmetric (n + 1, n + 1) path lengths between the start (node 0) and ``chosen``."""
        nodes = [-1, *chosen]
        r = self.rows(nodes)
        start_col = self.start_row[chosen]
        d = np.zeros((len(nodes), len(nodes)))
        if chosen:
            d[1:, 1:] = r[1:][:, chosen]
            d[0, 1:] = start_col
            d[1:, 0] = start_col
        return np.minimum(d, d.T)


def insertion_costs(rows: np.ndarray, seq_costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the cheapest extra length of putting it into the open tour whose nodes have the
    path-length rows ``rows`` (k, P) in order (``seq_costs`` (k - 1,): its legs), and where
    (the index of the node it follows)."""
    best = rows[-1].copy()  # appended after the last node
    where = np.full(rows.shape[1], rows.shape[0] - 1)
    if rows.shape[0] > 1:
        ins = rows[:-1] + rows[1:] - seq_costs[:, None]
        k = np.argmin(ins, axis=0)
        v = ins[k, np.arange(ins.shape[1])]
        better = v < best
        best[better], where[better] = v[better], k[better]
    return best, where


def candidate_poses(positions: np.ndarray, gains: np.ndarray, origin: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices of the viewpoint candidates: per cube of ``spacing_m``, the sampled pose whose
    panorama sees most (the neighbours of a chosen viewpoint would add little)."""
    cube = np.floor((positions - origin) / spacing_m).astype(np.int64)
    _, inv = np.unique(cube, axis=0, return_inverse=True)
    order = np.lexsort((-gains, inv.ravel()))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inv.ravel()[order][1:] != inv.ravel()[order][:-1]
    return np.sort(order[first])


def tour_aware_cover(pano, positions: np.ndarray, cand: np.ndarray, gains_ub: np.ndarray, lengths: PathLengths,
                     seq: list[int], covered: np.ndarray, seen: int, goal: float, min_gain: int,
                     stop_cost_m: float, accept_share: float) -> tuple[list[int], int, int]:
    """Grow the open tour ``seq`` (pose indices in visiting order, -1 the start) by the
    candidate pose (``cand``) that adds most voxels per metre it lengthens the tour by
    (cheapest insertion, plus ``stop_cost_m`` per stop), until ``seen`` reaches ``goal`` or no
    candidate adds ``min_gain``. Lazy and thresholded (``accept_share``, ``oracle.cover_accept_share``): ``gains_ub``
    (len(cand),) are upper bounds (a pose's gain only shrinks); ``covered`` (uint8 flat) is
    updated. Returns the new tour, what it sees, and the number of renders."""
    seq = list(seq)
    renders = 0
    rows = np.nan_to_num(lengths.rows(seq), posinf=UNREACHABLE_M)
    legs = rows[np.arange(len(seq) - 1), seq[1:]] if len(seq) > 1 else np.zeros(0)
    rows_c = rows[:, cand]
    ub = gains_ub.astype(np.float64)
    while seen < goal and len(cand):
        ins, where = insertion_costs(rows_c, legs)
        ratio = ub / (np.maximum(ins, 0.0) + stop_cost_m + 1e-9)
        c = int(np.argmax(ratio))
        if ub[c] < min_gain:
            break
        i = int(cand[c])
        g = int(pano.render(positions[i][None, :], covered=covered)[0])
        renders += 1
        ub[c] = g
        if g < min_gain:
            ub[c] = 0.0
            continue
        ratio[c] = g / (max(ins[c], 0.0) + stop_cost_m + 1e-9)
        if ratio[c] < accept_share * float(np.max(ratio)):
            continue
        pano.render(positions[i][None, :], seen=covered, covered=covered)
        renders += 1
        seen += g
        k = int(where[c]) + 1  # the new node's place in the tour
        seq.insert(k, i)
        row = np.nan_to_num(lengths.rows([i]), posinf=UNREACHABLE_M)
        rows = np.insert(rows, k, row[0], axis=0)
        rows_c = rows[:, cand]
        legs = rows[np.arange(len(seq) - 1), seq[1:]]
        ub[c] = 0.0
    return seq, seen, renders


def drop_redundant(order: list[int], dist: Callable[[int, int], float], counts: np.ndarray, panos: dict, seen: int,
                   goal: float, stop_cost_m: float) -> tuple[list[int], int, int]:
    """Local search over the set cover: drop the viewpoint whose pan alone sees fewest voxels
    per metre its detour costs (plus ``stop_cost_m``), while what the flight sees stays at
    ``goal``; ``dist(a, b)`` are path lengths between poses (-1 the start), ``counts`` is
    updated in place. Returns the shorter order, what it sees and how many were dropped."""
    order = list(order)
    dropped = 0
    while order:
        seq = [-1, *order]
        best, best_k, best_u = math.inf, -1, 0
        for k in range(1, len(seq)):
            u = int(np.count_nonzero(counts[panos[seq[k]]] == 1))
            if seen - u < goal:
                continue
            if k + 1 < len(seq):
                saving = dist(seq[k - 1], seq[k]) + dist(seq[k], seq[k + 1]) - dist(seq[k - 1], seq[k + 1])
            else:
                saving = dist(seq[k - 1], seq[k])
            score = u / (max(saving, 0.0) + stop_cost_m)
            if score < best:
                best, best_k, best_u = score, k, u
        if best_k < 0:
            break
        v = seq[best_k]
        counts[panos[v]] -= 1
        seen -= best_u
        order.remove(v)
        dropped += 1
    return order, seen, dropped


def mst_bound(dist: np.ndarray) -> float:
    """A lower bound of any open tour from node 0 through every node of the symmetric
    path-length matrix: the weight of its minimum spanning tree (scipy)."""
    from scipy.sparse.csgraph import minimum_spanning_tree

    if len(dist) < 2:
        return 0.0
    d = np.where(np.isfinite(dist), dist, 0.0)
    return float(minimum_spanning_tree(np.maximum(d, 1e-9) * (1 - np.eye(len(d)))).sum())


class _FlightPlan:
    """The oracle's plan while it is made: the tour-aware cover, the local search on the simulated
    flight (what its legs and pans see, memoised in ``panos`` and ``legs``) and the final tour."""

    def __init__(self, cfg, obs, sight: Sight, truth, planner, lengths: PathLengths, start: np.ndarray,
                 mask: np.ndarray, goal: float):
        self.cfg, self.oc = cfg, cfg.oracle
        self.obs, self.sight, self.truth, self.planner, self.lengths = obs, sight, truth, planner, lengths
        self.start, self.mask, self.goal = start, mask, goal
        self.escape = cfg.planner.escape_radius_m
        self.panos: dict[int, np.ndarray] = {}
        self.paths: dict[tuple[int, int], tuple[np.ndarray, np.ndarray] | None] = {}
        self.ball = clearance_ball(cfg.map.clearance_m, truth.grid.resolution)
        self.blind: set[int] = set()  # poses the flight would not reach (see simulate)
        self._slot = np.zeros(truth.grid.size, dtype=np.int64)  # scratch of distinct()
        self.stop_cost_m = self.oc.stop_cost_m  # of the local search under way (read_ground_truth)
        self.legs: dict[tuple[int, int, int], np.ndarray] = {}
        self.renders = 0

    def tour_of(self, chosen: list[int], runs: int):
        """The LKH tour through ``chosen`` (``runs`` restarts): its order and the tour."""
        from opal_explore.planning.tsp import solve_open_tour

        m = self.lengths.matrix(chosen)
        tsp_cfg = replace(self.cfg.tsp, lkh_runs=runs, lkh_max_nodes=max(self.cfg.tsp.lkh_max_nodes, len(m)))
        tour = solve_open_tour(m, tsp_cfg, timeout_s=self.oc.tsp_timeout_s)
        return [chosen[k - 1] for k in tour.order], tour

    def simulate(self, order: list[int]) -> tuple[np.ndarray, int]:
        """Per observable voxel, how many of the flight's sights see it: the start's pan, each
        leg's frames (:meth:`leg_sight`) and each viewpoint's pan, in tour order; and how many
        voxels some sight sees (the sights are cached). A viewpoint whose clearance ball the
        sights before it have not all seen cannot be reached on the belief map (the mission
        plans on it): its pan is left out and the pose joins ``blind``, never chosen again."""
        counts = np.zeros(self.truth.grid.size, dtype=np.int32)
        seq = [-1, *order]
        for k, i in enumerate(seq):
            if k > 0:
                counts[self.leg_sight(seq[k - 2] if k > 1 else None, seq[k - 1], i)] += 1
            if i >= 0 and not counts[self.ball_of(i)].all():
                self.blind.add(i)
                continue
            counts[self.pano(i)] += 1
        return counts, int(np.count_nonzero(counts))

    def ball_of(self, i: int) -> np.ndarray:
        """Flat indices of the voxels within ``map.clearance_m`` of pose ``i`` (in the box)."""
        grid = self.truth.grid
        idx = grid.index_of(self.obs.positions[i][None, :])[0] + self.ball
        return grid.flat(idx[grid.in_range(idx)])

    def pano(self, i: int) -> np.ndarray:
        """What the pan at pose ``i`` (-1: the start) sees (cached)."""
        if i not in self.panos:
            self.panos[i] = self.sight.panorama(self.start if i < 0 else self.obs.positions[i])
        return self.panos[i]

    def path(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The ground-truth grid path from pose ``a`` (-1: the start) to pose ``b``, its ends
        pinned, and the waypoints the mission flies along it (shortcut by line of sight); None
        when there is none (cached)."""
        from opal_explore.planning.sight import shortcut

        if (a, b) not in self.paths:
            pa = self.start if a < 0 else self.obs.positions[a]
            pb = self.obs.positions[b]
            found = self.planner.search(self.truth, pa, pb, escape_radius_m=self.escape)
            full = None if found is None or len(found) == 0 else np.vstack([pa[None, :], found, pb[None, :]])
            self.paths[(a, b)] = None if full is None else (full, shortcut(self.truth, full, escape_radius_m=self.escape))
        return self.paths[(a, b)]

    def leg_sight(self, p: int | None, a: int, b: int) -> np.ndarray:
        """What the camera sees flying from ``a`` to ``b`` after arriving at ``a`` from ``p``
        (None: ``a`` is the start): the frames of :func:`leg_frames`, every
        ``oracle.leg_frame_period_s``, turning from the yaw it arrived at ``a`` with to the yaw
        it arrives at ``b`` with (cached)."""
        key = (-2 if p is None else p, a, b)
        if key not in self.legs:
            leg = self.path(a, b)
            if leg is None:  # no path: the flight cannot fly it
                self.legs[key] = np.zeros(0, dtype=np.int64)
                return self.legs[key]
            grid_path, waypoints = leg
            yaw_end = arrival_yaw(grid_path, 0.0, self.oc.arrival_points)
            into = self.path(p, a) if p is not None else None
            yaw_start = yaw_end if into is None else arrival_yaw(into[0], yaw_end, self.oc.arrival_points)
            pts, yaws = leg_frames(waypoints, yaw_start, yaw_end, self.cfg, self.oc.leg_frame_period_s)
            self.legs[key] = self.sight.frames(pts, yaws)
        return self.legs[key]

    def cover(self, cover_pano, cand: np.ndarray, seq: list[int], covered: np.ndarray, seen: int):
        """:func:`tour_aware_cover` of ``seq`` with the plan's settings; counts its renders."""
        oc = self.oc
        if self.blind:
            cand = cand[~np.isin(cand, list(self.blind))]
        seq, seen, r = tour_aware_cover(cover_pano, self.obs.positions, cand, self.obs.gains[cand], self.lengths,
                                        seq, covered, seen, self.goal, oc.min_gain_voxels, self.stop_cost_m,
                                        oc.cover_accept_share)
        self.renders += r
        return seq, seen

    def dist(self, a: int, b: int) -> float:
        """Path length between poses ``a`` and ``b`` (-1: the start), as :meth:`PathLengths.matrix`
        (the shorter of the two directions)."""
        if a == b:
            return 0.0
        if a < 0 or b < 0:
            return float(self.lengths.start_row[max(a, b)])
        r = self.lengths.rows([a, b])
        return float(min(r[0][b], r[1][a]))

    def distinct(self, flat: np.ndarray) -> np.ndarray:
        """The distinct values of ``flat`` (voxel indices), in linear time: the last position
        that writes a voxel's slot in a scratch array stands for it."""
        pos = np.arange(len(flat))
        self._slot[flat] = pos
        return flat[self._slot[flat] == pos]

    def swap_viewpoints(self, order: list[int], counts: np.ndarray, seen: int) -> tuple[list[int], int, int]:
        """Local search over the set cover, one move: put a viewpoint somewhere its tour
        neighbours reach by a shorter detour (any sampled pose, at least
        ``oracle.swap_min_saving_m`` shorter), when what the flight sees stays at the goal (its
        pan and its two legs replaced by the new ones; ``counts`` updated in place). Tries the
        ``oracle.swap_tries`` best savings per viewpoint, takes the first that keeps the goal.
        Returns the new order, what it sees and the number of moves."""
        oc, goal = self.oc, self.goal
        order = list(order)
        moves = 0
        gains = self.obs.gains
        for k in range(len(order)):
            seq = [-1, *order]
            prev, v = seq[k], seq[k + 1]
            nxt = seq[k + 2] if k + 2 < len(seq) else None
            r = np.nan_to_num(self.lengths.rows([prev] if nxt is None else [prev, nxt]), posinf=UNREACHABLE_M)
            here = self.dist(prev, v) + (0.0 if nxt is None else self.dist(v, nxt))
            detour = r[0] + (0.0 if nxt is None else r[1])
            saving = here - detour
            saving[list(set(order) | self.blind)] = -np.inf  # a pose already in the tour, or one not reached
            n_uniq = int(np.count_nonzero(counts[self.panos[v]] == 1))
            saving[gains < n_uniq] = -np.inf  # can never see what only v sees
            tries = np.argsort(-saving)[:oc.swap_tries]
            for u in (int(t) for t in tries):
                if not saving[u] >= oc.swap_min_saving_m:
                    break
                pp = seq[k - 1] if k > 0 else None
                nn = seq[k + 3] if k + 3 < len(seq) else None
                out = [self.panos[v], self.leg_sight(pp, prev, v)]
                inn = [self.pano(u), self.leg_sight(pp, prev, u)]
                if nxt is not None:
                    out.append(self.leg_sight(prev, v, nxt))
                    inn.append(self.leg_sight(prev, u, nxt))
                    if nn is not None:  # the yaw it arrives at nxt with changes the next leg
                        out.append(self.leg_sight(v, nxt, nn))
                        inn.append(self.leg_sight(u, nxt, nn))
                touched = self.distinct(np.concatenate(out + inn))
                before = int(np.count_nonzero(counts[touched]))
                for arr in out:  # each sight holds a voxel once
                    counts[arr] -= 1
                for arr in inn:
                    counts[arr] += 1
                new_seen = seen - before + int(np.count_nonzero(counts[touched]))
                if new_seen >= goal:
                    order[k] = u
                    seen = new_seen
                    moves += 1
                    break
                for arr in inn:
                    counts[arr] -= 1
                for arr in out:
                    counts[arr] += 1
                if not self.oc.keep_tried_panoramas:
                    del self.panos[u]
        return order, seen, moves

    def local_search(self, cover_pano) -> tuple[tuple[float, float, list[int], str], dict[str, int]]:
        """1. the tour-aware cover of the panoramas (the start's first); 2. local search on the
        simulated flight: tour, what its legs and pans see, drop the redundant viewpoints, top up
        where the flight falls short; keep the shortest tour that sees the goal (else the one
        that sees most). Returns that (shortfall, cost, order, solver) and the counts."""
        oc, mask, goal = self.oc, self.mask, self.goal
        cand = candidate_poses(self.obs.positions, self.obs.gains, self.truth.grid.origin_array,
                               oc.candidate_spacing_m)
        covered = (~mask).astype(np.uint8)
        seen = int(cover_pano.render(self.start[None, :], seen=covered, covered=covered)[0])
        seq, seen = self.cover(cover_pano, cand, [-1], covered, seen)
        chosen, first = seq[1:], len(seq) - 1
        best: tuple[float, float, list[int], str] | None = None
        dropped = added = rounds = swapped = blinded = 0
        changed = True
        while changed:
            rounds += 1
            order, tour = self.tour_of(chosen, oc.lkh_runs)
            counts, sim_seen = self.simulate(order)
            key = (0.0 if sim_seen >= goal else goal - sim_seen, tour.cost)
            if best is None or key < best[:2]:  # kept without the viewpoints it would not reach
                best = (*key, [i for i in order if i not in self.blind],
                        tour.solver if tour.fallback is None else f"greedy ({tour.fallback})")
            if rounds > oc.local_search_rounds:
                break
            n_blind = len([i for i in order if i in self.blind])
            if n_blind:  # not reached: out, and the next round's tour and simulation go without them
                chosen = [i for i in order if i not in self.blind]
                blinded += n_blind
                continue
            n_swap = 0
            if sim_seen >= goal and oc.swap_tries > 0:
                order, sim_seen, n_swap = self.swap_viewpoints(order, counts, sim_seen)
                swapped += n_swap
            order, sim_seen, n_drop = drop_redundant(order, self.dist, counts, self.panos, sim_seen, goal,
                                                     self.stop_cost_m)
            dropped += n_drop
            n_before = len(order)
            if sim_seen < goal:
                covered = ((counts > 0) | ~mask).astype(np.uint8)
                seq, sim_seen = self.cover(cover_pano, cand, [-1, *order], covered, sim_seen)
                order = seq[1:]
            added += len(order) - n_before
            changed = n_swap > 0 or n_drop > 0 or len(order) != n_before
            chosen = order
        assert best is not None
        return best, {"first_cover_viewpoints": first, "dropped_viewpoints": dropped, "swapped_viewpoints": swapped,
                      "unreached_viewpoints": blinded,
                      "added_viewpoints": added, "local_search_rounds": rounds}

    def final_tour(self, best: tuple[float, float, list[int], str]):
        """The best order solved again with ``oracle.lkh_runs_final`` (kept when not longer), and
        what its flight sees: ``(order, cost, solver, counts, seen)``."""
        order, tour = self.tour_of(best[2], self.oc.lkh_runs_final)
        solver, cost = tour.solver if tour.fallback is None else f"greedy ({tour.fallback})", tour.cost
        if tour.fallback is not None or tour.cost > best[1]:  # keep the local search's tour
            order, cost, solver = best[2], best[1], f"{best[3]} (final solve: {tour.fallback or 'longer'})"
        counts, sim_seen = self.simulate(order)
        return order, cost, solver, counts, sim_seen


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
        from opal_explore.observable import Panoramas, compute_observable, truth_map
        from opal_explore.planning.search import GridPlanner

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
        cover_pano = Panoramas(scene, replace(cfg, observable=replace(cfg.observable,
                                                                      ray_step_deg=oc.cover_ray_step_deg)))
        truth = truth_map(scene, cfg)
        planner = GridPlanner(scene.grid)
        escape = cfg.planner.escape_radius_m
        t2 = time.perf_counter()
        lengths = PathLengths(truth, planner, obs.positions, start, cfg.observable.pose_spacing_m, escape,
                              oc.graph_joined_share)
        t_paths = time.perf_counter() - t2
        mask = obs.mask.ravel()
        total = max(1, int(mask.sum()))
        flight = _FlightPlan(cfg, obs, Sight(scene, cfg, mask, oc.ray_step_deg), truth,
                             planner, lengths, start, mask, oc.cover_fraction * total)
        t1 = time.perf_counter()
        best, stats, tried = None, {}, {}
        for stop_cost in dict.fromkeys((oc.stop_cost_m, oc.second_stop_cost_m, oc.third_stop_cost_m)):  # sights shared
            flight.stop_cost_m = stop_cost
            found, found_stats = flight.local_search(cover_pano)
            tried[str(stop_cost)] = [round(found[1], 3), round(100.0 * found[0] / total, 3)]
            if best is None or found[:2] < best[:2]:
                best, stats = found, {**found_stats, "stop_cost_m": stop_cost}
        assert best is not None
        t_cover = time.perf_counter() - t1
        t3 = time.perf_counter()
        order, cost, solver, counts, sim_seen = flight.final_tour(best)
        t_tour = time.perf_counter() - t3
        self._keep_plan(cfg, truth, planner, lengths, pano, obs, mask, start, order)
        # the planned share of each kind of sight, and a lower bound of the tour (1-tree style:
        # no open tour through the viewpoints is shorter than their minimum spanning tree)
        legs_share = self._legs_share(counts, order, flight.panos, flight.legs)
        self.info = {"viewpoints": len(order), **stats, "tour_m_and_shortfall_pct_by_stop_cost": tried,
                     "planned_cover_pct": round(100.0 * sim_seen / total, 3),
                     "planned_pans_only_pct": round(100.0 * legs_share[0], 3),
                     "tour_solver": solver, "planned_tour_m": round(cost, 3),
                     "tour_m_fewer_lkh_runs": round(best[1], 3),
                     "tour_mst_bound_m": round(mst_bound(lengths.matrix(order)), 3),
                     "renders": flight.renders, "observable_s": round(t_obs, 3), "cover_s": round(t_cover, 3),
                     "paths_s": round(t_paths, 3), "grid_dijkstras": lengths.n_grid, "tour_s": round(t_tour, 3),
                     "plan_s": round(time.perf_counter() - t0, 3)}
        if say is not None:
            say(f"oracle: {len(order)} viewpoints, planned cover {100.0 * sim_seen / total:.1f} %, tour "
                f"{cost:.1f} m ({solver}), planned in {self.info['plan_s']:.1f} s")

    def _keep_plan(self, cfg, truth, planner, lengths: PathLengths, pano, obs, mask: np.ndarray,
                   start: np.ndarray, order: list[int]) -> None:
        """What the flight reads of the plan: the tour, the ground-truth map and planner, the
        settings of the in-flight checks and of planning the rest again."""
        oc = cfg.oracle
        self.tour = np.vstack([start[None, :], obs.positions[order]])
        self._truth, self._planner = truth, planner
        self._lengths = lengths
        self._escape_m = cfg.planner.escape_radius_m
        self._oc = oc
        self._pano = pano
        self._unobservable = ~mask
        self._obs_mask = mask
        self._obs_total = max(1, int(mask.sum()))
        self._positions = obs.positions
        self._gains = obs.gains
        self._tsp_cfg = replace(cfg.tsp, lkh_runs=oc.lkh_runs)
        self._replans = 0

    @staticmethod
    def _legs_share(counts: np.ndarray, order: list[int], panos: dict, legs: dict) -> tuple[float, float]:
        """The shares of the planned sight that the pans alone see, and that only the legs see."""
        pans = np.zeros(counts.shape, dtype=bool)
        for i in [-1, *order]:
            pans[panos.get(i, [])] = True  # a viewpoint the flight would not reach has none
        n = max(1, int(np.count_nonzero(counts)))
        p = int(np.count_nonzero(pans))
        return p / n, 1.0 - p / n

    # -- in flight ----------------------------------------------------------------------------

    def decide(self, belief: Belief) -> Decision:
        if self.tour is None:
            raise OpalInputError("the oracle needs the ground truth: run it through evaluation.run.explore")
        here = belief.pose.xyz
        known = None
        while self._i < len(self.tour) or self._extend(belief):
            vp = self.tour[self._i]
            if self._i > 0 and not self._looked:
                if known is None:
                    known = ((belief.omap.state != 0) | self._unobservable).astype(np.uint8)
                if self._pano.render(vp[None, :], covered=known)[0] < self._oc.min_gain_voxels:
                    self.counters["seen_on_the_way"] += 1
                    self._i += 1
                    continue
            if np.linalg.norm(here - vp) <= self._oc.arrive_tol_m:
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
        """While the map knows less than the finish share: plan the rest again from here (the
        tour-aware cover of what the map does not know, and its LKH tour) and append it."""
        from opal_explore.planning.tsp import solve_open_tour

        known = (belief.omap.state != 0)
        seen = int((known & self._obs_mask).sum())
        goal = self._oc.finish_fraction * self._obs_total
        if seen >= goal or self._replans >= self._oc.max_replans:
            return False
        self._replans += 1
        covered = (known | self._unobservable).astype(np.uint8)
        lengths = self._lengths.from_here(belief.pose.xyz)
        cand = np.arange(len(self._positions))  # every pose: what is left may hide from the thinned candidates
        seq, _, _ = tour_aware_cover(self._pano, self._positions, cand, self._gains[cand], lengths, [-1],
                                     covered, seen, goal, self._oc.min_gain_voxels, self._oc.stop_cost_m,
                                     self._oc.cover_accept_share)
        chosen = seq[1:]
        if not chosen:
            return False
        m = lengths.matrix(chosen)
        tour = solve_open_tour(m, replace(self._tsp_cfg, lkh_max_nodes=max(self._tsp_cfg.lkh_max_nodes, len(m))),
                               timeout_s=self._oc.tsp_timeout_s)
        assert self.tour is not None
        self.tour = np.vstack([self.tour, self._positions[[chosen[k - 1] for k in tour.order]]])
        self.counters["extra_viewpoints"] += len(chosen)
        return True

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
        if not full and leg_m < self._oc.min_progress_m:
            return None
        if (self._last is not None and np.linalg.norm(self._last[0] - here) < 1e-6
                and np.linalg.norm(self._last[1] - goal) < 1e-6):
            return None  # the same leg from the same pose again: the mission could not fly it
        self._last = (here.copy(), goal.copy())
        if full:  # arrive facing along the path (the frames on the way look ahead), as planned
            yaw = arrival_yaw(path, belief.pose.yaw, self._oc.arrival_points)
        else:
            yaw = ahead_yaw(path, j, self._oc.partial_leg_ahead_points, belief.pose.yaw)
            self.counters["partial_legs"] += 1
        target = Target(kind="look", position=goal.copy(), yaw=float(yaw), path=field.path(int(flats[j])))
        rec = {"method": self.name, "action": "go", "viewpoint": int(self._i), "full_leg": bool(full),
               "target": [round(float(v), 4) for v in goal], "leg_m": round(leg_m, 4)}
        return Decision(action="go", target=target, record=rec)

    def summary(self) -> dict[str, Any]:
        return {**self.info, **self.counters}
