"""Incremental frontier clusters with stable ids (FUEL / FALCON frontier finder).

A frontier cell is a FREE voxel with an UNKNOWN 6-neighbour inside the box. After each map
update only the changed box is looked at, never the whole map. The finder keeps the map states
it last saw, so it first finds the voxels of the box whose state really changed (a depth frame
touches its whole frustum but changes few voxels; no change, no work), then:

1. clusters with a cell in the changed voxels' box grown by ``update_margin_m`` that is no
   longer a frontier cell are removed;
2. frontier cells of that grown box not owned by a kept cluster, plus the surviving frontier
   cells of the removed clusters, seed 26-connected region growing; tiny clusters met on the
   way are absorbed (so that a frontier seen piece by piece does not stay in tiny fragments);
3. components under ``min_cluster_cells`` are kept as ``tiny`` (never targets); bigger ones
   whose downsampled cells lie farther than ``split_radius_m`` in xy from their mean are split
   along their first principal axis at the mean, recursively;
4. new clusters get fresh ids (monotonic, never reused) and viewpoints; kept clusters with a
   changed voxel within ring max + height nudge + clearance of their box (nothing farther can
   change their ring candidates or the rays from them) get new viewpoints under the same id,
   so a dormant cluster wakes up when its surroundings become known.

Invariant after every update: each frontier cell of the map is owned by exactly one cluster
(``owner``), so the cluster cells are exactly the frontier cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from opal_explore.config import CameraConfig, FrontierConfig, MapConfig, SensorView
from opal_explore.errors import OpalInputError
from opal_explore.frontiers import kernels
from opal_explore.frontiers.viewpoints import Viewpoint, ViewpointSampler
from opal_explore.grid import GridSpec


@dataclass
class Frontier:
    id: int
    cells: np.ndarray  # sorted int64 flat indices
    average: np.ndarray  # a_f: mean of the cell centres, world xyz (3,)
    viewpoints: list[Viewpoint]  # ranked, best first
    tiny: bool  # under min_cluster_cells: never a target
    bbox: tuple[np.ndarray, np.ndarray]  # inclusive voxel index box (lo, hi) of the cells
    downsampled: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # flat, split/coverage

    @property
    def dormant(self) -> bool:
        """No viewpoint sees enough of it (yet)."""
        return not self.viewpoints

    @property
    def n_cells(self) -> int:
        return int(self.cells.size)


def downsample_cells(grid: GridSpec, cells: np.ndarray, factor: int) -> np.ndarray:
    """One cell per ``factor``³ block of the grid: the member nearest the block's centroid
    (a real frontier cell, so that rays to it end in free space). Sorted flat indices."""
    cells = np.ascontiguousarray(cells, dtype=np.int64)
    if factor <= 1 or cells.size == 0:
        return np.sort(cells)
    nx, ny, nz = grid.shape
    return kernels.downsample_flat(cells, nx, ny, nz, int(factor))


def _overlap(lo_a, hi_a, lo_b, hi_b) -> bool:
    """Whether two inclusive voxel boxes intersect."""
    return all(lo_a[a] <= hi_b[a] and lo_b[a] <= hi_a[a] for a in range(3))


class FrontierFinder:
    """The long-lived frontier set of one map; see the module docstring for the update."""

    def __init__(self, grid: GridSpec, frontier_cfg: FrontierConfig, camera_cfg: CameraConfig,
                 map_cfg: MapConfig, view: SensorView | None = None):
        _validate(frontier_cfg)
        self.grid = grid
        self.cfg = frontier_cfg
        res = grid.resolution
        nudge_vox = int(math.ceil(map_cfg.clearance_m / res - 1e-9)) + 1
        self.sampler = ViewpointSampler(grid, frontier_cfg, camera_cfg, nudge_vox, view)  # view: the sensor's field
        self.margin_vox = max(1, int(math.ceil(frontier_cfg.update_margin_m / res - 1e-9)))
        # a change farther than this from a cluster's box can touch neither its ring candidates
        # (ring max + height nudge + clearance ball) nor the rays from them to its cells
        self.refresh_vox = int(math.ceil((frontier_cfg.viewpoint_ring_max_m + map_cfg.clearance_m) / res)) \
            + 2 * nudge_vox
        self.owner = np.full(grid.size, -1, dtype=np.int32)
        self._mark = np.full(grid.size, -1, dtype=np.int32)  # scratch of the region growing
        self._seen = np.zeros(grid.size, dtype=np.uint8)  # map states as of the last update
        # by id: 1 = tiny cluster (absorbable); 1024 ids to start with, doubled when full (memory only)
        self._tiny_flag = np.zeros(1024, dtype=np.uint8)
        self._clusters: dict[int, Frontier] = {}  # insertion order = id order
        self._next_id = 0

    # ---- queries -------------------------------------------------------------------------

    def active(self) -> list[Frontier]:
        """Non-tiny clusters (dormant ones included), by id."""
        return [f for f in self._clusters.values() if not f.tiny]

    def all(self) -> list[Frontier]:
        """Every cluster, tiny ones included, by id."""
        return list(self._clusters.values())

    def get(self, frontier_id: int) -> Frontier | None:
        return self._clusters.get(int(frontier_id))

    def is_frontier_flat(self, flat) -> np.ndarray:
        """Whether each flat index is a frontier cell as of the last update."""
        return self.owner[np.asarray(flat, dtype=np.int64)] >= 0

    def frontier_fraction_left(self, cells) -> float:
        """Share of ``cells`` that are still frontier cells (0.0 for no cells)."""
        cells = np.asarray(cells, dtype=np.int64)
        if cells.size == 0:
            return 0.0
        return float(np.count_nonzero(self.owner[cells] >= 0)) / cells.size

    def overlapping_ids(self, cells) -> set[int]:
        """Ids of the current non-tiny clusters owning any of ``cells``."""
        owners = np.unique(self.owner[np.asarray(cells, dtype=np.int64)])
        return {int(o) for o in owners if o >= 0 and not self._clusters[int(o)].tiny}

    # ---- update --------------------------------------------------------------------------

    def update(self, omap, box_lo, box_hi) -> tuple[list[int], list[int]]:
        """Bring the clusters up to date after the map changed inside the inclusive voxel box
        ``box_lo..box_hi`` (an ``Update``'s box; None = no change). Returns (removed ids, added ids)."""
        box = self._clip_box(box_lo, box_hi)
        if omap.state.size != self.grid.size:
            raise OpalInputError(f"frontier update: map has {omap.state.size} voxels, grid has {self.grid.size}")
        if box is None:
            return [], []
        lo, hi = box
        nx, ny, nz = self.grid.shape
        state = omap.state
        changed = kernels.sync_changes(state, self._seen, nx, ny, nz, lo, hi)
        if changed.size == 0:
            return [], []  # voxels were touched but none changed state: nothing can have changed
        changed_idx = self.grid.unflat(changed)
        shape_hi = np.asarray(self.grid.shape, dtype=np.int64) - 1
        g_lo = np.maximum(changed_idx.min(axis=0) - self.margin_vox, 0)
        g_hi = np.minimum(changed_idx.max(axis=0) + self.margin_vox, shape_hi)

        removed: list[int] = []
        reseed: list[np.ndarray] = []
        for f in list(self._clusters.values()):
            if _overlap(f.bbox[0], f.bbox[1], g_lo, g_hi):
                still = kernels.is_frontier_flat(state, nx, ny, nz, f.cells)
                if not still.all():
                    self._remove(f)
                    removed.append(f.id)
                    reseed.append(f.cells[still])
        seeds = kernels.unowned_frontier_cells_in_box(state, self.owner, nx, ny, nz, g_lo, g_hi)
        if reseed:
            seeds = np.concatenate([seeds, *reseed])

        added: list[int] = []
        for piece in self._cluster(state, seeds, removed):
            added.append(self._add(omap, piece))

        fresh = set(added)
        for f in self._clusters.values():
            if f.tiny or f.id in fresh:
                continue
            near_lo, near_hi = f.bbox[0] - self.refresh_vox, f.bbox[1] + self.refresh_vox
            if _overlap(near_lo, near_hi, g_lo, g_hi) and kernels.any_in_box(changed_idx, near_lo, near_hi):
                f.viewpoints = self.sampler.viewpoints(omap, f.average, f.downsampled)
        return removed, added

    # ---- internals -----------------------------------------------------------------------

    def _clip_box(self, box_lo, box_hi) -> tuple[np.ndarray, np.ndarray] | None:
        if box_lo is None or box_hi is None:
            return None
        lo = np.asarray(box_lo, dtype=np.int64).ravel()
        hi = np.asarray(box_hi, dtype=np.int64).ravel()
        if lo.size != 3 or hi.size != 3:
            raise OpalInputError(f"frontier update: box corners must be 3 voxel indices, got {box_lo!r}, {box_hi!r}")
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, np.asarray(self.grid.shape, dtype=np.int64) - 1)
        if np.any(lo > hi):
            return None
        return lo, hi

    def _cluster(self, state, seeds: np.ndarray, removed: list[int]) -> list[np.ndarray]:
        """26-connected components grown from ``seeds`` (absorbing tiny clusters met, whose ids
        go to ``removed``), split when too wide; sorted flat cell arrays."""
        nx, ny, nz = self.grid.shape
        all_cells, all_labels = [], []
        label = 0
        while seeds.size:
            cells, labels, touched, label = kernels.grow_components(
                state, self.owner, self._tiny_flag, nx, ny, nz, seeds, self._mark, label)
            all_cells.append(cells)
            all_labels.append(labels)
            more = []
            for tid in touched.tolist():
                f = self._clusters[tid]
                self._remove(f)
                removed.append(tid)
                more.append(f.cells[self._mark[f.cells] < 0])  # parts not reached (split pieces)
            seeds = np.concatenate(more) if more else np.zeros(0, np.int64)
        if not all_cells:
            return []
        cells = np.concatenate(all_cells)
        labels = np.concatenate(all_labels)
        self._mark[cells] = -1
        order = np.argsort(labels, kind="stable")
        cells, labels = cells[order], labels[order]
        cuts = np.flatnonzero(np.diff(labels)) + 1
        pieces: list[np.ndarray] = []
        for comp in np.split(cells, cuts):
            comp = np.sort(comp)
            if comp.size < self.cfg.min_cluster_cells:
                pieces.append(comp)
            else:
                pieces.extend(self._split(comp))
        return pieces

    def _split(self, cells: np.ndarray) -> list[np.ndarray]:
        """Split along the first principal axis (xy) at the mean while downsampled cells lie
        farther than split_radius_m from the mean in xy (FUEL's splitHorizontally)."""
        out: list[np.ndarray] = []
        stack = [cells]
        r2 = self.cfg.split_radius_m ** 2
        while stack:
            c = stack.pop()
            xy = self.grid.center_of(self.grid.unflat(c))[:, :2]
            mean = xy.mean(axis=0)
            ds = downsample_cells(self.grid, c, self.cfg.downsample)
            d = self.grid.center_of(self.grid.unflat(ds))[:, :2] - mean
            if c.size < 2 or np.max(np.sum(d * d, axis=1)) <= r2:
                out.append(c)
                continue
            w, v = np.linalg.eigh(d.T @ d / len(d))
            side = (xy - mean) @ v[:, np.argmax(w)] >= 0.0
            a, b = c[side], c[~side]
            if a.size == 0 or b.size == 0:
                out.append(c)
                continue
            stack.extend((b, a))
        return out

    def _add(self, omap, cells: np.ndarray) -> int:
        fid = self._next_id
        self._next_id += 1
        if fid >= self._tiny_flag.size:
            grown = np.zeros(2 * self._tiny_flag.size, dtype=np.uint8)
            grown[: self._tiny_flag.size] = self._tiny_flag
            self._tiny_flag = grown
        idx = self.grid.unflat(cells)
        average = self.grid.center_of(idx).mean(axis=0)
        tiny = cells.size < self.cfg.min_cluster_cells
        ds = downsample_cells(self.grid, cells, self.cfg.downsample)
        vps = [] if tiny else self.sampler.viewpoints(omap, average, ds)
        self._clusters[fid] = Frontier(fid, cells, average, vps, tiny, (idx.min(axis=0), idx.max(axis=0)), ds)
        self._tiny_flag[fid] = 1 if tiny else 0
        self.owner[cells] = fid
        return fid

    def _remove(self, f: Frontier) -> None:
        self.owner[f.cells] = -1
        self._tiny_flag[f.id] = 0
        del self._clusters[f.id]


def _validate(cfg: FrontierConfig) -> None:
    """Reject frontier settings the finder cannot work with, naming the setting."""
    checks = [
        ("min_cluster_cells", cfg.min_cluster_cells >= 1, "must be at least 1"),
        ("split_radius_m", cfg.split_radius_m > 0, "must be positive"),
        ("downsample", cfg.downsample >= 1, "must be at least 1"),
        ("viewpoint_rings", cfg.viewpoint_rings >= 1, "must be at least 1"),
        ("viewpoint_ring_min_m", 0 < cfg.viewpoint_ring_min_m <= cfg.viewpoint_ring_max_m,
         "must be positive and at most viewpoint_ring_max_m"),
        ("viewpoint_angle_step_deg", 0 < cfg.viewpoint_angle_step_deg <= 360, "must lie in (0, 360]"),
        ("min_viewpoint_coverage", cfg.min_viewpoint_coverage >= 0, "must not be negative"),
        ("max_viewpoints", cfg.max_viewpoints >= 1, "must be at least 1"),
        ("update_margin_m", cfg.update_margin_m >= 0, "must not be negative"),
    ]
    for name, ok, why in checks:
        if not ok:
            raise OpalInputError(f"setting frontier.{name} {why}, got {getattr(cfg, name)!r}")
