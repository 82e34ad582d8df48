"""The heavy entities, sent as they change: the belief map in column tiles (ceilings held back),
frontier cells in tiles re-sent by cluster id, the executed trace in strips."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from opal_explore.config import ViewConfig
from opal_explore.viz.rerun_log.entities import (
    CEILING,
    CEILING_GAP_M,
    FREE_STATE,
    FRONTIERS,
    MAP,
    OCCUPIED_STATE,
    TRACE,
    TRACE_RGB,
    height_colors,
    id_colors_packed,
    packed,
)
from opal_explore.viz.rerun_log.records import log_viewpoints
from opal_explore.viz.rerun_log.stream import require_rerun

if TYPE_CHECKING:
    from opal_explore.grid import GridSpec


def _tiles_of(ij: np.ndarray, tile: int) -> np.ndarray:
    """Unique (T, 2) column-tile indices of voxel xy indices ``ij`` (N, 2)."""
    return np.unique(np.asarray(ij, dtype=np.int64).reshape(-1, 2) // tile, axis=0)


class MapTiles:
    """The belief map's occupied voxels in rerun, as one point cloud per ``TILE``-voxel column
    tile (world/map/occupied/<i>_<j>): each log compares the map only inside the box of what
    changed since the last log (the mission's change boxes, ``Mission.changed_box_since``) and
    sends only the tiles whose occupancy changed, so a log costs what changed, not the grid.
    Ceiling voxels (world/map/ceiling/<i>_<j>, hidden in the default view) are left out of the
    tiles and sent only when asked (``ceiling=True``: at decisions and at the end)."""

    TILE = ViewConfig.map_tile_voxels  # voxels a side (2.4 m at 0.1 m)

    def __init__(self, grid: GridSpec) -> None:
        self.grid = grid
        self._last = np.zeros(grid.shape, dtype=bool)
        z = grid.origin[2] + (np.arange(grid.shape[2]) + 0.5) * grid.resolution
        self._layer_colors = packed(height_colors(z, grid.origin[2], float(grid.upper[2])))
        self._below = max(1, int(round(CEILING_GAP_M / grid.resolution)))
        self._ceilings: dict[tuple[int, int], np.ndarray] = {}  # tiles whose ceiling is not sent yet

    def window(self, state: np.ndarray, box: tuple[np.ndarray, np.ndarray] | None):
        """A copy of the tile-aligned columns of ``state`` that hold ``box`` (clipped to the grid):
        ``(box, xy offset, window)`` for :meth:`log` to read later (from another thread), or
        None when nothing changed."""
        if box is None:
            return None
        g, t = self.grid, self.TILE
        lo = np.maximum(np.asarray(box[0], np.int64), 0)
        hi = np.minimum(np.asarray(box[1], np.int64), np.asarray(g.shape) - 1)
        if np.any(hi < lo):
            return None
        a0 = (lo[:2] // t) * t
        a1 = np.minimum((hi[:2] // t + 1) * t, np.asarray(g.shape[:2]))
        s3 = np.asarray(state).reshape(g.shape)
        return (lo, hi), a0, s3[a0[0]:a1[0], a0[1]:a1[1], :].copy()

    def log(self, rec, state: np.ndarray, box: tuple[np.ndarray, np.ndarray] | None = None,
            *, whole: bool = False, ceiling: bool = False, offset=(0, 0)) -> int:
        """Log the tiles whose occupancy changed inside the inclusive voxel ``box`` (None and not
        ``whole``: nothing changed; ``whole``: compare the whole grid), and with ``ceiling`` the
        ceilings not sent yet. ``state`` is the whole belief (flat or grid-shaped) or a
        :meth:`window` of it whose xy origin is ``offset``. Returns how many map tiles were sent."""
        g, t = self.grid, self.TILE
        off = np.asarray(offset, np.int64)
        s3 = np.asarray(state).reshape(g.shape) if np.ndim(state) == 1 else np.asarray(state)
        n = 0
        if box is not None or whole:
            if whole:
                lo, hi = np.zeros(3, np.int64), np.asarray(g.shape, np.int64) - 1
            else:
                lo = np.maximum(np.asarray(box[0], np.int64), 0)
                hi = np.minimum(np.asarray(box[1], np.int64), np.asarray(g.shape) - 1)
            if np.all(hi >= lo):
                sub = tuple(slice(int(a), int(b) + 1) for a, b in zip(lo, hi, strict=True))
                win = (slice(sub[0].start - off[0], sub[0].stop - off[0]),
                       slice(sub[1].start - off[1], sub[1].stop - off[1]), sub[2])
                occ = s3[win] == OCCUPIED_STATE
                changed = (occ != self._last[sub]).any(axis=2)
                if changed.any():
                    self._last[sub] = occ
                    rr = require_rerun()
                    for a, b in _tiles_of(np.argwhere(changed) + lo[:2], t):
                        self._log_tile(rec, rr, s3, int(a), int(b), off)
                        n += 1
        if ceiling and self._ceilings:
            rr = require_rerun()
            for (a, b), ceil in self._ceilings.items():
                self._send(rec, rr, f"{CEILING}/{a}_{b}", ceil, a, b)
            self._ceilings.clear()
        return n

    def _log_tile(self, rec, rr, s3: np.ndarray, a: int, b: int, off: np.ndarray) -> None:
        t, below = self.TILE, self._below
        sl = (slice(a * t, (a + 1) * t), slice(b * t, (b + 1) * t))
        block = self._last[sl]
        # the ceiling: an occupied voxel with free space under it, still free a metre lower
        ceil = np.zeros_like(block)
        fb = s3[a * t - off[0]:(a + 1) * t - off[0], b * t - off[1]:(b + 1) * t - off[1]] == FREE_STATE
        ceil[:, :, below:] = block[:, :, below:] & fb[:, :, below - 1:-1] & fb[:, :, :-below]
        self._send(rec, rr, f"{MAP}/{a}_{b}", block & ~ceil, a, b)
        self._ceilings[(a, b)] = ceil

    def _send(self, rec, rr, path: str, mask: np.ndarray, a: int, b: int) -> None:
        g, t = self.grid, self.TILE
        i, j, k = np.nonzero(mask)
        xyz = g.origin_array + (np.stack([i + a * t, j + b * t, k], axis=1) + 0.5) * g.resolution
        # from_fields: the arrays are already typed, rerun's validation would only copy them
        rec.log(path, rr.Points3D.from_fields(positions=xyz.astype(np.float32), colors=self._layer_colors[k],
                                              radii=np.float32(0.5 * g.resolution)))


def log_map(rec, grid: GridSpec, state: np.ndarray) -> None:
    """All occupied voxels of a belief ``state`` (flat or grid-shaped), tile by tile."""
    MapTiles(grid).log(rec, state, whole=True, ceiling=True)


class FrontierTiles:
    """Frontier cells in rerun, coloured by cluster id (class id = frontier id), one point cloud
    per column tile (world/frontiers/<i>_<j>). Cluster ids are stable (a cluster that changed
    gets a new id), so a log finds what changed from the ids alone and re-sends only the tiles
    of the clusters that appeared or vanished; the best viewpoints when any changed."""

    TILE = ViewConfig.frontier_tile_factor * MapTiles.TILE  # a change re-sends its clusters' tiles: fewer, larger ones cost less

    def __init__(self, grid: GridSpec) -> None:
        self.grid = grid
        self._tiles: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id -> (its cells, its tiles)
        self._viewpoints: tuple = ()

    @staticmethod
    def snapshot(frontiers: list) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
        """(id, cells, best viewpoint position or None) of the finder's clusters: what
        :meth:`log` reads, safe to read later (a cluster's cells never change; its viewpoints may)."""
        return [(f.id, f.cells, np.array(f.viewpoints[0].pos) if f.viewpoints else None)
                for f in frontiers if f.n_cells]

    def log(self, rec, frontiers: list) -> int:
        """Log the changed tiles of the clusters (a :meth:`snapshot`); returns how many tiles."""
        rr = require_rerun()
        g, t = self.grid, self.TILE
        now = {i: (cells, vp) for i, cells, vp in frontiers}
        gone = [i for i, (cells, _) in self._tiles.items() if i not in now or now[i][0] is not cells]
        new = [i for i in now if i not in self._tiles or self._tiles[i][0] is not now[i][0]]
        touched = [self._tiles.pop(i)[1] for i in gone]
        for i in new:
            tiles = _tiles_of(g.unflat(now[i][0])[:, :2], t)
            self._tiles[i] = (now[i][0], tiles)
            touched.append(tiles)
        n = 0
        if touched:
            keys = np.unique(np.concatenate(touched), axis=0)
            code = keys[:, 0] * 1_000_003 + keys[:, 1]
            owners = [i for i, (_, tl) in self._tiles.items()
                      if np.isin(tl[:, 0] * 1_000_003 + tl[:, 1], code).any()]
            cells = np.concatenate([now[i][0] for i in owners]) if owners else np.zeros(0, np.int64)
            ids = np.concatenate([np.full(len(now[i][0]), i, np.int64) for i in owners]) \
                if owners else np.zeros(0, np.int64)
            ijk = g.unflat(cells)
            cell_code = (ijk[:, 0] // t) * 1_000_003 + ijk[:, 1] // t
            order = np.argsort(cell_code, kind="stable")
            cell_code, ijk, ids = cell_code[order], ijk[order], ids[order]
            for (a, b), c in zip(keys, code, strict=True):
                s0, s1 = np.searchsorted(cell_code, [c, c + 1])
                xyz = (g.origin_array + (ijk[s0:s1] + 0.5) * g.resolution).astype(np.float32)
                rec.log(f"{FRONTIERS}/{a}_{b}", rr.Points3D.from_fields(
                    positions=xyz, colors=id_colors_packed(ids[s0:s1]), class_ids=ids[s0:s1].astype(np.uint16),
                    radii=np.float32(0.35 * g.resolution)))
            n = len(keys)
        vps = tuple((i, tuple(np.round(vp, 3))) for i, (_, vp) in now.items() if vp is not None)
        if vps != self._viewpoints:
            self._viewpoints = vps
            log_viewpoints(rec, [i for i, _ in vps], [p for _, p in vps])
        return n


class TraceLog:
    """The executed trace as line strips of at most ``CHUNK`` frames (world/trace/<k>): a log
    sends the points added to the last strip, never the whole trace again."""

    CHUNK = ViewConfig.trace_strip_frames

    def __init__(self) -> None:
        self._xyz = np.zeros((0, 3), np.float32)  # the current strip's points
        self._chunk = 0
        self._sent = 0  # points of the current strip already logged

    def add(self, xyz: np.ndarray) -> None:
        self._xyz = np.concatenate([self._xyz, np.asarray(xyz, dtype=np.float32).reshape(-1, 3)])

    def log(self, rec) -> None:
        rr = require_rerun()
        while len(self._xyz) > self._sent:
            strip = self._xyz[: self.CHUNK + 1]  # + 1: the next strip starts at this one's end
            if len(strip) >= 2:
                rec.log(f"{TRACE}/{self._chunk}", rr.LineStrips3D(
                    [strip], colors=packed([TRACE_RGB]), radii=np.float32(0.025)))
            if len(self._xyz) <= self.CHUNK + 1:
                self._sent = len(self._xyz)
                break
            self._xyz = self._xyz[self.CHUNK:]
            self._chunk += 1
            self._sent = 0
