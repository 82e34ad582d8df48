"""The entity tree and the look of a run in rerun: entity paths, timelines, colours, the default
blueprint and the static setup (shared by the live logger and the replay)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from opal_explore.config import ViewConfig
from opal_explore.viz.rerun_log.stream import require_rerun

if TYPE_CHECKING:
    from opal_explore.grid import GridSpec

SIM_TIME = "sim_time"
TRAVELLED = "travelled_cm"

MAP = "world/map/occupied"
CEILING = "world/map/ceiling"  # hidden in the default 3D view: it would hide the inside
CEILING_GAP_M = ViewConfig.ceiling_gap_m  # a ceiling voxel has free space under it down to this depth
FRONTIERS = "world/frontiers"
VIEWPOINTS = "world/viewpoints"
DRONE = "world/drone"
CAMERA = "world/drone/camera"
TRACE = "world/trace"
PLAN = "world/plan"
PANS = "world/pans"
VICINITY = "world/decision/vicinity"
CANDIDATES = "world/decision/candidates"
CHOSEN = "world/decision/chosen"
DECISION_FRONTIERS = "world/decision/frontiers"
SCENE = "world/scene"
DECISIONS = "decisions"
SLAB = "slab"
COVERAGE = "plots/coverage"

RGB_EVERY = ViewConfig.rgb_every_logs  # an RGB frame (a second ray cast) at every this many heavy logs
POSE_BATCH = ViewConfig.pose_batch_frames  # poses and coverage go out in columns of this many frames (and at decisions)
TRACE_RGB = (250, 250, 250)  # white on the viewer's dark background
PLAN_RGB = (40, 220, 255)
OCCUPIED_STATE = 2  # mapping.kernels.OCCUPIED (imported lazily below would pull numba in)
FREE_STATE = 1


# -- colours ----------------------------------------------------------------------------------

MAP_LOW_RGB = (95, 105, 125)  # occupied voxels at the floor: slate ...
MAP_HIGH_RGB = (226, 224, 212)  # ... to a pale stone at the top: muted, so that the saturated
# frontier hues, the trace, the plan and the decision markers stand out against the map


def height_colors(z: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """uint8 (N, 3) colours of heights z over [z_lo, z_hi], slate (low) to pale stone (high)."""
    t = np.clip((np.asarray(z, dtype=np.float64) - z_lo) / max(z_hi - z_lo, 1e-6), 0.0, 1.0)[:, None]
    lo, hi = np.asarray(MAP_LOW_RGB, np.float64), np.asarray(MAP_HIGH_RGB, np.float64)
    return np.rint(lo + t * (hi - lo)).astype(np.uint8)


def _palette(n: int = 256) -> np.ndarray:
    from matplotlib.colors import hsv_to_rgb

    h = np.mod(np.arange(n) * 0.618034, 1.0)  # golden-ratio hues: neighbours differ
    hsv = np.stack([h, np.full(n, 0.85), np.full(n, 0.95)], axis=-1)
    return (hsv_to_rgb(hsv) * 255).astype(np.uint8)


_PALETTE: np.ndarray | None = None


def id_colors(ids: np.ndarray) -> np.ndarray:
    """uint8 (N, 3): a distinct, stable colour per cluster id (256 golden-ratio hues)."""
    global _PALETTE
    if _PALETTE is None:
        _PALETTE = _palette()
    return _PALETTE[np.asarray(ids, dtype=np.int64) % len(_PALETTE)]


def packed(rgb: np.ndarray) -> np.ndarray:
    """uint32 0xRRGGBBAA of uint8 (N, 3) colours: rerun takes them as they are (no conversion)."""
    c = np.asarray(rgb, dtype=np.uint32).reshape(-1, 3)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


_PACKED_PALETTE: np.ndarray | None = None


def id_colors_packed(ids: np.ndarray) -> np.ndarray:
    """:func:`id_colors` packed as uint32."""
    global _PACKED_PALETTE
    if _PACKED_PALETTE is None:
        _PACKED_PALETTE = packed(id_colors(np.arange(256)))
    return _PACKED_PALETTE[np.asarray(ids, dtype=np.int64) % len(_PACKED_PALETTE)]


def set_time(rec, t_s: float, travelled_m: float) -> None:
    rec.set_time(SIM_TIME, duration=float(t_s))
    rec.set_time(TRAVELLED, sequence=int(round(100.0 * travelled_m)))


def blueprint(grid: GridSpec):
    """The layout a researcher reads a run in: the 3D world on the left (looking down on the
    exploration box at 50 degrees, not fitted to the r_v sphere, which may be larger than the
    building); the map slab, the camera, coverage and the decision log on the right."""
    import rerun.blueprint as rrb

    lo, hi = grid.origin_array, grid.upper
    centre, size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    eye = centre + size * np.array([-0.35, -0.55, 0.75])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", contents=["+ /world/**", f"- /{CEILING}/**"],
                                  name="world: map (ceiling hidden), frontiers, decision",
                                  eye_controls=rrb.EyeControls3D(position=eye, look_target=centre,
                                                                 eye_up=[0.0, 0.0, 1.0])),
                rrb.TextLogView(origin=f"/{DECISIONS}", name="decisions"),  # wide: a line each
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin=f"/{SLAB}", name="map slab at the last decision"),
                rrb.Horizontal(rrb.Spatial2DView(origin=f"/{CAMERA}/depth", name="depth"),
                               rrb.Spatial2DView(origin=f"/{CAMERA}/rgb", name="rgb")),
                rrb.TimeSeriesView(origin="/plots", name="coverage %"),
                row_shares=[3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SIM_TIME, state="collapsed"),  # the scrubber and play controls
    )


def log_setup(rec, grid: GridSpec) -> None:
    rr = require_rerun()
    try:
        rec.send_blueprint(blueprint(grid))
    except (TypeError, AttributeError):  # an older rerun without some of these views: its own layout
        pass
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    lo, hi = grid.origin_array, grid.upper
    rec.log("world/box", rr.Boxes3D(centers=[(lo + hi) / 2], sizes=[hi - lo], colors=[(90, 90, 90)],
                                    radii=0.01), static=True)
    rec.log(COVERAGE, rr.SeriesLines(colors=[(40, 160, 70)], names=["coverage %"]), static=True)
