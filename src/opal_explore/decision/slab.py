"""The map slab of a decision (paper Fig. 3): the belief map in a band around the drone's height
seen from above, with the recent trace, the pose, the candidate frontiers and the tree memory's
decision points. The vision-language selector sends it to the model (``llm_selector.py``); the
rerun views show it too. Pillow only: a picture of the belief, not of the ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opal_explore.grid import GridSpec
from opal_explore.mapping.kernels import FREE, OCCUPIED

_DRAWN_FOR_PX = 480.0  # the markers below are sized for a slab this many pixels wide (opal.slab_px's default): style
SLAB_UNKNOWN = (96, 100, 110)
SLAB_FREE = (255, 255, 255)
SLAB_OCCUPIED = (0, 0, 0)
SLAB_TRACE = (30, 90, 255)
SLAB_POSE = (230, 20, 20)
SLAB_FRONTIER = (255, 215, 0)
SLAB_ACTIVE = (20, 170, 60)
SLAB_EXHAUSTED = (165, 165, 165)


@dataclass(frozen=True)
class SlabView:
    """Which part of the world a slab shows: a square of ``size_m`` centred on ``center`` (xy)."""

    center: tuple[float, float]
    size_m: float
    px: int

    def to_pixel(self, xy) -> np.ndarray:
        """(N, 2) ``(col, row)`` float pixel coordinates of world points (north, +y, up)."""
        p = np.atleast_2d(np.asarray(xy, dtype=float))[:, :2]
        s = self.px / self.size_m
        col = (p[:, 0] - (self.center[0] - self.size_m / 2)) * s
        row = ((self.center[1] + self.size_m / 2) - p[:, 1]) * s
        return np.stack([col, row], axis=1)


def slab_raster(grid: GridSpec, state, view: SlabView, z: float, band_m: float,
                frontier_cells: np.ndarray | None = None) -> np.ndarray:
    """uint8 ``(px, px, 3)``: the map within ``band_m`` of height ``z`` seen from above (occupied
    where any voxel of the band is, else free where any is, else unknown), frontier cells yellow."""
    s = grid.shaped(state)
    nx, ny, nz = grid.shape
    res = grid.resolution
    k0 = int(np.clip(math.floor((z - band_m - grid.origin[2]) / res), 0, nz - 1))
    k1 = int(np.clip(math.floor((z + band_m - grid.origin[2]) / res), 0, nz - 1))
    band = s[:, :, k0:k1 + 1]
    col = np.full((nx, ny), 0, np.uint8)  # 0 unknown, 1 free, 2 occupied, 3 frontier
    col[(band == FREE).any(axis=2)] = 1
    col[(band == OCCUPIED).any(axis=2)] = 2
    if frontier_cells is not None and len(frontier_cells):
        ijk = grid.unflat(np.asarray(frontier_cells, dtype=np.int64))
        on = (ijk[:, 2] >= k0) & (ijk[:, 2] <= k1)
        col[ijk[on, 0], ijk[on, 1]] = 3
    # pixel centres -> voxel columns (nearest), outside the grid unknown
    step = view.size_m / view.px
    xs = view.center[0] - view.size_m / 2 + (np.arange(view.px) + 0.5) * step
    ys = view.center[1] + view.size_m / 2 - (np.arange(view.px) + 0.5) * step
    i = np.floor((xs - grid.origin[0]) / res).astype(np.int64)
    j = np.floor((ys - grid.origin[1]) / res).astype(np.int64)
    inside = (i[None, :] >= 0) & (i[None, :] < nx) & (j[:, None] >= 0) & (j[:, None] < ny)
    cls = np.zeros((view.px, view.px), np.uint8)
    ii, jj = np.broadcast_arrays(np.clip(i, 0, nx - 1)[None, :], np.clip(j, 0, ny - 1)[:, None])
    cls[inside] = col[ii[inside], jj[inside]]
    palette = np.array([SLAB_UNKNOWN, SLAB_FREE, SLAB_OCCUPIED, SLAB_FRONTIER], dtype=np.uint8)
    return palette[cls]


def map_slab(grid: GridSpec, state, pose_xyz, yaw: float, *, size_m: float, px: int, band_m: float,
             trace=None, candidates: dict[int, tuple[np.ndarray, np.ndarray]] | None = None,
             decision_points: list[tuple[np.ndarray, bool]] | None = None) -> tuple[np.ndarray, SlabView]:
    """The map slab of a decision: uint8 ``(px, px, 3)`` and its view.

    Free white, occupied black, unknown grey; the recent trace blue; the pose red (with its
    heading); candidate frontiers yellow (their cells in the band and a label with their id at
    ``a_f``); decision points of the tree memory green (active) or grey (exhausted).
    ``candidates``: ``{id: (a_f, cells)}``; ``decision_points``: ``[(xyz, active)]``.
    """
    from PIL import Image, ImageDraw, ImageFont

    p = np.asarray(pose_xyz, dtype=float)
    view = SlabView((float(p[0]), float(p[1])), float(size_m), int(px))
    cand = candidates or {}
    cells = np.concatenate([np.asarray(c, dtype=np.int64) for _, c in cand.values()]) if cand else None
    img = Image.fromarray(slab_raster(grid, state, view, float(p[2]), band_m, cells))
    draw = ImageDraw.Draw(img)
    scale = px / _DRAWN_FOR_PX
    if trace is not None and len(trace) >= 2:
        pts = [tuple(v) for v in view.to_pixel(np.asarray(trace, dtype=float)).round(1).tolist()]
        draw.line(pts, fill=SLAB_TRACE, width=max(2, round(3 * scale)))
    r_node = max(4, round(7 * scale))
    for xyz, active in decision_points or []:
        c, r = view.to_pixel(xyz)[0]
        draw.ellipse([c - r_node, r - r_node, c + r_node, r + r_node],
                     fill=SLAB_ACTIVE if active else SLAB_EXHAUSTED, outline=(0, 0, 0), width=1)
    font = ImageFont.load_default(size=max(10, round(15 * scale)))
    for fid in sorted(cand):
        a_f = cand[fid][0]
        c, r = view.to_pixel(a_f)[0]
        rr = max(3, round(5 * scale))
        draw.ellipse([c - rr, r - rr, c + rr, r + rr], fill=SLAB_FRONTIER, outline=(0, 0, 0), width=1)
        label = str(int(fid))
        box = draw.textbbox((c + rr + 2, r - rr - 2), label, font=font)
        draw.rectangle([box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 1], fill=SLAB_FRONTIER, outline=(0, 0, 0))
        draw.text((c + rr + 2, r - rr - 2), label, fill=(0, 0, 0), font=font)
    c, r = view.to_pixel(p)[0]
    r_pose = max(5, round(8 * scale))
    tip = (c + 2.2 * r_pose * math.cos(yaw), r - 2.2 * r_pose * math.sin(yaw))
    draw.line([(c, r), tip], fill=SLAB_POSE, width=max(2, round(3 * scale)))
    draw.ellipse([c - r_pose, r - r_pose, c + r_pose, r + r_pose], fill=SLAB_POSE, outline=(0, 0, 0), width=1)
    return np.asarray(img, dtype=np.uint8), view
