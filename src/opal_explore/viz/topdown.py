"""Top-down and side pictures of a final voxel map with the flown trajectory.

The style is that of the paper's hardware figure ("Representative voxel maps from hardware
runs"): on a dark background, occupied voxels coloured by height with a blue-to-green gradient
(blue closer to the ground), the executed trajectory in orange, the start as a green circle, the
end as a red one, in-place 360° pans as yellow discs and the exploration bounds as a white
rectangle. The map is rasterised into one image (one pixel per voxel column) and drawn with
``imshow``, so a 40 × 40 m map at 0.1 m renders in a fraction of a second.

Drawing uses ``matplotlib.figure.Figure`` with the Agg canvas directly: no pyplot, no global
backend switch, safe in worker processes.
"""

from __future__ import annotations

import io
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LinearSegmentedColormap, Normalize, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.io import atomic_write_bytes

OCCUPIED = 2  # mapping.occupancy state codes: UNKNOWN=0, FREE=1, OCCUPIED=2
FREE = 1

CEILING_SKIP_M = 0.3  # the top of the box is ignored, so that a ceiling does not hide the rooms
FLOOR_BAND_M = 0.2  # occupied voxels this close to the box floor are drawn as "known floor"

BACKGROUND = "#0d1117"
PANEL = "#161b22"
FLOOR_GREY = "#3a3f47"
TEXT = "#d0d4da"
TRACE = "#ff8c1a"
PAN = "#ffd60a"
START = "#2ecc40"
END = "#ff3b30"
BOUNDS = "#ffffff"
HEIGHT_CMAP = LinearSegmentedColormap.from_list(
    "opal_height", ["#1f3fbf", "#1f78d1", "#17a6a6", "#2fc46a", "#8ee04a"])
DPI = 150


@dataclass(frozen=True)
class PixelFrame:
    """Where the plot's data area landed in the written PNG, to place world points in it."""

    xlim: tuple[float, float]  # data range of the horizontal axis, m
    ylim: tuple[float, float]  # data range of the vertical axis, m
    box_px: tuple[float, float, float, float]  # data area (left, top, right, bottom) in pixels
    image_shape: tuple[int, int]  # (rows, cols) of the PNG

    def to_pixel(self, points) -> np.ndarray:
        """(N, 2) ``(row, col)`` float pixel coordinates of (N, 2) data points (e.g. world xy)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))[:, :2]
        left, top, right, bottom = self.box_px
        col = left + (p[:, 0] - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * (right - left)
        row = bottom - (p[:, 1] - self.ylim[0]) / (self.ylim[1] - self.ylim[0]) * (bottom - top)
        return np.stack([row, col], axis=1)


def _points(value, name: str) -> np.ndarray:
    """(N, 3) float array of world points; ``None`` or empty means none."""
    if value is None:
        return np.zeros((0, 3))
    p = np.asarray(value, dtype=float)
    if p.size == 0:
        return np.zeros((0, 3))
    p = np.atleast_2d(p)
    if p.ndim != 2 or p.shape[1] != 3:
        raise OpalInputError(f"{name} must be world points of shape (N, 3), got shape {np.shape(value)}")
    return p


def _height_bands(grid: GridSpec, bounds_min, bounds_max) -> tuple[int, int, float, float]:
    """Voxel index band ``[k_lo, k_hi)`` of walls (above the floor band, below the ceiling cut)
    and its height range in metres, for the colour scale."""
    zc = grid.origin[2] + (np.arange(grid.shape[2]) + 0.5) * grid.resolution
    z_floor = float(bounds_min[2]) + FLOOR_BAND_M
    z_cut = float(bounds_max[2]) - CEILING_SKIP_M
    k_lo = int(np.searchsorted(zc, z_floor, side="left"))
    k_hi = int(np.searchsorted(zc, z_cut, side="right"))
    k_hi = max(k_hi, k_lo)
    return k_lo, k_hi, z_floor, max(z_cut, z_floor + grid.resolution)


def topdown_raster(grid: GridSpec, state, bounds_min, bounds_max) -> tuple[np.ndarray, Normalize]:
    """RGBA image ``(ny, nx, 4)`` (row = y index, for ``origin="lower"``) and the height norm.

    Each xy column gets the colour of its highest occupied voxel in the wall band; columns with
    an occupied floor voxel or any known-free voxel and no wall are dim grey; the rest stays
    transparent (unknown).
    """
    s = grid.shaped(state)
    k_lo, k_hi, z_lo, z_hi = _height_bands(grid, bounds_min, bounds_max)
    norm = Normalize(vmin=z_lo, vmax=z_hi)
    nx, ny, _ = grid.shape
    rgba = np.zeros((nx, ny, 4), dtype=np.float32)

    known = (s[:, :, :k_lo] == OCCUPIED).any(axis=2) | (s == FREE).any(axis=2)
    rgba[known] = to_rgba(FLOOR_GREY)

    band = s[:, :, k_lo:k_hi] == OCCUPIED
    if band.shape[2]:
        wall = band.any(axis=2)
        top_k = k_lo + (band.shape[2] - 1 - np.argmax(band[:, :, ::-1], axis=2))
        top_z = grid.origin[2] + (top_k[wall] + 0.5) * grid.resolution
        rgba[wall] = HEIGHT_CMAP(norm(top_z))
    return np.ascontiguousarray(rgba.transpose(1, 0, 2)), norm


def side_raster(grid: GridSpec, state, bounds_min, bounds_max) -> tuple[np.ndarray, Normalize]:
    """RGBA image ``(nz, nx, 4)`` of the x–z projection (row = z index, for ``origin="lower"``).

    An (x, z) cell is coloured by its height where some voxel along y is occupied, brighter the
    more of them there are (so that walls across the view stand out from a single post).
    Floor-band cells and cells with only known-free voxels are grey; the ceiling cut is skipped.
    """
    s = grid.shaped(state)
    k_lo, k_hi, z_lo, z_hi = _height_bands(grid, bounds_min, bounds_max)
    norm = Normalize(vmin=z_lo, vmax=z_hi)
    nx, _, nz = grid.shape
    rgba = np.zeros((nx, nz, 4), dtype=np.float32)

    occ_count = (s == OCCUPIED).sum(axis=1)  # (nx, nz)
    known = (s == FREE).any(axis=1) | (occ_count > 0)
    known[:, k_hi:] = False
    rgba[known] = to_rgba(FLOOR_GREY)

    if k_hi > k_lo:
        zc = grid.origin[2] + (np.arange(nz) + 0.5) * grid.resolution
        colors = HEIGHT_CMAP(norm(zc))  # (nz, 4)
        wall = occ_count > 0
        wall[:, :k_lo] = False
        wall[:, k_hi:] = False
        shade = np.log1p(occ_count) / max(np.log1p(occ_count[wall]).max(initial=1.0), 1e-9)
        ii, kk = np.nonzero(wall)
        c = colors[kk].copy()
        c[:, :3] *= (0.45 + 0.55 * shade[ii, kk])[:, None]
        rgba[ii, kk] = c
    return np.ascontiguousarray(rgba.transpose(1, 0, 2)), norm


def _style_axes(fig: Figure, ax, title: str, xlabel: str, ylabel: str) -> None:
    fig.patch.set_facecolor(BACKGROUND)
    ax.set_facecolor(PANEL)
    for spine in ax.spines.values():
        spine.set_color("#59606b")
    ax.tick_params(colors=TEXT, labelsize=8)
    ax.set_xlabel(xlabel, color=TEXT, fontsize=9)
    ax.set_ylabel(ylabel, color=TEXT, fontsize=9)
    if title:
        ax.set_title(title, color=TEXT, fontsize=10)


def _draw_overlays(ax, traj: np.ndarray, pans: np.ndarray, start: np.ndarray, end: np.ndarray,
                   axes_idx: tuple[int, int]) -> list:
    """Trajectory, pans, start and end in the given world axes; returns the legend handles."""
    a, b = axes_idx
    handles: list = []
    if len(pans):
        ax.scatter(pans[:, a], pans[:, b], s=90, color=PAN, alpha=0.85, linewidths=0, zorder=3)
        handles.append(Line2D([], [], ls="", marker="o", ms=8, mfc=PAN, mec="none", alpha=0.85,
                              label="360° pan"))
    if len(traj):
        ax.plot(traj[:, a], traj[:, b], color=TRACE, lw=1.6, solid_capstyle="round",
                solid_joinstyle="round", zorder=4)
        handles.insert(0, Line2D([], [], color=TRACE, lw=1.6, label="trajectory"))
    for p, color, label in ((start, START, "start"), (end, END, "end")):
        if len(p):
            ax.scatter(p[:, a], p[:, b], s=70, color=color, edgecolors="white", linewidths=0.8,
                       zorder=5)
            handles.append(Line2D([], [], ls="", marker="o", ms=7.5, mfc=color, mec="white",
                                  mew=0.8, label=label))
    return handles


def _legend(fig: Figure, handles: list, ncol: int, loc: str = "outside lower center",
            anchor: tuple[float, float] | None = None) -> None:
    leg = fig.legend(handles=handles, loc=loc, bbox_to_anchor=anchor, ncol=ncol, fontsize=8,
                     frameon=False, handlelength=1.6, columnspacing=1.2, borderaxespad=0.0)
    for text in leg.get_texts():
        text.set_color(TEXT)


def _limits(lo: float, hi: float, pts: np.ndarray) -> tuple[float, float]:
    if len(pts):
        lo, hi = min(lo, float(pts.min())), max(hi, float(pts.max()))
    pad = 0.03 * max(hi - lo, 1e-6)
    return lo - pad, hi + pad


def _save(fig: Figure, ax, path: str | Path) -> PixelFrame:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor=fig.get_facecolor())
    atomic_write_bytes(path, buf.getvalue())
    # savefig drew the figure at DPI: the axes transform now is the one in the file.
    width, height = fig.canvas.get_width_height()
    (x0, y0), (x1, y1) = ax.transData.transform([(ax.get_xlim()[0], ax.get_ylim()[0]),
                                                 (ax.get_xlim()[1], ax.get_ylim()[1])])
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    return PixelFrame(xlim=(float(xlim[0]), float(xlim[1])), ylim=(float(ylim[0]), float(ylim[1])),
                      box_px=(float(x0), float(height - y1), float(x1), float(height - y0)),
                      image_shape=(int(height), int(width)))


def topdown_png(path: str | Path, grid: GridSpec, state, trajectory_xyz, pan_xyz, start_xyz,
                end_xyz, bounds_min, bounds_max, title: str = "") -> PixelFrame:
    """Write the top-down picture of a final map and flight to ``path`` (PNG).

    ``state``: map states (flat or grid.shape; 0 unknown, 1 free, 2 occupied).
    ``trajectory_xyz`` (N, 3), ``pan_xyz`` (P, 3), ``start_xyz``/``end_xyz`` (3,) or None.
    Returns where the data area landed in the image (tests, overlays).
    """
    bmin = np.asarray(bounds_min, dtype=float)
    bmax = np.asarray(bounds_max, dtype=float)
    traj = _points(trajectory_xyz, "trajectory_xyz")
    pans = _points(pan_xyz, "pan_xyz")
    start = _points(start_xyz, "start_xyz")
    end = _points(end_xyz, "end_xyz")
    image, norm = topdown_raster(grid, state, bmin, bmax)

    xlim = _limits(bmin[0], bmax[0], np.concatenate([traj, pans, start, end])[:, 0])
    ylim = _limits(bmin[1], bmax[1], np.concatenate([traj, pans, start, end])[:, 1])
    # Fixed layout in inches: the map box has the exact aspect of the limits, so equal axis
    # scales need no adjustment at draw time (constrained layout mis-sizes fixed-aspect axes
    # that carry a colour bar).
    aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])
    map_w = 5.6
    map_h = map_w * aspect
    if map_h > 7.5:
        map_w, map_h = 7.5 / aspect, 7.5
    elif map_h < 2.0:
        map_h = 2.0
        map_w = min(2.0 / aspect, 9.0)
        map_h = map_w * aspect
    n_handles = 2 + (len(traj) > 0) + (len(pans) > 0) + (len(start) > 0) + (len(end) > 0)
    ncol = max(1, min(n_handles, int(map_w // 1.35)))
    rows = -(-n_handles // ncol)
    left, gap, bar, right = 0.7, 0.15, 0.14, 0.75
    fig_w = left + map_w + gap + bar + right
    title = textwrap.fill(title, width=max(20, int(fig_w * 11)))  # ~11 characters an inch at 10 pt
    bottom = 0.5 + 0.21 * rows + 0.06
    top = 0.15 + 0.2 * (title.count("\n") + 1) if title else 0.15
    fig_h = bottom + map_h + top
    fig = Figure(figsize=(fig_w, fig_h), dpi=DPI)
    ax = fig.add_axes((left / fig_w, bottom / fig_h, map_w / fig_w, map_h / fig_h))
    bar_h = map_h * (0.8 if map_h > 3 else 1.0)
    cax = fig.add_axes(((left + map_w + gap) / fig_w, (bottom + (map_h - bar_h) / 2) / fig_h,
                        bar / fig_w, bar_h / fig_h))
    _style_axes(fig, ax, title, "x (m)", "y (m)")

    lo, hi = grid.origin_array, grid.upper
    ax.imshow(image, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), interpolation="nearest",
              zorder=1)
    ax.add_patch(Rectangle((bmin[0], bmin[1]), bmax[0] - bmin[0], bmax[1] - bmin[1], fill=False,
                           edgecolor=BOUNDS, lw=1.2, zorder=2))
    handles = _draw_overlays(ax, traj, pans, start, end, (0, 1))
    handles.append(Patch(facecolor=FLOOR_GREY, edgecolor="none", label="known floor / free"))
    handles.append(Patch(facecolor="none", edgecolor=BOUNDS, label="exploration bounds"))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="datalim")
    _legend(fig, handles, ncol=ncol, loc="lower center",
            anchor=((left + map_w / 2) / fig_w, 0.04 / fig_h))
    _colorbar(fig, norm, cax=cax, label="voxel height (m)" if bar_h >= 1.6 else "z (m)")
    return _save(fig, ax, path)


def side_view_png(path: str | Path, grid: GridSpec, state, trajectory_xyz, pan_xyz, start_xyz,
                  end_xyz, bounds_min, bounds_max, title: str = "") -> PixelFrame:
    """Write the x–z side view (projection along y) to ``path`` (PNG).

    As in the paper's side views, z is stretched (unequal axis scales) so that the flight
    heights can be read. Arguments as for :func:`topdown_png`.
    """
    bmin = np.asarray(bounds_min, dtype=float)
    bmax = np.asarray(bounds_max, dtype=float)
    traj = _points(trajectory_xyz, "trajectory_xyz")
    pans = _points(pan_xyz, "pan_xyz")
    start = _points(start_xyz, "start_xyz")
    end = _points(end_xyz, "end_xyz")
    image, norm = side_raster(grid, state, bmin, bmax)

    allp = np.concatenate([traj, pans, start, end])
    fig = Figure(figsize=(7.2, 3.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    _style_axes(fig, ax, title, "x (m)", "z (m)")
    lo, hi = grid.origin_array, grid.upper
    ax.imshow(image, origin="lower", extent=(lo[0], hi[0], lo[2], hi[2]), interpolation="nearest",
              aspect="auto", zorder=1)
    ax.add_patch(Rectangle((bmin[0], bmin[2]), bmax[0] - bmin[0], bmax[2] - bmin[2], fill=False,
                           edgecolor=BOUNDS, lw=1.2, zorder=2))
    handles = _draw_overlays(ax, traj, pans, start, end, (0, 2))
    handles.append(Patch(facecolor=FLOOR_GREY, edgecolor="none", label="known floor / free"))
    handles.append(Patch(facecolor="none", edgecolor=BOUNDS, label="exploration bounds"))
    ax.set_xlim(*_limits(bmin[0], bmax[0], allp[:, 0]))
    ax.set_ylim(*_limits(bmin[2], bmax[2], allp[:, 2]))
    _legend(fig, handles, ncol=4)
    _colorbar(fig, norm, ax=ax)
    return _save(fig, ax, path)


def _colorbar(fig: Figure, norm: Normalize, ax=None, cax=None,
              label: str = "voxel height (m)") -> None:
    """Colour bar of the height scale, beside ``ax`` or in the given ``cax``."""
    sm = ScalarMappable(norm=norm, cmap=HEIGHT_CMAP)
    if cax is not None:
        cb = fig.colorbar(sm, cax=cax)
    else:
        cb = fig.colorbar(sm, ax=ax, pad=0.02, aspect=30)
    cb.set_label(label, color=TEXT, fontsize=9)
    cb.ax.tick_params(colors=TEXT, labelsize=8)
    cb.outline.set_edgecolor("#59606b")


def storey_ranges(reachable: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive voxel z ranges of the storeys: runs of heights with reachable positions, split
    where the count of reachable voxels per height falls below a fifth of its peak (a slab
    crossed only through a stairwell or an atrium)."""
    per_k = reachable.sum(axis=(0, 1))
    if per_k.max() == 0:
        return [(0, reachable.shape[2] - 1)]
    busy = per_k >= 0.2 * per_k.max()
    ranges, k = [], 0
    nz = len(per_k)
    while k < nz:
        if busy[k]:
            k0 = k
            while k + 1 < nz and busy[k + 1]:
                k += 1
            ranges.append((k0, k))
        k += 1
    # each storey's picture spans from the slab below to the slab above
    out = []
    for i, (k0, k1) in enumerate(ranges):
        lo = 0 if i == 0 else (ranges[i - 1][1] + k0) // 2 + 1
        hi = nz - 1 if i == len(ranges) - 1 else (k1 + ranges[i + 1][0]) // 2
        out.append((lo, hi))
    return out


def observable_png(path: str | Path, grid: GridSpec, occupied: np.ndarray, observable: np.ndarray,
                   reachable: np.ndarray, poses: np.ndarray, title: str) -> list[tuple[int, int]]:
    """Top-down picture of an observable set, one panel per storey: observable free space
    (blue), observable surfaces (white), occupied voxels no pose sees (grey), reachable positions
    (green) and the sampled poses (yellow dots). Returns the storeys' z ranges."""
    storeys = storey_ranges(reachable)
    n = len(storeys)
    ext = grid.upper - grid.origin_array
    fig = Figure(figsize=(min(6.0 * n, 18.0), min(12.0, 6.0 * ext[1] / max(ext[0], 1e-9) + 1.5)),
                 layout="constrained")
    fig.set_facecolor(BACKGROUND)
    extent = (grid.origin[0], grid.upper[0], grid.origin[1], grid.upper[1])
    ax = None
    for s, (k0, k1) in enumerate(storeys):
        ax = fig.add_subplot(1, n, s + 1)
        sl = slice(k0, k1 + 1)
        occ = occupied[:, :, sl]
        obs = observable[:, :, sl]
        img = np.zeros((*occupied.shape[:2], 4))
        img[occ.any(axis=2)] = to_rgba(FLOOR_GREY)
        img[(obs & ~occ).any(axis=2)] = to_rgba("#1f6feb")
        img[reachable[:, :, sl].any(axis=2)] = to_rgba("#2ea043")
        walls = (obs & occ).sum(axis=2) > max(1, (k1 - k0) // 3)
        img[walls] = to_rgba("#f0f0f0")
        ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower", extent=extent, interpolation="nearest")
        z0, z1 = grid.origin[2] + k0 * grid.resolution, grid.origin[2] + (k1 + 1) * grid.resolution
        p = np.asarray(poses).reshape(-1, 3)
        p = p[(p[:, 2] >= z0) & (p[:, 2] < z1)]
        ax.plot(p[:, 0], p[:, 1], ".", color=PAN, markersize=2.0)
        _style_axes(fig, ax, f"z {z0:.1f}-{z1:.1f} m: {int(obs.sum())} voxels", "x (m)", "y (m)")
    handles = [Patch(color="#1f6feb", label="observable free"), Patch(color="#f0f0f0", label="observable wall"),
               Patch(color=FLOOR_GREY, label="occupied, not seen"), Patch(color="#2ea043", label="reachable"),
               Line2D([], [], marker=".", linestyle="", color=PAN, label="sampled pose")]
    fig.suptitle(title, color=TEXT, fontsize=9)
    _legend(fig, handles, ncol=5)
    assert ax is not None
    _save(fig, ax, path)
    return storeys
