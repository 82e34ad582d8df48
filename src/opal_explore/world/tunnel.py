"""A leaky tunnel scan: the point cloud of a tunnel with branches, as a scanner leaves it.

Two tunnels run along x, joined by three cross-cuts, with two dead-end branches; the cloud samples its floor, ceiling and
walls every :data:`SPACING_M`, and its exploration box leaves space outside the walls (and
above the ceiling), as a benchmark cloud in its own task box does. Like a real scan it has
gaps, all far too narrow to fly through (the drone needs more than twice its 0.3 m clearance)
and wide enough for a 6-connected flood of free space to leak through:

- cracks across the walls, floor to ceiling: a cut of width w (5-10 cm) removes every wall
  point within w/2 of its centre line. A cut is centred on a 0.1 m cell of the box (the default
  voxel), midway between that cell's two wall points, on a straight stretch of wall, so it
  removes those two points: 10 cm of missing surface, which empties one voxel column at the
  default resolution. (A gap narrower than a voxel cannot empty one: a voxel that holds a point
  is occupied. The cloud is dense, 2 points per voxel edge, so the rasteriser keeps each point
  in its own voxel and closes nothing, ``world/pointcloud.py``.) Cracks are cut in the outer
  walls only, with the box's margin behind them: cut into the hollow pillars they let the
  camera count hollow rock through 10 cm slits (docs/decisions.md).
- a few 0.44 m holes in the ceiling, under a thin layer of box above it.

Deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPACING_M = 0.05  # point spacing on every surface
TUNNEL_HEIGHT_M = 2.2  # floor at z = 0, ceiling at this height
BOX_MARGIN_M = 0.5  # box beyond the tunnels' footprint in x and y
BOX_TOP_M = TUNNEL_HEIGHT_M + 0.2  # box top: a thin layer of space above the ceiling
HOLE_HALF_M = 0.22  # open holes are 0.44 m squares: they stay open in the voxels, too narrow to fly
N_CRACKS = 24  # 5-10 cm cracks across the walls, each emptying one 0.1 m voxel column
CRACK_CELL_M = 0.1  # cracks are centred on the box's cells of this size (the default voxel)
CRACK_MIN_GAP_M = 1.0  # crack centres at least this far apart
N_HOLES = 6  # open holes in the ceiling


@dataclass
class TunnelCloud:
    points: np.ndarray  # (N, 3) world xyz
    bounds_min: np.ndarray  # (3,)
    bounds_max: np.ndarray  # (3,)
    starts: np.ndarray  # (K, 3)
    holes: np.ndarray  # (H, 3) centres of the open ceiling holes (tests)
    cracks: np.ndarray  # (C, 2) xy centres of the wall cracks (tests)
    crack_widths: np.ndarray  # (C,) their cut widths, m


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
    centres = _crack_candidates(xs, ys, inside, edge, step)
    cracks: list[np.ndarray] = []
    widths: list[float] = []
    for c in rng.permutation(len(centres)):
        if len(cracks) == N_CRACKS:
            break
        if cracks and np.min(np.linalg.norm(np.asarray(cracks) - centres[c], axis=1)) < CRACK_MIN_GAP_M:
            continue
        w = float(rng.uniform(0.05, 0.10))
        keep &= np.linalg.norm(wall[:, :2] - centres[c], axis=1) > w / 2 + 1e-9
        cracks.append(centres[c])
        widths.append(w)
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
    return TunnelCloud(points, bmin, bmax, starts, np.asarray(holes), np.asarray(cracks), np.asarray(widths))


def _crack_candidates(xs: np.ndarray, ys: np.ndarray, inside: np.ndarray, edge: np.ndarray,
                      step: float) -> np.ndarray:
    """xy centres (N, 2) where a crack may go: midway between two neighbouring wall points that
    share a ``CRACK_CELL_M`` cell of the box, on a straight stretch of outer wall (those two and
    their neighbours along the wall each have exactly one outside 4-neighbour, and it lies in the
    box's margin beyond the tunnels' footprint rectangle)."""
    pad = np.pad(inside, 1)
    n_out = 4 - (pad[:-2, 1:-1].astype(int) + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:])
    r = np.asarray(RECTS)
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    beyond = (xx < r[:, 0].min()) | (xx > r[:, 2].max()) | (yy < r[:, 1].min()) | (yy > r[:, 3].max())
    pb = np.pad(beyond, 1)
    near_margin = pb[:-2, 1:-1] | pb[2:, 1:-1] | pb[1:-1, :-2] | pb[1:-1, 2:]
    straight = edge & (n_out == 1) & near_margin
    per_cell = int(round(CRACK_CELL_M / step))  # wall points per cell along the wall (2)
    # xs[0] - step / 2 and ys[0] - step / 2 are the box's lower corner: point 0 starts a cell
    out = []
    for axis, coords in ((0, xs), (1, ys)):
        s = straight if axis == 0 else straight.T
        for i in range(per_cell, s.shape[0] - 2 * per_cell, per_cell):  # the cell's first point
            run = s[i - 1:i + per_cell + 1]  # the cell's points and one more on each side
            for j in np.flatnonzero(run.all(axis=0)):
                a = 0.5 * (coords[i] + coords[i + per_cell - 1])
                b = ys[j] if axis == 0 else xs[j]
                out.append((a, b) if axis == 0 else (b, a))
    return np.asarray(out, dtype=float)
