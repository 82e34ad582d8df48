"""FALCON-style coverage-path guidance (Zhang et al., 2024) on the shared stack.

At every decision:
1. Zones: the exploration box is split into cells of at most ``falcon.cell_size_m``; inside each
   cell the space that is not occupied (free and unknown, on the map downsampled by
   ``falcon.zone_downsample`` with a block occupied if any voxel is) is split into 6-connected
   zones, so a wall through a cell makes two zones (one ``scipy.ndimage.label`` call over all
   cells at once).
2. Connectivity: zones touching across a cell face are neighbours, with the distance between
   their centroids as edge length; path costs between zones are shortest paths on that graph.
3. Coverage path: an open ATSP (LKH) from the drone's zone through every zone connected to it
   that still holds unknown space (``falcon.min_unknown_voxels``) or a frontier.
4. Inside the first zone along the path with a reachable frontier, its frontiers' best
   viewpoints are ordered by a small open tour from the drone (exact first hop from one grid
   search, straight-line hops after); fly to the first.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from opal_explore.mapping.occupancy import OCCUPIED, UNKNOWN
from opal_explore.planning.cost import planner_cost
from opal_explore.planning.tsp import solve_open_tour
from opal_explore.strategies.base import Belief, Decision, Strategy
from opal_explore.strategies.common import (
    candidate_frontiers,
    flat_of,
    nearest_anywhere,
    viewpoint_target,
)

_CELL_STRUCTURE = np.zeros((3, 3, 3, 3), dtype=bool)
_CELL_STRUCTURE[1] = ndimage.generate_binary_structure(3, 1)  # 6-connected inside a cell, never across


def zone_labels(open_space: np.ndarray, cell_vox: int) -> tuple[np.ndarray, int]:
    """Label the connected zones of ``open_space`` (bool, 3D) inside each cell of ``cell_vox``
    voxels a side: int32 labels (0 = occupied), zones never span two cells."""
    c = int(cell_vox)
    nx, ny, nz = (int(math.ceil(s / c)) for s in open_space.shape)
    pad = np.zeros((nx * c, ny * c, nz * c), dtype=bool)
    pad[: open_space.shape[0], : open_space.shape[1], : open_space.shape[2]] = open_space
    cells = pad.reshape(nx, c, ny, c, nz, c).transpose(0, 2, 4, 1, 3, 5).reshape(nx * ny * nz, c, c, c)
    lab, n = ndimage.label(cells, structure=_CELL_STRUCTURE)
    lab = lab.reshape(nx, ny, nz, c, c, c).transpose(0, 3, 1, 4, 2, 5).reshape(nx * c, ny * c, nz * c)
    return lab[: open_space.shape[0], : open_space.shape[1], : open_space.shape[2]].astype(np.int32), int(n)


def zone_adjacency(lab: np.ndarray) -> np.ndarray:
    """(E, 2) unique pairs of zone labels that touch across a face (both > 0)."""
    pairs = []
    for axis in range(3):
        a = np.moveaxis(lab, axis, 0)
        x, y = a[:-1].ravel(), a[1:].ravel()
        m = (x > 0) & (y > 0) & (x != y)
        if m.any():
            pairs.append(np.stack([np.minimum(x[m], y[m]), np.maximum(x[m], y[m])], axis=1))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(np.concatenate(pairs), axis=0)


def downsample_open(state: np.ndarray, ds: int) -> tuple[np.ndarray, np.ndarray]:
    """(open, unknown) on blocks of ``ds`` voxels: open = no OCCUPIED voxel in the block,
    unknown = open and some voxel UNKNOWN."""
    nx, ny, nz = (int(math.ceil(s / ds)) for s in state.shape)
    pad = np.full((nx * ds, ny * ds, nz * ds), 0, dtype=np.uint8)  # outside the box counts unknown
    pad[: state.shape[0], : state.shape[1], : state.shape[2]] = state
    blocks = pad.reshape(nx, ds, ny, ds, nz, ds)
    occ = (blocks == OCCUPIED).any(axis=(1, 3, 5))
    unk = (blocks == UNKNOWN).any(axis=(1, 3, 5))
    return ~occ, ~occ & unk


class FalconStrategy(Strategy):
    name = "falcon"

    def __init__(self) -> None:
        self.counters: Counter[str] = Counter()

    def redecide_period_s(self, cfg) -> float:
        return float(cfg.falcon.replan_period_s)

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        fc, vcfg = cfg.falcon, cfg.vehicle
        omap = belief.omap
        grid = omap.grid
        self.counters["redecisions" if belief.in_flight else "decisions"] += 1
        rec: dict[str, Any] = {"method": self.name}
        fronts = candidate_frontiers(belief)
        if not fronts:
            return Decision(action="finish", reason="no_reachable_frontier", record=rec)
        ds = int(fc.zone_downsample)
        res = grid.resolution * ds
        open_, unknown = downsample_open(omap.state.reshape(grid.shape), ds)
        cell_vox = max(1, int(math.floor(fc.cell_size_m / res + 1e-9)))
        lab, n = zone_labels(open_, cell_vox)
        # zone of each frontier: majority label of its cells' blocks
        zone_of: dict[int, int] = {}
        for f in fronts:
            ijk = grid.unflat(f.cells) // ds
            z = lab[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
            z = z[z > 0]
            if z.size:
                zone_of[f.id] = int(np.bincount(z).argmax())
        p = grid.index_of(belief.pose.xyz)[0] // ds
        here = int(lab[p[0], p[1], p[2]])
        if here == 0:
            self.counters["unzoned"] += 1
            return nearest_anywhere(belief, rec)
        # zone graph: centroids, edges between touching zones
        flat_lab = lab.ravel()
        idx = np.flatnonzero(flat_lab)
        counts = np.bincount(flat_lab[idx], minlength=n + 1).astype(float)
        coords = np.stack(np.unravel_index(idx, lab.shape), axis=1).astype(float)
        cent = np.stack([np.bincount(flat_lab[idx], weights=coords[:, a], minlength=n + 1) for a in range(3)], axis=1)
        cent = (cent / np.maximum(counts, 1)[:, None] + 0.5) * res + grid.origin_array
        adj = zone_adjacency(lab)
        w = np.linalg.norm(cent[adj[:, 0]] - cent[adj[:, 1]], axis=1) if len(adj) else np.zeros(0)
        mat = csr_matrix((w, (adj[:, 0], adj[:, 1])), shape=(n + 1, n + 1))
        unk_count = np.bincount(lab[unknown], minlength=n + 1)
        with_frontier = set(zone_of.values())
        wanted = sorted({z for z in range(1, n + 1) if unk_count[z] >= fc.min_unknown_voxels} | with_frontier)
        wanted = [z for z in wanted if z != here]
        d_all = dijkstra(mat, directed=False, indices=[here, *wanted])
        reach = [z for k, z in enumerate(wanted) if math.isfinite(d_all[0, z])]
        rows = {here: 0, **{z: k + 1 for k, z in enumerate(wanted)}}
        nodes = [here, *reach]
        cost = np.array([[d_all[rows[a], b] for b in nodes] for a in nodes]) / vcfg.v_max_mps
        tour = solve_open_tour(cost, cfg.tsp)
        self.counters[f"tsp_{tour.solver}"] += 1
        if tour.fallback:
            self.counters["tsp_fallbacks"] += 1
            rec["tsp_fallback"] = tour.fallback
        path = [here] + [nodes[a] for a in tour.order]
        rec.update({"zones": n, "tour_zones": len(nodes), "tsp_solver": tour.solver})
        by_zone: dict[int, list] = {}
        for f in fronts:
            if f.id in zone_of:
                by_zone.setdefault(zone_of[f.id], []).append(f)
        for rank, z in enumerate(zp for zp in path if zp in by_zone):
            d = self._in_zone(belief, by_zone[z], rec)
            if d is not None:
                rec["zone_rank"] = rank
                return d
        self.counters["no_zone_target"] += 1
        return nearest_anywhere(belief, rec)

    def _in_zone(self, belief: Belief, fronts: list, rec: dict) -> Decision | None:
        """Order the zone's frontiers by a small open tour from the drone; go to the first."""
        cfg = belief.cfg
        vcfg, w_dir = cfg.vehicle, cfg.planner.w_dir
        grid = belief.omap.grid
        flats = [np.array([flat_of(grid, vp.pos) for vp in f.viewpoints], dtype=np.int64) for f in fronts]
        field = belief.planner.distance_field(belief.omap, belief.pose.xyz, targets=np.concatenate(flats))
        best: list[tuple[int, int, float]] = []  # (frontier index, viewpoint index, cost)
        for k, (f, fl) in enumerate(zip(fronts, flats, strict=True)):
            c = [planner_cost(L, belief.pose.yaw, vp.yaw, vcfg, w_dir)
                 for L, vp in zip(field.lengths(fl), f.viewpoints, strict=True)]
            i = int(np.argmin(c))
            if math.isfinite(c[i]):
                best.append((k, i, c[i]))
        if not best:
            return None
        pts = np.array([fronts[k].viewpoints[i].pos for k, i, _ in best], dtype=float)
        m = len(best) + 1
        cost = np.zeros((m, m))
        cost[0, 1:] = [c for _, _, c in best]
        cost[1:, 1:] = np.linalg.norm(pts[:, None] - pts[None], axis=2) / vcfg.v_max_mps
        order = solve_open_tour(cost, cfg.tsp).order
        k, i, _ = best[order[0] - 1]
        f = fronts[k]
        rec.update({"zone_frontiers": [int(fronts[best[a - 1][0]].id) for a in order], "chosen_id": int(f.id)})
        return Decision(action="go", target=viewpoint_target(f, i, field, grid), record=rec)

    def summary(self) -> dict[str, Any]:
        return {k: int(v) for k, v in sorted(self.counters.items())}
