"""FALCON (Zhang et al., 2024) on the shared stack: coverage-path guidance and a local planner
that ends at the next coverage-path node (docs/baselines.md, the falcon section).

At every decision:
1. Zones (``ZoneMap``, FALCON's ``getCCLCenters`` in 3-D): the box is cut into cells of at most
   ``falcon.cell_size_max_m``; on blocks of ``falcon.zone_downsample`` voxels (one sample per
   block, FALCON's ``ccl_step``), a block is free when all its voxels are known free, unknown when
   none is occupied and some is unknown; inside each cell the free blocks kept
   ``falcon.free_clearance_m`` off obstacles and the unknown blocks are split into connected
   zones of their own (6-connected). A zone of fewer than ``falcon.min_zone_samples`` blocks is
   dropped, an unknown zone also when it holds less than ``falcon.min_unknown_share`` of its
   cell's blocks. Each zone has a centre: its mean, snapped to its nearest block. Kept
   incrementally: only the cells the mission's map-change boxes (grown by the clearance) touch
   are relabelled.
2. Connectivity graph (``updateHierarchicalGridFromVoxelMap``): a free and an unknown zone of one
   cell ("portal", through the cell's free and unknown blocks), free zones of face-neighbour cells
   (through their free blocks), unknown zones of face-neighbour cells (through their unknown
   blocks); the edge cost is the grid path length between the two centres inside the two cells
   (a search on blocks, 26-connected), cached by the (never reused) labels.
3. Coverage-path nodes (FALCON's ``updateGridsFrontierInfo``): each frontier goes to the zone of
   its best viewpoint (a free zone; else the nearest free zone centre of the viewpoint's cell;
   else a node of its own cell at the viewpoints' mean); a free zone with frontiers is a node
   at the mean of their viewpoints, snapped into the zone; an unknown zone connected to the
   graph's part around the drone is a node at its centre.
4. Coverage tour (``calculateCostMatrixSingleThread``, ``planExploreMotionHGrid``): an open ATSP
   from the drone (planning/tsp.py). Drone -> free node: the grid path length (one search
   bounded at ``falcon.hybrid_search_radius_m``), else ``far_cost_m`` + the distance; drone ->
   unknown node: (``far_cost_m`` + distance) * ``unknown_penalty_factor``; free node <-> free
   node within the radius: the block search between their positions; other pairs (and failed
   searches): the graph's shortest path; times the factor when either node is unknown.
5. Local planner (``solveSOP``): the frontiers of the first node's zone (its cell's for an unknown
   zone) and of the drone's cell, on a path from the drone through the coverage path's later
   nodes in their order (all of them: ``falcon.sop_chain_max_nodes`` 0); a frontier may be left
   for later along the coverage path; those before the next node are the local tour
   (planning/sop.py: exact subset DP up to ``falcon.sop_exact_max_frontiers``, else greedy).
6. Refinement (``refineLocalTourHGrid``): the first ``refined_num`` frontiers of the local tour
   (stopping past ``refined_radius_m`` once two are in), each with its viewpoints covering at
   least ``max_decay`` of its best (``top_view_num`` at most), by a layered shortest path whose
   last layer leads to the next coverage-path node; fly to the first refined viewpoint.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from opal_explore.belief import Belief, Decision, ReplanTriggers
from opal_explore.config import Config, FrontierConfig
from opal_explore.grid import block_view
from opal_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN
from opal_explore.planning.block_search import block_path_length
from opal_explore.planning.cost import falcon_path_cost
from opal_explore.planning.path_shape import path_shapes
from opal_explore.planning.sop import layered_path, solve_chain_sop
from opal_explore.planning.tsp import solve_open_tour
from opal_explore.strategies.base import CountingStrategy, near_end_flight
from opal_explore.strategies.common import (
    begin_decision,
    finish,
    flats_of,
    nearest_anywhere,
    viewpoint_target,
)
from opal_explore.strategies.fuel import good_viewpoints

ZONE_FREE = 1
ZONE_UNKNOWN = 2

_CELL_STRUCTURE = np.zeros((3, 3, 3, 3), dtype=bool)
_CELL_STRUCTURE[1] = ndimage.generate_binary_structure(3, 1)  # 6-connected inside a cell, never across
_CELL_STRUCTURE_2D = np.zeros((3, 3, 3, 3), dtype=bool)
_CELL_STRUCTURE_2D[1, :, :, 1] = True  # the 2-D slice: 8-connected in the plane (getCCLCenters2D)


def zone_labels(mask: np.ndarray, cell_vox: int, planar: bool = False) -> tuple[np.ndarray, int]:
    """Label the connected parts of ``mask`` (bool, 3D) inside each cell of ``cell_vox`` voxels a
    side: int32 labels (0 = outside the mask), zones never span two cells. 6-connected, or
    8-connected in the xy plane when ``planar`` (a one-layer slice)."""
    c = int(cell_vox)
    blocks = block_view(mask, c, fill=False, dtype=bool)
    nx, ny, nz = blocks.shape[0::2]
    cells = blocks.transpose(0, 2, 4, 1, 3, 5).reshape(nx * ny * nz, c, c, c)
    lab, n = ndimage.label(cells, structure=_CELL_STRUCTURE_2D if planar else _CELL_STRUCTURE)
    lab = lab.reshape(nx, ny, nz, c, c, c).transpose(0, 3, 1, 4, 2, 5).reshape(nx * c, ny * c, nz * c)
    return lab[: mask.shape[0], : mask.shape[1], : mask.shape[2]].astype(np.int32), int(n)


def classify_blocks(state: np.ndarray, ds: int) -> tuple[np.ndarray, np.ndarray]:
    """(free, unknown) on blocks of ``ds`` voxels: free = every voxel FREE; unknown = no voxel
    OCCUPIED and some UNKNOWN (outside the box counts unknown)."""
    blocks = block_view(state, ds, fill=UNKNOWN, dtype=np.uint8)
    occ = (blocks == OCCUPIED).any(axis=(1, 3, 5))
    free = (blocks == FREE).all(axis=(1, 3, 5))
    unk = ~occ & ~free
    return free, unk


def clear_blocks(state: np.ndarray, ds: int, clearance_vox: float, margin: int, planar: bool = False) -> np.ndarray:
    """Blocks of ``ds`` voxels whose every voxel lies farther than ``clearance_vox`` voxels from
    the nearest OCCUPIED voxel (FALCON's ``isFreeInflated``: ESDF > 0.5 m). ``state`` holds
    ``margin`` extra voxels on each side of the blocks' region (obstacles just outside count);
    the result covers the region without them. ``planar``: the region is one voxel layer (with
    its margin), the blocks one layer thick."""
    occ = state == OCCUPIED
    inner = tuple(slice(margin, s - margin) for s in state.shape)
    if not occ.any():
        far = np.ones(occ[inner].shape, dtype=bool)
    else:
        far = ndimage.distance_transform_edt(~occ)[inner] > clearance_vox
    if planar:
        far = np.repeat(far, ds, axis=2)
    return block_view(far, ds, fill=True, dtype=bool).all(axis=(1, 3, 5))


_ZONE_CAPACITY = 1024  # the per-zone arrays start this long and double when full (memory, not behaviour)
_RECORD_CP_KINDS = 8  # the decision record lists the kinds of the coverage path's first nodes (log size)
_MIN_EDGE_M = 1e-6  # a zero-length graph edge kept as an edge (a stored zero may read as no edge), not a setting
_MIN_COST_S = 1e-3  # a drone-to-node cost floor: a node at the drone costs a little, not nothing (not a setting)

# FALCON's nearby cells (hg.cpp UniformGrid ctor, nearby_cells_ids_): the six face neighbours
_FACE_OFFSETS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


class ZoneMap:
    """FALCON's free and unknown zones and their connectivity graph, kept up to date
    incrementally: after a map change only the cells the change box touches are relabelled (a
    zone never spans two cells, so a cell's zones depend on that cell's blocks alone, and the
    clearance on the cell's blocks grown by the clearance). Labels are global and never reused;
    per zone: kind (free / unknown), block count, coordinate sums, unknown count, centre block.

    Free zones are the components of the free blocks kept ``clearance_m`` off obstacles; the
    blocks a path may cross (``free``) are all free blocks. Edges (hg.cpp
    ``updateHierarchicalGridFromVoxelMap``): a free zone and an unknown zone of the same cell
    ("portal", a path through free and unknown blocks of the cell), free zones of face-neighbour
    cells (free blocks of the two cells), unknown zones of face-neighbour cells (unknown blocks of
    the two cells); the cost is the path length between the two centres, and a pair without a
    path has no edge. An edge depends on its two cells' blocks only, so it is searched once, when
    the younger of its zones appears."""

    def __init__(self, grid, ds: int, cell_size_m: float, min_samples: int = 1,
                 min_unknown_share: float = 0.0, clearance_m: float = 0.0, slice_z_m: float | None = None):
        self.grid = grid
        self.ds = int(ds)
        self.clearance_vox = float(clearance_m) / grid.resolution
        self.margin = int(math.ceil(self.clearance_vox)) + 1 if clearance_m > 0 else 0
        self.res = grid.resolution * self.ds
        self.cell = max(1, int(math.floor(cell_size_m / self.res + 1e-9)))  # cell side in blocks
        # FALCON's 2-D variant (getCCLCenters2D): the zones of one voxel layer at slice_z_m, cells as
        # columns; blocks are ds x ds in the plane, one layer (bshape[2] == 1), centres at the slice
        self.planar = slice_z_m is not None
        self.kz = int(np.clip(grid.index_of(np.array([[0.0, 0.0, slice_z_m]]))[0, 2], 0, grid.shape[2] - 1)) \
            if self.planar else 0
        self.z_slice = float(grid.center_of(np.array([[0, 0, self.kz]]))[0, 2]) if self.planar else 0.0
        self.bshape = tuple(int(math.ceil(s / self.ds)) for s in grid.shape)
        if self.planar:
            self.bshape = (self.bshape[0], self.bshape[1], 1)
        self.min_samples = int(min_samples)
        self.min_unknown_share = float(min_unknown_share)
        self.lab = np.zeros(self.bshape, dtype=np.int32)
        self.unknown = np.zeros(self.bshape, dtype=bool)
        self.free = np.zeros(self.bshape, dtype=bool)
        self.next_label = 1
        cap = _ZONE_CAPACITY
        self.kind = np.zeros(cap, dtype=np.int8)
        self.count = np.zeros(cap, dtype=np.int64)
        self.csum = np.zeros((cap, 3), dtype=float)
        self.unk = np.zeros(cap, dtype=np.int64)
        self.anchor = np.zeros((cap, 3), dtype=np.int64)  # centre block (mean snapped into the zone)
        self.edges: dict[tuple[int, int], float] = {}  # (a < b) -> grid path length between centres, m
        self.no_edge: set[tuple[int, int]] = set()  # pairs searched without a path
        self.consumed = 0  # map-change boxes already applied
        self.cells_relabelled = 0
        self.edge_searches = 0

    def _grow(self, n: int) -> None:
        if n <= len(self.count):
            return
        cap = max(n, 2 * len(self.count))

        def more(a: np.ndarray) -> np.ndarray:
            return np.concatenate([a, np.zeros((cap - len(a), *a.shape[1:]), dtype=a.dtype)])

        self.kind, self.count, self.csum = more(self.kind), more(self.count), more(self.csum)
        self.unk, self.anchor = more(self.unk), more(self.anchor)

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
            if self.planar:  # only what reaches the slice or its clearance
                new = [b for b in new if b[0][2] <= self.kz + self.margin and b[1][2] >= self.kz - self.margin]
            if not new:
                return
            lo = np.min([np.asarray(b[0]) for b in new], axis=0)
            hi = np.max([np.asarray(b[1]) for b in new], axis=0)
        if self.planar:  # the slice as a state ds voxels thick, so that blocks are one layer
            slab = np.repeat(state3[:, :, self.kz:self.kz + 1], self.ds, axis=2)
            self._relabel(slab, np.array([lo[0], lo[1], 0]), np.array([hi[0], hi[1], self.ds - 1]), state3)
        else:
            self._relabel(state3, lo, hi, state3)

    def _relabel(self, state3: np.ndarray, lo_vox: np.ndarray, hi_vox: np.ndarray, full3: np.ndarray) -> None:
        """Relabel the cells the voxel box ``lo_vox``..``hi_vox`` of ``state3`` reaches (the map's
        state, or the 2-D variant's slab); ``full3`` is the map's state, which the clearance reads."""
        c, ds = self.cell, self.ds
        # a block's clearance reads voxels up to the margin away: their cells change with it
        grow = np.array([self.margin, self.margin, 0 if self.planar else self.margin])
        lo_vox = np.maximum(np.asarray(lo_vox) - grow, 0)
        hi_vox = np.minimum(np.asarray(hi_vox) + grow, np.asarray(state3.shape) - 1)
        bsh = np.asarray(self.bshape)
        c_lo = (lo_vox // ds) // c
        c_hi = (hi_vox // ds) // c
        b0 = c_lo * c
        b1 = np.minimum((c_hi + 1) * c, bsh)
        v0, v1 = b0 * ds, np.minimum(b1 * ds, np.asarray(state3.shape))
        sub_free, sub_unk = classify_blocks(state3[v0[0]:v1[0], v0[1]:v1[1], v0[2]:v1[2]], ds)
        zone_free = sub_free
        if self.margin:  # the region grown by the margin, UNKNOWN outside the map
            m = self.margin
            src, r0, r1 = state3, v0.copy(), v1.copy()
            if self.planar:  # the clearance is 3-D around the slice's layer (FALCON's ESDF)
                src, r0[2], r1[2] = full3, self.kz, self.kz + 1
            g0, g1 = np.maximum(r0 - m, 0), np.minimum(r1 + m, np.asarray(src.shape))
            grown = np.pad(src[g0[0]:g1[0], g0[1]:g1[1], g0[2]:g1[2]],
                           [(int(a), int(b)) for a, b in zip(g0 - (r0 - m), (r1 + m) - g1, strict=True)],
                           constant_values=UNKNOWN)
            zone_free = sub_free & clear_blocks(grown, ds, self.clearance_vox, m, planar=self.planar)
        sl = tuple(slice(int(a), int(b)) for a, b in zip(b0, b1, strict=True))
        old = np.unique(self.lab[sl])
        old = old[old > 0]
        if old.size:
            self.count[old] = 0
            self.unk[old] = 0
            self.csum[old] = 0.0
            self.kind[old] = 0
            dead = set(old.tolist())
            self.edges = {e: w for e, w in self.edges.items() if e[0] not in dead and e[1] not in dead}
            self.no_edge = {e for e in self.no_edge if e[0] not in dead and e[1] not in dead}
        sub_lab = np.zeros(sub_free.shape, dtype=np.int32)
        first_new = self.next_label
        for kind, mask in ((ZONE_FREE, zone_free), (ZONE_UNKNOWN, sub_unk)):
            lab_k, n = zone_labels(mask, c, planar=self.planar)
            base = self.next_label - 1
            self.next_label += n
            self._grow(self.next_label)
            sub_lab = np.where(lab_k > 0, lab_k + base, sub_lab).astype(np.int32)
            self.kind[base + 1: base + 1 + n] = kind
        flat = sub_lab.ravel()
        idx = np.flatnonzero(flat)
        labs = flat[idx]
        k = self.next_label
        coords = np.stack(np.unravel_index(idx, sub_lab.shape), axis=1).astype(np.int64) + b0[None, :]
        cnt = np.bincount(labs, minlength=k)[:k]
        # drop small zones, and unknown zones under their share of the cell's blocks
        cell_of = coords // c
        first = np.zeros(k, dtype=np.int64)
        first[labs[::-1]] = np.arange(len(labs))[::-1]
        present = np.flatnonzero(cnt)
        cell_lo = cell_of[first[present]] * c
        cell_blocks = np.prod(np.minimum(cell_lo + c, bsh) - cell_lo, axis=1)
        drop = cnt[present] < self.min_samples
        drop |= (self.kind[present] == ZONE_UNKNOWN) & (cnt[present] < self.min_unknown_share * cell_blocks)
        dropped = present[drop]
        if dropped.size:
            gone = np.isin(labs, dropped)
            flat = flat.copy()
            flat[idx[gone]] = 0
            sub_lab = flat.reshape(sub_lab.shape)
            self.kind[dropped] = 0
            keep = ~gone
            idx, labs, coords = idx[keep], labs[keep], coords[keep]
            cnt[dropped] = 0
        self.lab[sl] = sub_lab
        self.unknown[sl] = sub_unk
        self.free[sl] = sub_free
        self.count[:k] += cnt
        for a in range(3):
            self.csum[:k, a] += np.bincount(labs, weights=coords[:, a].astype(float), minlength=k)[:k]
        self.unk[:k] += np.bincount(sub_lab[sub_unk & (sub_lab > 0)], minlength=k)[:k]
        if len(labs):  # centre block: nearest to the mean, ties by global flat index
            mean = self.csum[labs] / self.count[labs][:, None]
            d2 = np.sum((coords - mean) ** 2, axis=1)
            gflat = np.ravel_multi_index(tuple(coords.T), self.bshape)
            order = np.lexsort((gflat, d2, labs))
            ls = labs[order]
            head = np.r_[True, ls[1:] != ls[:-1]]
            self.anchor[ls[head]] = coords[order[head]]
        self._connect(first_new)
        self.cells_relabelled += int(np.prod(c_hi - c_lo + 1))

    def _connect(self, first_new: int) -> None:
        """FALCON's edges of the zones labelled from ``first_new`` on (class docstring)."""
        live = self.live()
        cells = self.anchor[live] // self.cell
        by_cell: dict[tuple[int, int, int], list[int]] = {}
        for z, c in zip(live.tolist(), map(tuple, cells.tolist()), strict=True):
            by_cell.setdefault(c, []).append(z)
        for a in live[live >= first_new].tolist():
            ca = tuple((self.anchor[a] // self.cell).tolist())
            ka = int(self.kind[a])
            for b in by_cell[ca]:  # portal: free and unknown of one cell
                if int(self.kind[b]) != ka:
                    self._edge(a, b, ca, ca, through="both")
            for off in _FACE_OFFSETS:
                cb = (ca[0] + off[0], ca[1] + off[1], ca[2] + off[2])
                for b in by_cell.get(cb, ()):
                    if int(self.kind[b]) == ka:
                        self._edge(a, b, ca, cb, through="free" if ka == ZONE_FREE else "unknown")

    def _edge(self, a: int, b: int, ca, cb, through: str) -> None:
        """The edge a-b (its grid path length, m, inside the box of cells ``ca`` and ``cb``), when
        not known yet and when there is a path."""
        key = (min(a, b), max(a, b))
        if key in self.edges or key in self.no_edge:
            return
        c = self.cell
        lo = np.minimum(np.asarray(ca), np.asarray(cb)) * c
        hi = np.minimum((np.maximum(np.asarray(ca), np.asarray(cb)) + 1) * c, np.asarray(self.bshape))
        box = tuple(slice(int(x), int(y)) for x, y in zip(lo, hi, strict=True))
        if through == "free":
            mask = self.free[box].copy()
        elif through == "unknown":
            mask = self.unknown[box].copy()
        else:
            mask = self.free[box] | self.unknown[box]
        self.edge_searches += 1
        d = block_path_length(mask, self.anchor[a] - lo, self.anchor[b] - lo, self.res)
        if math.isfinite(d):
            self.edges[key] = d
        else:
            self.no_edge.add(key)

    def path_length(self, p, q, through_unknown: bool) -> float:
        """Grid path length (m) between world points ``p`` and ``q`` on the blocks (free ones, and
        unknown ones when ``through_unknown``), searched inside the box of the two points grown
        by one cell (FALCON's bounded A*); inf when none."""
        a, b = self.block_of(np.stack([p, q]))
        lo = np.maximum(np.minimum(a, b) - self.cell, 0)
        hi = np.minimum(np.maximum(a, b) + self.cell + 1, np.asarray(self.bshape))
        box = tuple(slice(int(x), int(y)) for x, y in zip(lo, hi, strict=True))
        mask = self.free[box] | self.unknown[box] if through_unknown else self.free[box].copy()
        mask[tuple(a - lo)] = True  # the end blocks themselves (a viewpoint next to a wall)
        mask[tuple(b - lo)] = True
        self.edge_searches += 1
        return block_path_length(mask, a - lo, b - lo, self.res)

    def live(self) -> np.ndarray:
        lv = np.flatnonzero(self.count[: self.next_label])
        return lv[lv > 0]

    def world(self, blocks: np.ndarray) -> np.ndarray:
        """World xyz of block coordinates (N, 3), at the slice's height in the 2-D variant."""
        w = (np.asarray(blocks, dtype=float) + 0.5) * self.res + self.grid.origin_array
        if self.planar:
            w[..., 2] = self.z_slice
        return w

    def centres(self, labels: np.ndarray) -> np.ndarray:
        """World xyz of the zones' centre blocks."""
        return self.world(self.anchor[labels])

    def centroids(self, labels: np.ndarray) -> np.ndarray:
        cnt = np.maximum(self.count[labels], 1)[:, None]
        return self.world(self.csum[labels] / cnt)

    def block_of(self, xyz) -> np.ndarray:
        b = self.grid.index_of(np.asarray(xyz, dtype=float).reshape(-1, 3)) // self.ds
        return np.clip(b, 0, np.asarray(self.bshape) - 1)

    def cell_of(self, xyz) -> np.ndarray:
        """Cell index (3 ints per point) of world points."""
        return self.block_of(xyz) // self.cell

    def snap(self, label: int, xyz) -> np.ndarray:
        """The world centre of the zone's block nearest to ``xyz`` (FALCON's k-d tree snap)."""
        c = self.cell
        lo = (self.anchor[label] // c) * c
        hi = np.minimum(lo + c, np.asarray(self.bshape))
        sub = self.lab[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        blocks = np.argwhere(sub == label) + lo
        p = (np.asarray(xyz, dtype=float) - self.grid.origin_array) / self.res - 0.5
        if self.planar:
            p[2] = 0.0
        k = int(np.argmin(np.sum((blocks - p) ** 2, axis=1)))
        return self.world(blocks[k])


def zone_dimension(grid, fc) -> int:
    """FALCON's ``map_dimension``: ``falcon.map_dimension`` when set (2 or 3), else 2 for a box at
    most ``falcon.planar_max_height_m`` tall (one storey), 3 for a taller one."""
    if fc.map_dimension:
        return int(fc.map_dimension)
    height = grid.shape[2] * grid.resolution
    return 2 if height <= fc.planar_max_height_m + 1e-9 else 3


def assign_frontiers(zm: ZoneMap, points: np.ndarray) -> list[int | None]:
    """Free zone of each frontier viewpoint (FALCON assigns frontiers by viewpoint): the free zone
    of its block, else the free zone of its cell with the nearest centre, else None."""
    out: list[int | None] = []
    blocks = zm.block_of(points)
    live = zm.live()
    free = live[zm.kind[live] == ZONE_FREE]
    free_cells = zm.anchor[free] // zm.cell
    for p, b in zip(points, blocks, strict=True):
        z = int(zm.lab[b[0], b[1], b[2]])
        if z > 0 and zm.kind[z] == ZONE_FREE:
            out.append(z)
            continue
        same = free[np.all(free_cells == b // zm.cell, axis=1)]
        if same.size:
            d = np.linalg.norm(zm.centres(same) - p, axis=1)
            out.append(int(same[int(np.argmin(d))]))
        else:
            out.append(None)
    return out


class _DroneTerms:
    """What FALCON's path cost reads of the drone's paths to ``pts`` (rows ``rows`` of the
    decision's path shapes): the first segment's direction, the corner terms (s) and the climb
    (m); without shapes (``falcon.path_shape`` off) the straight line, no corners, the ends'
    height difference. Unreached rows keep the straight values: their length is inf anyway."""

    def __init__(self, shapes, rows, pts: np.ndarray, pos: np.ndarray):
        straight = pts - pos
        self.direction, self.corners, self.dz = straight, np.zeros(len(pts)), straight[:, 2]
        if shapes is not None:
            d, c, z = (a[np.asarray(rows, dtype=np.int64)] for a in shapes)
            ok = np.isfinite(c)
            self.direction = np.where(ok[:, None], d, straight)
            self.corners = np.where(ok, c, 0.0)
            self.dz = np.where(ok, z, straight[:, 2])


class FalconStrategy(CountingStrategy):
    name = "falcon"

    def __init__(self) -> None:
        super().__init__()
        self.zones: ZoneMap | None = None

    def triggers(self, cfg: Config) -> ReplanTriggers:
        """FALCON's FSM (exploration_fsm.cpp): every replan_thresh3, when a tour frontier is
        min_view_finish_fraction covered (after replan_thresh2 on the trajectory), when the
        trajectory has less than replan_thresh1 left; plans cut at radius_far; in flight."""
        fc = cfg.falcon
        return ReplanTriggers(in_flight=True, period_s=fc.replan_thresh3_s, near_end_s=fc.replan_thresh1_s,
                              covered_fraction=fc.min_view_finish_fraction, min_time_s=fc.replan_thresh2_s,
                              truncate_m=fc.radius_far_m, lag_s=fc.replan_duration_s,
                              **near_end_flight(cfg, fc.near_end_before_braking))

    def frontier_settings(self, cfg: Config) -> FrontierConfig:
        """FALCON's frontier finder splits clusters at ``falcon.cluster_size_xy_m`` (2.5 m,
        frontier_finder.yaml cluster_size_xy; FUEL's 2 m is the shared one) and prefers viewpoints
        ``falcon.min_candidate_occupied_clearance_m`` (0.5 m) clear of obstacles, then those looking
        into more unknown space than the mean (``falcon.viewpoint_unknown_cut``, the z-score cut)."""
        return replace(cfg.frontier, split_radius_m=cfg.falcon.cluster_size_xy_m,
                       clear_of_occupied_m=cfg.falcon.min_candidate_occupied_clearance_m,
                       unknown_view_cut=cfg.falcon.viewpoint_unknown_cut,
                       unknown_view_z=cfg.falcon.viewpoint_z_score_cutoff)

    def decide(self, belief: Belief) -> Decision:
        cfg = belief.cfg
        fc = cfg.falcon
        omap = belief.omap
        grid = omap.grid
        rec, fronts = begin_decision(self, belief)
        if not fronts:
            return finish(rec)
        if self.zones is None or belief.map_changes is None:
            self.zones = ZoneMap(grid, int(fc.zone_downsample), fc.cell_size_max_m,
                                 fc.min_zone_samples, fc.min_unknown_share, fc.free_clearance_m,
                                 slice_z_m=grid.origin[2] + fc.slice_height_m if zone_dimension(grid, fc) == 2 else None)
        zm = self.zones
        zm.sync(omap.state.reshape(grid.shape), belief.map_changes)
        pos = np.asarray(belief.pose.xyz, dtype=float)
        R = fc.hybrid_search_radius_m

        # -- coverage-path nodes ------------------------------------------------------------------
        best_vp = np.array([f.viewpoints[0].pos for f in fronts], dtype=float)
        nodes, f_cell, live, comp, graph = self._cp_nodes(zm, best_vp, pos)
        rec.update({"zones": int(len(live)), "cp_nodes": len(nodes),
                    "cp_free": sum(1 for n in nodes if n["kind"] == ZONE_FREE)})

        # -- costs: one search from the drone to every viewpoint and free node ----------------------
        cands = [good_viewpoints(f, fc.top_view_num, fc.max_decay) for f in fronts]
        vp_all = np.array([fronts[k].viewpoints[i].pos for k, c in enumerate(cands) for i in c], dtype=float)
        node_pos = np.array([n["pos"] for n in nodes], dtype=float)
        field = belief.planner.distance_field(omap, pos, max_length_m=R,
                                              targets=np.concatenate([flats_of(grid, vp_all), flats_of(grid, node_pos)]),
                                              escape_radius_m=cfg.planner.escape_radius_m)
        # the drone's paths as FALCON's cost reads them (first segment, corners, climb), or None
        shapes = (path_shapes(field, omap, pos, np.concatenate([vp_all, node_pos]), cfg.vehicle.v_max_mps,
                              cfg.vehicle.a_max_mps2, cfg.planner.escape_radius_m) if fc.path_shape else None)
        cp_cost = self._cp_matrix(zm, graph, comp, nodes, node_pos, pos, field, grid, cfg, belief.velocity,
                                  _DroneTerms(shapes, len(vp_all) + np.arange(len(nodes)), node_pos, pos))
        tour = solve_open_tour(cp_cost, cfg.tsp)
        self.count_tour(tour, rec)
        cp = [a - 1 for a in tour.order]  # node indices along the coverage path
        rec["cp_tour_kinds"] = [int(nodes[i]["kind"]) for i in cp[:_RECORD_CP_KINDS]]

        # -- the local set: the first node's frontiers and the drone's cell's ----------------------
        first = nodes[cp[0]]
        first_cell = tuple(zm.cell_of(first["pos"])[0].tolist())
        if first["kind"] == ZONE_FREE:
            local = list(first["fronts"])
        else:
            local = [k for k in range(len(fronts)) if f_cell[k] == first_cell]
        here_cell = tuple(zm.cell_of(pos)[0].tolist())
        if here_cell != first_cell:
            local += [k for k in range(len(fronts)) if f_cell[k] == here_cell and k not in local]
        starts = np.concatenate([[0], np.cumsum([len(c) for c in cands])]).astype(np.int64)
        vp_len = field.lengths(flats_of(grid, vp_all))
        best_len = vp_len[starts[:-1]]
        local = [k for k in local if math.isfinite(best_len[k])]
        if not local:  # FALCON: the frontier nearest the first node that the drone can reach
            reach = [k for k in range(len(fronts)) if math.isfinite(best_len[k])]
            if not reach:
                self.counters["nearest_fallback"] += 1
                return nearest_anywhere(belief, rec)
            local = [min(reach, key=lambda k: (float(np.linalg.norm(best_vp[k] - first["pos"])), k))]
            self.counters["first_node_without_frontier"] += 1
        # -- SOP: drone -> local frontiers -> the next coverage-path node ---------------------------
        chain = cp[1:]
        searches_before = self.counters["sop_searches"]  # later searches make the drone's field stale
        best_yaw = np.array([f.viewpoints[0].yaw for f in fronts], dtype=float)
        order, deferred, solver = self._local_tour(belief, local, cp, nodes, node_pos, best_vp, best_yaw,
                                                   best_len, cp_cost, _DroneTerms(shapes, starts[local], best_vp[local], pos))
        self.counters[f"sop_{solver}"] += 1
        rec.update({"local_tour_ids": [int(fronts[k].id) for k in order],
                    "deferred_ids": [int(fronts[k].id) for k in deferred],
                    "sop_solver": solver, "sop_end": None if not chain else int(nodes[chain[0]]["kind"])})
        # -- refinement anchored to the next node ---------------------------------------------------
        refined: list[int] = []
        for k in order:
            refined.append(k)
            if len(refined) >= fc.refined_num:
                break
            if np.linalg.norm(best_vp[k] - pos) > fc.refined_radius_m and len(refined) >= 2:
                break
        end_pos = node_pos[chain[0]] if chain else None
        choice = self._refine(belief, fronts, refined, cands, starts, vp_len, vp_all, end_pos, shapes)
        k0 = refined[0]
        i0 = cands[k0][choice[0]]
        f = fronts[k0]
        searches = self.counters["sop_searches"]
        fresh = searches == searches_before and math.isfinite(vp_len[starts[k0] + choice[0]])
        target = viewpoint_target(f, i0, field if fresh else None, grid)  # None: the mission searches
        # FALCON's isFrontierCovered: any frontier, dormant ones too (the ablation: the local tour's)
        target.watch = ([g.cells for g in belief.frontiers.active() if g.id != f.id] if fc.watch_all_frontiers
                        else [fronts[k].cells for k in order if k != k0])
        rec.update({"chosen_id": int(f.id), "refined_ids": [int(fronts[k].id) for k in refined]})
        return Decision(action="go", target=target, record=rec)

    @staticmethod
    def _cp_nodes(zm: ZoneMap, best_vp: np.ndarray, pos: np.ndarray):
        """FALCON's coverage-path nodes (hg.cpp ``updateGridsFrontierInfo``): a node per free zone
        holding frontiers (by best viewpoint), at the mean of their viewpoints snapped into the
        zone; a node at the mean for frontiers of a cell without a free zone; one per unknown zone
        in the graph's part that holds the drone's zone or a free node. Returns (nodes, each
        frontier's cell, the live zones, zone -> graph index, the connectivity graph)."""
        zone_of = assign_frontiers(zm, best_vp)
        f_cell = [tuple(c) for c in zm.cell_of(best_vp).tolist()]
        groups: dict[tuple, list[int]] = {}  # node key -> frontier indices
        for k, z in enumerate(zone_of):
            groups.setdefault(("z", z) if z is not None else ("c", f_cell[k]), []).append(k)
        nodes: list[dict[str, Any]] = []
        for key, ks in groups.items():
            mean = best_vp[ks].mean(axis=0)
            if key[0] == "z":
                nodes.append({"kind": ZONE_FREE, "zone": key[1], "pos": zm.snap(key[1], mean), "fronts": ks})
            else:  # FALCON's cell without a free zone: a node at the viewpoints' mean, no graph search
                nodes.append({"kind": ZONE_FREE, "zone": None, "pos": mean, "fronts": ks})
        live = zm.live()
        comp = np.full(zm.next_label, -1, dtype=np.int64)
        comp[live] = np.arange(len(live))
        e = np.array(list(zm.edges.keys()), dtype=np.int64).reshape(-1, 2)
        w = np.array(list(zm.edges.values()), dtype=float)
        ce = comp[e] if len(e) else e
        ok = (ce >= 0).all(axis=1) if len(e) else np.zeros(0, dtype=bool)
        graph = csr_matrix((np.maximum(w[ok], _MIN_EDGE_M), (ce[ok, 0], ce[ok, 1])), shape=(len(live), len(live)))
        # unknown zones in the graph's part that holds the drone's zone or a free node
        seeds = [int(comp[n["zone"]]) for n in nodes if n["zone"] is not None]
        here_b = zm.block_of(pos)[0]
        here = int(zm.lab[here_b[0], here_b[1], here_b[2]])
        if here > 0:
            seeds.append(int(comp[here]))
        unknown = live[zm.kind[live] == ZONE_UNKNOWN]
        if seeds and unknown.size:
            reach = np.isfinite(dijkstra(graph, directed=False, indices=sorted(set(seeds)), unweighted=True)).any(axis=0)
            for z in unknown[reach[comp[unknown]]]:
                nodes.append({"kind": ZONE_UNKNOWN, "zone": int(z), "pos": zm.centres(np.array([z]))[0], "fronts": []})
        return nodes, f_cell, live, comp, graph

    @staticmethod
    def _cp_matrix(zm: ZoneMap, graph, comp, nodes, node_pos, pos, field, grid, cfg: Config,
                   velocity, drone: _DroneTerms | None = None) -> np.ndarray:
        """FALCON's coverage-path cost matrix, node 0 the drone, free return to it: searched pairs
        in FALCON's seconds (``falcon_path_cost``, no yaw: FALCON passes 0 and 0), the drone's row
        with its velocity (``getAStarCostYaw``); pairs out of reach ``far_cost_m`` + distance."""
        fc, vcfg = cfg.falcon, cfg.vehicle
        n = len(nodes)
        R, far, pen = fc.hybrid_search_radius_m, fc.far_cost_m, fc.unknown_penalty_factor
        drone = drone if drone is not None else _DroneTerms(None, (), node_pos, pos)
        cost = np.zeros((n + 1, n + 1))
        euclid0 = np.linalg.norm(node_pos - pos, axis=1)
        lens = field.lengths(flats_of(grid, node_pos))
        t0 = falcon_path_cost(lens, drone.dz, 0.0, 0.0, vcfg, fc.z_speed_mps,
                              velocity=velocity, direction=drone.direction, corners_s=drone.corners)
        for i, nd in enumerate(nodes):
            if nd["kind"] == ZONE_UNKNOWN:
                cost[0, i + 1] = (far + euclid0[i]) * pen  # the next zone should not be unknown
            elif euclid0[i] <= R and math.isfinite(lens[i]):
                cost[0, i + 1] = max(float(t0[i]), _MIN_COST_S)
            else:
                cost[0, i + 1] = far + euclid0[i]
        cg = [i for i, nd in enumerate(nodes) if nd["zone"] is not None]
        d = np.full((n, n), np.inf)
        if cg:
            ids = [int(comp[nodes[i]["zone"]]) for i in cg]
            dg = dijkstra(graph, directed=False, indices=ids)
            sub = dg[:, ids]
            d[np.ix_(cg, cg)] = sub
        pair_e = np.linalg.norm(node_pos[:, None] - node_pos[None], axis=2)
        kinds = np.array([nd["kind"] for nd in nodes])
        # within the search radius a grid search between the node positions (FALCON's A*), the
        # graph distance beyond it or when the search fails
        free_nodes = [i for i in range(n) if kinds[i] == ZONE_FREE]
        for x, i in enumerate(free_nodes):  # unknown nodes: the graph (their edges are grid paths)
            for j in free_nodes[x + 1:]:
                if pair_e[i, j] <= R:
                    L = zm.path_length(node_pos[i], node_pos[j], through_unknown=False)
                    if math.isfinite(L):
                        d[i, j] = d[j, i] = L
        dz = node_pos[:, None, 2] - node_pos[None, :, 2]
        d = np.where(np.isfinite(d), falcon_path_cost(d, dz, 0.0, 0.0, vcfg, fc.z_speed_mps), far + pair_e)
        unk = (kinds[:, None] == ZONE_UNKNOWN) | (kinds[None, :] == ZONE_UNKNOWN)
        d = np.where(unk, d * pen, d)
        np.fill_diagonal(d, 0.0)
        cost[1:, 1:] = np.maximum(d, 0.0)
        return cost

    def _local_tour(self, belief: Belief, local: list[int], cp: list[int], nodes, node_pos,
                    best_vp, best_yaw, best_len, cp_cost, drone: _DroneTerms) -> tuple[list[int], list[int], str]:
        """The SOP over the local frontiers, ending at the next coverage-path node (cp[1]), in
        FALCON's seconds (``falcon_path_cost``: the viewpoints' yaws, a node's yaw the coverage
        path's direction there, no velocity: em.cpp ``planExploreMotionHGrid``); returns (frontier
        indices before it, frontier indices deferred, solver)."""
        cfg = belief.cfg
        fc, vcfg = cfg.falcon, cfg.vehicle
        R, far, pen = fc.hybrid_search_radius_m, fc.far_cost_m, fc.unknown_penalty_factor
        m = len(local)
        pts = best_vp[local]
        ch = cp[1:] if fc.sop_chain_max_nodes == 0 else cp[1:][: fc.sop_chain_max_nodes]  # 0: all (FALCON)
        ch_pos = node_pos[ch] if ch else np.zeros((0, 3))
        ch_free = np.array([nodes[j]["kind"] == ZONE_FREE for j in ch], dtype=bool)
        # a node's yaw: the coverage path's direction on from it to the next node (into it, for
        # the last node), as FALCON's cp_yaw_dir
        tour_pos = node_pos[cp]
        at = np.arange(1, len(ch) + 1)
        nxt = np.minimum(at + 1, len(cp) - 1)
        heading = tour_pos[nxt] - tour_pos[np.where(at + 1 < len(cp), at, at - 1)]
        yaw_cp = np.arctan2(heading[:, 1], heading[:, 0])
        yaw_to = np.concatenate([best_yaw[local], yaw_cp])
        grid = belief.omap.grid
        best_cost = falcon_path_cost(best_len[local], drone.dz, belief.pose.yaw, best_yaw[local],
                                     vcfg, fc.z_speed_mps,  # FALCON: no velocity here (the ablation: with it)
                                     velocity=belief.velocity if fc.sop_drone_velocity else None,
                                     direction=drone.direction, corners_s=drone.corners)
        # frontier -> frontier and frontier -> chain node lengths: one bounded search per frontier
        ff = np.zeros((m, m))
        fc_len = np.zeros((m, len(ch)))
        tgt_pts = np.concatenate([pts, ch_pos]) if len(ch) else pts
        tgt = flats_of(grid, tgt_pts)
        for a in range(m):
            eu = np.linalg.norm(tgt_pts - pts[a], axis=1)
            near = eu <= R
            L = np.full(len(tgt_pts), np.inf)
            if m > 1 or ch:
                bound = min(R, fc.sop_search_factor * float(eu[near].max(initial=0.0)) + fc.sop_search_slack_m)
                fld = belief.planner.distance_field(belief.omap, pts[a], max_length_m=bound, targets=tgt[near],
                                                    escape_radius_m=belief.cfg.planner.escape_radius_m)
                self.counters["sop_searches"] += 1
                L = fld.lengths(tgt)
            dz = tgt_pts[:, 2] - pts[a, 2]
            corners, climb = 0.0, dz
            if fc.path_shape and np.isfinite(L).any():
                _, corners, climb = path_shapes(fld, belief.omap, pts[a], tgt_pts, vcfg.v_max_mps, vcfg.a_max_mps2,
                                                belief.cfg.planner.escape_radius_m)
                corners, climb = np.where(np.isfinite(L), corners, 0.0), np.where(np.isfinite(L), climb, dz)
            t_known = falcon_path_cost(L, climb, best_yaw[local[a]], yaw_to, vcfg, fc.z_speed_mps, corners_s=corners)
            # unreached within the radius: through unknown space (FALCON's computeCostUnknown, x factor)
            t_unknown = np.where(near, falcon_path_cost(eu, dz, best_yaw[local[a]], yaw_to, vcfg, fc.z_speed_mps) * pen,
                                 far + eu)
            c = np.where(np.isfinite(L), t_known, t_unknown)
            if len(ch):
                fc_len[a] = np.where(ch_free, c[m:], t_unknown[m:])
            ff[a] = c[:m]
        ff = np.minimum(ff, ff.T)
        np.fill_diagonal(ff, 0.0)
        if not ch:  # the coverage path ends here: an open tour over the local frontiers
            cost = np.zeros((m + 1, m + 1))
            cost[0, 1:] = best_cost
            cost[1:, 1:] = ff
            t = solve_open_tour(cost, belief.cfg.tsp)
            return [local[a - 1] for a in t.order], [], t.solver
        # the SOP over the chain: exact up to falcon.sop_exact_max_frontiers, else greedy
        seg = np.array([cp_cost[ch[j] + 1, ch[j + 1] + 1] for j in range(len(ch) - 1)])
        sol = solve_chain_sop(best_cost, ff, fc_len, seg, fc)
        if sol.fallback:
            self.counters["sop_fallbacks"] += 1
        return [local[a] for a in sol.order], [local[a] for a in sol.deferred], sol.solver

    @staticmethod
    def _refine(belief: Belief, fronts, refined: list[int], cands, starts, vp_len, vp_all,
                end_pos, shapes) -> list[int]:
        """FALCON's refineLocalTourHGrid: per refined frontier one of its candidate viewpoints, by a
        layered shortest path from the drone whose last layer leads to the next node, every edge
        in FALCON's seconds (``falcon_path_cost``): the first with the searched length and the
        drone's velocity, the later ones straight (FALCON: A* through unknown space), the last to
        the node without a yaw term (FALCON's there turns to yaw 0 of the world frame: a
        frame-dependent cost, left out). A layer skips the candidates nearer the drone than
        ``falcon.min_candidate_dist_m`` unless that leaves none (getViewpointsInfo). Returns each
        refined frontier's choice as an index into its ``cands``."""
        cfg = belief.cfg
        vcfg, zs, far = cfg.vehicle, cfg.falcon.z_speed_mps, cfg.falcon.far_cost_m
        v = vcfg.v_max_mps
        pos = np.asarray(belief.pose.xyz, dtype=float)
        keep = []
        for k in refined:
            near = np.linalg.norm(vp_all[starts[k]:starts[k + 1]] - pos, axis=1) < cfg.falcon.min_candidate_dist_m
            keep.append(np.flatnonzero(~near) if not near.all() else np.arange(len(near)))
        layers_p = [vp_all[starts[k] + kp] for k, kp in zip(refined, keep, strict=True)]
        layers_y = [np.array([fronts[k].viewpoints[cands[k][i]].yaw for i in kp]) for k, kp in zip(refined, keep, strict=True)]
        k0 = refined[0]
        p0 = layers_p[0]
        drone = _DroneTerms(shapes, starts[k0] + keep[0], p0, pos)
        first = falcon_path_cost(vp_len[starts[k0] + keep[0]], drone.dz, belief.pose.yaw, layers_y[0],
                                 vcfg, zs, velocity=belief.velocity, direction=drone.direction, corners_s=drone.corners)
        if not np.isfinite(first).any():
            first = far + np.linalg.norm(p0 - pos, axis=1) / v
        hops = []
        for a in range(1, len(refined)):
            pa, pb = layers_p[a - 1], layers_p[a]
            d = np.linalg.norm(pa[:, None] - pb[None], axis=2)
            hops.append(falcon_path_cost(d, pb[None, :, 2] - pa[:, None, 2], layers_y[a - 1][:, None],
                                         layers_y[a][None, :], vcfg, zs))
        pl = layers_p[-1]
        last = (falcon_path_cost(np.linalg.norm(pl - end_pos, axis=1), end_pos[2] - pl[:, 2], 0.0, 0.0, vcfg, zs)
                if end_pos is not None else np.zeros(len(pl)))
        choice, _ = layered_path(first, hops, last)
        return [int(kp[c]) for kp, c in zip(keep, choice, strict=True)]

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        if self.zones is not None:
            out["zone_dimension"] = 2 if self.zones.planar else 3
            out["zone_cells_relabelled"] = self.zones.cells_relabelled
            out["zone_edge_searches"] = self.zones.edge_searches
        return out
