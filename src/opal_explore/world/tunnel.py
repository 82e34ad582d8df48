"""A leaky tunnel scan: the point cloud of a tunnel with branches, as a scanner leaves it.

Two tunnels run along x, joined by three cross-cuts, with two dead-end branches; the cloud samples its floor, ceiling and
walls every :data:`SPACING_M`, and its exploration box leaves space outside the walls (and
above the ceiling), as a benchmark cloud in its own task box does. Like a real scan its walls
have gaps: cracks of 5-10 cm across the walls, which the rasteriser closes
(``world/pointcloud.py`` fills gaps up to two voxels, so a 5-10 cm gap of a cloud never stays
open in 0.1 m voxels), and a few holes of 0.44 m in the ceiling that stay open: far too narrow
to fly through (the drone needs more than twice its 0.3 m clearance), wide enough for a
6-connected flood of free space to leak through the thin layer above the ceiling into the
whole box. Deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPACING_M = 0.05  # point spacing on every surface
TUNNEL_HEIGHT_M = 2.2  # floor at z = 0, ceiling at this height
BOX_MARGIN_M = 0.5  # box beyond the tunnels' footprint in x and y
BOX_TOP_M = TUNNEL_HEIGHT_M + 0.2  # box top: a thin layer of space above the ceiling
HOLE_HALF_M = 0.22  # open holes are 0.44 m squares: they stay open in the voxels, too narrow to fly
N_CRACKS = 24  # 5-10 cm cracks across the walls (closed by the rasteriser)
N_HOLES = 6  # open holes in the ceiling


@dataclass
class TunnelCloud:
    points: np.ndarray  # (N, 3) world xyz
    bounds_min: np.ndarray  # (3,)
    bounds_max: np.ndarray  # (3,)
    starts: np.ndarray  # (K, 3)
    holes: np.ndarray  # (H, 3) centres of the open holes (tests)
    cracks: int  # number of 5-10 cm cracks (closed by the rasteriser)


# footprint rectangles (x0, y0, x1, y1), m: two long tunnels joined by three cross-cuts, and
# two dead-end branches; the rock between them (pillars) is hollow in the scan
RECTS = (
    (0.0, 0.0, 26.0, 2.4),  # south tunnel
    (0.0, 7.0, 26.0, 9.2),  # north tunnel
    (4.0, 2.4, 6.2, 7.0),  # cross-cuts
    (12.0, 2.4, 14.2, 7.0),
    (20.0, 2.4, 22.2, 7.0),
    (8.5, 2.4, 10.3, 5.4),  # dead ends
    (16.5, 4.0, 18.3, 7.0),
)


def _footprint(step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.arange(-0.5, 26.5, step) + step / 2
    ys = np.arange(-0.5, 9.7, step) + step / 2
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    inside = np.zeros(xx.shape, dtype=bool)
    for x0, y0, x1, y1 in RECTS:
        inside |= (xx >= x0) & (xx < x1) & (yy >= y0) & (yy < y1)
    return xs, ys, inside


def leaky_tunnel_cloud(seed: int = 0) -> TunnelCloud:
    """The cloud, its box, its start and where its open holes are."""
    rng = np.random.default_rng(seed)
    step = SPACING_M
    xs, ys, inside = _footprint(step)
    pad = np.pad(inside, 1)
    edge = inside & ~(pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:])
    ii, jj = np.nonzero(inside)
    floor = np.column_stack([xs[ii], ys[jj], np.zeros(len(ii))])
    ceiling = np.column_stack([xs[ii], ys[jj], np.full(len(ii), TUNNEL_HEIGHT_M)])
    ei, ej = np.nonzero(edge)
    zs = np.arange(0.0, TUNNEL_HEIGHT_M + 1e-9, step)
    wall = np.column_stack([np.repeat(xs[ei], len(zs)), np.repeat(ys[ej], len(zs)),
                            np.tile(zs, len(ei))])
    # gaps: cracks of 5-10 cm across the walls (full height), a few open holes in the ceiling
    keep = np.ones(len(wall), dtype=bool)
    wall_xy = np.column_stack([xs[ei], ys[ej]])
    for c in rng.choice(len(wall_xy), N_CRACKS, replace=False):
        w = rng.uniform(0.05, 0.10)
        keep &= np.linalg.norm(wall[:, :2] - wall_xy[c], axis=1) > w / 2
    keep_c = np.ones(len(ceiling), dtype=bool)
    holes = []
    for c in rng.choice(len(ceiling), N_HOLES, replace=False):
        keep_c &= np.abs(ceiling[:, :2] - ceiling[c, :2]).max(axis=1) > HOLE_HALF_M
        holes.append(ceiling[c])
    points = np.vstack([floor, ceiling[keep_c], wall[keep]])
    r = np.asarray(RECTS)
    bmin = np.array([r[:, 0].min() - BOX_MARGIN_M, r[:, 1].min() - BOX_MARGIN_M, 0.0])
    bmax = np.array([r[:, 2].max() + BOX_MARGIN_M, r[:, 3].max() + BOX_MARGIN_M, BOX_TOP_M])
    starts = np.array([[1.5, 1.2, 1.1]])
    return TunnelCloud(points, bmin, bmax, starts, np.asarray(holes), N_CRACKS)
