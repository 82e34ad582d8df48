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
    begin_decision,
    finish,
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


class ZoneMap:
    """FALCON's zone decomposition, kept up to date incrementally: after a map change only the
    cells the change box touches are relabelled (zones never span cells, so a cell's zones depend
    on that cell's blocks alone), and only the faces around them are re-scanned for adjacency.
    Labels are global and never reused; per-zone block counts, coordinate sums and unknown counts
    are kept by label."""

    def __init__(self, grid, ds: int, cell_size_m: float):
        self.grid = grid
        self.ds = int(ds)
        self.res = grid.resolution * self.ds
        self.cell = max(1, int(math.floor(cell_size_m / self.res + 1e-9)))  # cell side in blocks
        self.bshape = tuple(int(math.ceil(s / self.ds)) for s in grid.shape)
        self.lab = np.zeros(self.bshape, dtype=np.int32)
        self.unknown = np.zeros(self.bshape, dtype=bool)
        self.next_label = 1
        self.count = np.zeros(1024, dtype=np.int64)
        self.csum = np.zeros((1024, 3), dtype=float)
        self.unk = np.zeros(1024, dtype=np.int64)
        self.edges: set[tuple[int, int]] = set()
        self.consumed = 0  # map-change boxes already applied
        self.cells_relabelled = 0

    def _grow(self, n: int) -> None:
        if n <= len(self.count):
            return
        cap = max(n, 2 * len(self.count))
        self.count = np.concatenate([self.count, np.zeros(cap - len(self.count), dtype=np.int64)])
        self.unk = np.concatenate([self.unk, np.zeros(cap - len(self.unk), dtype=np.int64)])
        self.csum = np.concatenate([self.csum, np.zeros((cap - len(self.csum), 3))])

    def sync(self, state3: np.ndarray, changes: list | None) -> None:
        """Bring the zones up to date with ``state3`` (the map's state, 3D); ``changes`` is the
        mission's append-only log of change boxes (None: relabel everything)."""
        if changes is None or self.consumed == 0:
            lo, hi = np.zeros(3, dtype=np.int64), np.asarray(self.grid.shape, dtype=np.int64) - 1
            self.consumed = len(changes) if changes is not None else 0
            if changes is not None and not changes:
                self.consumed = 0  # nothing logged yet: build from scratch again next time
        else:
            new = changes[self.consumed:]
            self.consumed = len(changes)
            if not new:
                return
            lo = np.min([np.asarray(b[0]) for b in new], axis=0)
            hi = np.max([np.asarray(b[1]) for b in new], axis=0)
        self._relabel(state3, lo, hi)

    def _relabel(self, state3: np.ndarray, lo_vox: np.ndarray, hi_vox: np.ndarray) -> None:
        c, ds = self.cell, self.ds
        bsh = np.asarray(self.bshape)
        c_lo = (np.asarray(lo_vox) // ds) // c
        c_hi = (np.asarray(hi_vox) // ds) // c
        b0 = c_lo * c
        b1 = np.minimum((c_hi + 1) * c, bsh)
        v0, v1 = b0 * ds, np.minimum(b1 * ds, np.asarray(state3.shape))
        sub_open, sub_unk = downsample_open(state3[v0[0]:v1[0], v0[1]:v1[1], v0[2]:v1[2]], ds)
        sl = tuple(slice(int(a), int(b)) for a, b in zip(b0, b1, strict=True))
        old = np.unique(self.lab[sl])
        old = old[old > 0]
        if old.size:
            self.count[old] = 0
            self.unk[old] = 0
            self.csum[old] = 0.0
            dead = set(old.tolist())
            self.edges = {e for e in self.edges if e[0] not in dead and e[1] not in dead}
        sub_lab, n = zone_labels(sub_open, c)
        base = self.next_label - 1
        sub_lab = np.where(sub_lab > 0, sub_lab + base, 0).astype(np.int32)
        self.next_label += n
        self._grow(self.next_label)
        self.lab[sl] = sub_lab
        self.unknown[sl] = sub_unk
        flat = sub_lab.ravel()
        idx = np.flatnonzero(flat)
        labs = flat[idx]
        k = self.next_label
        self.count[:k] += np.bincount(labs, minlength=k)[:k]
        coords = np.stack(np.unravel_index(idx, sub_lab.shape), axis=1).astype(float) + b0[None, :]
        for a in range(3):
            self.csum[:k, a] += np.bincount(labs, weights=coords[:, a], minlength=k)[:k]
        self.unk[:k] += np.bincount(sub_lab[sub_unk & (sub_lab > 0)], minlength=k)[:k]
        # faces inside the region and with its neighbours: scan the region grown by one block
        g0, g1 = np.maximum(b0 - 1, 0), np.minimum(b1 + 1, bsh)
        pairs = zone_adjacency(self.lab[tuple(slice(int(a), int(b)) for a, b in zip(g0, g1, strict=True))])
        self.edges.update(map(tuple, pairs.tolist()))
        self.cells_relabelled += int(np.prod(c_hi - c_lo + 1))

    def centroids(self, labels: np.ndarray) -> np.ndarray:
        cnt = np.maximum(self.count[labels], 1)[:, None]
        return (self.csum[labels] / cnt + 0.5) * self.res + self.grid.origin_array


class FalconStrategy(Strategy):
    name = "falcon"

    def __init__(self) -> None:
        self.counters: Counter[str] = Counter()
        self.zones: ZoneMap | None = None

    def redecide_period_s(self, cfg) -> float:
        return float(cfg.falcon.replan_period_s)

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        fc, vcfg = cfg.falcon, cfg.vehicle
        omap = belief.omap
        grid = omap.grid
        rec, fronts = begin_decision(self, belief)
        if not fronts:
            return finish(rec)
        if self.zones is None or belief.map_changes is None:
            self.zones = ZoneMap(grid, int(fc.zone_downsample), fc.cell_size_m)
        zm = self.zones
        zm.sync(omap.state.reshape(grid.shape), belief.map_changes)
        ds = zm.ds
        lab = zm.lab
        # zone of each frontier: majority label of its cells' blocks
        zone_of: dict[int, int] = {}
        for f in fronts:
            ijk = grid.unflat(f.cells) // ds
            z = lab[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
            z = z[z > 0]
            if z.size:
                vals, cnt = np.unique(z, return_counts=True)
                zone_of[f.id] = int(vals[int(np.argmax(cnt))])
        p = grid.index_of(belief.pose.xyz)[0] // ds
        here = int(lab[p[0], p[1], p[2]])
        if here == 0:
            self.counters["unzoned"] += 1
            return nearest_anywhere(belief, rec)
        # zone graph on the live zones (compact indices): centroids, edges between touching zones
        live = np.flatnonzero(zm.count[: zm.next_label])
        live = live[live > 0]
        n = len(live)
        comp = np.full(zm.next_label, -1, dtype=np.int64)
        comp[live] = np.arange(n)
        cent = zm.centroids(live)
        adj = np.array(sorted(zm.edges), dtype=np.int64).reshape(-1, 2)
        adj = comp[adj]
        adj = adj[(adj >= 0).all(axis=1)]
        w = np.linalg.norm(cent[adj[:, 0]] - cent[adj[:, 1]], axis=1) if len(adj) else np.zeros(0)
        mat = csr_matrix((w, (adj[:, 0], adj[:, 1])), shape=(n, n))
        with_frontier = set(zone_of.values())
        wanted = sorted({int(z) for z in live[zm.unk[live] >= fc.min_unknown_voxels]} | with_frontier)
        wanted = [z for z in wanted if z != here]
        d_all = dijkstra(mat, directed=False, indices=[int(comp[here]), *[int(comp[z]) for z in wanted]])
        reach = [z for z in wanted if math.isfinite(d_all[0, comp[z]])]
        rows = {here: 0, **{z: k + 1 for k, z in enumerate(wanted)}}
        nodes = [here, *reach]
        cols = comp[np.array(nodes, dtype=np.int64)]
        cost = d_all[[rows[a] for a in nodes]][:, cols] / vcfg.v_max_mps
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
        out = {k: int(v) for k, v in sorted(self.counters.items())}
        if self.zones is not None:
            out["zone_cells_relabelled"] = self.zones.cells_relabelled
        return out
