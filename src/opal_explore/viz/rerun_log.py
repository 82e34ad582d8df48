"""Watch a run in rerun: a live 3D view or an .rrd recording of a mission, or of a run folder.

One entity tree, on two timelines, ``sim_time`` (simulated seconds, T_elapsed) and
``travelled_cm`` (travelled distance, centimetres):

    world/map/occupied/<i>_<j> belief map: occupied voxel centres, slate (floor) to pale stone
                               (top), one entity per 2.4 m column tile (changed tiles re-sent)
    world/map/ceiling/<i>_<j>  occupied voxels with free space a metre under them (not in the
                               default 3D view, which they would close from above; sent at
                               decisions and at the end)
    world/frontiers/<i>_<j>    frontier cells, coloured by cluster id (class id = frontier id),
                               one entity per 4.8 m column tile
    world/viewpoints           each active frontier's best viewpoint, labelled with its id
    world/drone                the drone's pose; world/drone/camera: pinhole, depth, rgb
    world/trace/<k>            executed trace, white, in strips of 400 frames
    world/plan                 planned path (waypoints) of the last decision
    world/pans                 where the drone panned
    world/decision/vicinity    the vicinity sphere r_v around the decision pose
    world/decision/frontiers   every frontier the decision record lists (a_f, cluster colour)
    world/decision/candidates  the candidate set V (a_f, labelled id: planner cost)
    world/decision/chosen      the chosen frontier's average and its viewpoint
    world/scene                ground-truth occupancy (off by default)
    decisions                  one text event per decisions.jsonl line (the decision record)
    slab                       top-down map slab at the drone's height, at each decision
    plots/coverage             coverage %, every frame

:class:`RerunLogger` is a :class:`~opal_explore.sim.mission.MissionObserver`; the heavy
entities (map, frontiers, depth, rgb, trace) are logged every ``log_every`` frames, at decisions,
and at the end, each log sending only what changed, from a logging thread beside the mission.
:func:`replay_run` rebuilds what a run folder holds (trajectory, coverage, decisions with their
frontiers, candidates, choice and planned path, final map) without simulating, and renders the
depth and RGB frames again from the run's scene when it is given. rerun is the extra ``[viz]``.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from opal_explore.errors import OpalInputError

if TYPE_CHECKING:
    from opal_explore.geometry import Pose
    from opal_explore.grid import GridSpec
    from opal_explore.planning.trajectory import Trajectory
    from opal_explore.sim.mission import Mission
    from opal_explore.world.scene import Scene

APP_ID = "opal_explore"
SIM_TIME = "sim_time"
TRAVELLED = "travelled_cm"
GRPC_PORT = 9876  # rerun's default
INSTALL_HINT = "watching a run needs rerun: pip install 'opal-explore[viz]'"

MAP = "world/map/occupied"
CEILING = "world/map/ceiling"  # hidden in the default 3D view: it would hide the inside
CEILING_GAP_M = 1.0  # a ceiling voxel has free space under it down to this depth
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

RGB_EVERY = 4  # an RGB frame (a second ray cast) every 4th depth frame logged
POSE_BATCH = 50  # poses and coverage go out in columns of this many frames (and at decisions)
TRACE_RGB = (250, 250, 250)  # white on the viewer's dark background
PLAN_RGB = (40, 220, 255)
OCCUPIED_STATE = 2  # mapping.kernels.OCCUPIED (imported lazily below would pull numba in)
FREE_STATE = 1


def require_rerun():
    """The rerun module, or OpalInputError naming the extra to install."""
    try:
        import rerun as rr
    except ImportError as exc:
        raise OpalInputError(INSTALL_HINT) from exc
    if rr is None:  # sys.modules['rerun'] = None
        raise OpalInputError(INSTALL_HINT)
    return rr


def open_stream(*, rrd: str | Path | None = None, live: bool = False, web: bool = False,
                web_port: int = 9090, grpc_port: int = GRPC_PORT, name: str | None = None):
    """A new ``rr.RecordingStream`` (never the global one) sending to an .rrd file, a spawned or
    running viewer on ``grpc_port`` (``live``), and/or rerun's web viewer served from here
    (``web``: a gRPC server on ``grpc_port``, the viewer's page on ``web_port``)."""
    rr = require_rerun()
    rec = rr.RecordingStream(APP_ID)
    if name:
        rec.send_recording_name(name)
    sinks: list[Any] = []
    if rrd is not None:
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd)))
    if web:  # a gRPC server here, and rerun's web viewer (served here too) reading from it
        server = rr.GrpcServerSink(port=grpc_port)
        sinks.append(server)
        rec.set_sinks(*sinks)
        rr.serve_web_viewer(connect_to=server.uri, open_browser=False, web_port=web_port)
        return rec
    if live:
        rr.spawn(port=grpc_port, connect=False)  # starts a viewer unless one listens there already
        sinks.append(rr.GrpcSink(url=f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
    if sinks:
        rec.set_sinks(*sinks)
    return rec


def web_viewer_url(web_port: int = 9090, grpc_port: int = GRPC_PORT) -> str:
    """The address to open: rerun's web viewer here, told where the recording streams from."""
    from urllib.parse import quote

    return f"http://localhost:{web_port}/?url=" + quote(f"rerun+http://localhost:{grpc_port}/proxy", safe="")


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


# -- what both the live logger and the replay log ---------------------------------------------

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

    TILE = 24  # voxels a side (2.4 m at 0.1 m)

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

    TILE = 2 * MapTiles.TILE  # a change re-sends its clusters' tiles: fewer, larger ones cost less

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


def log_viewpoints(rec, ids, positions) -> None:
    """Each active frontier's best viewpoint, in its cluster's colour, labelled with its id."""
    rr = require_rerun()
    xyz = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    ids = np.asarray(ids, dtype=np.int64)
    rec.log(VIEWPOINTS, rr.Points3D(xyz, colors=id_colors(ids), radii=np.float32(0.06),
                                    labels=[str(i) for i in ids] if len(ids) <= 40 else None))


class TraceLog:
    """The executed trace as line strips of at most ``CHUNK`` frames (world/trace/<k>): a log
    sends the points added to the last strip, never the whole trace again."""

    CHUNK = 400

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


def log_ground_truth(rec, grid: GridSpec, occupied: np.ndarray) -> None:
    rr = require_rerun()
    xyz = grid.center_of(grid.unflat(np.flatnonzero(np.asarray(occupied).ravel()))).astype(np.float32)
    rec.log(SCENE, rr.Points3D(xyz, colors=[(150, 150, 150)], radii=np.float32(0.3 * grid.resolution)),
            static=True)


def send_poses(rec, rows: np.ndarray) -> None:
    """Drone poses and coverage of many frames in one columnar send (a Transform3D logged per
    frame costs about 2 ms): ``rows`` (N, 7) t_s, travelled_m, x, y, z, yaw, coverage_pct."""
    rr = require_rerun()
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    if not len(rows):
        return
    times = [rr.TimeColumn(SIM_TIME, duration=rows[:, 0]),
             rr.TimeColumn(TRAVELLED, sequence=np.round(100.0 * rows[:, 1]).astype(np.int64))]
    half = 0.5 * rows[:, 5]
    zero = np.zeros(len(rows))
    quat = np.stack([zero, zero, np.sin(half), np.cos(half)], axis=1).astype(np.float32)
    rec.send_columns(DRONE, indexes=times,
                     columns=rr.Transform3D.columns(translation=rows[:, 2:5].astype(np.float32), quaternion=quat))
    rec.send_columns(COVERAGE, indexes=times, columns=rr.Scalars.columns(scalars=rows[:, 6]))


def log_pans(rec, xyz: np.ndarray) -> None:
    rr = require_rerun()
    rec.log(PANS, rr.Points3D(np.asarray(xyz, dtype=np.float32).reshape(-1, 3), colors=[(255, 200, 0)],
                              radii=np.float32(0.12), labels=None))


def decision_text(record: dict[str, Any]) -> str:
    """One line a researcher reads in the decision log: trigger, gate, |V|, the choice and its cost."""
    costs = {f.get("id"): f.get("cost") for f in record.get("frontiers") or []}
    chosen = record.get("chosen_id")
    v = record.get("vicinity_ids")
    parts = [f"t={record.get('t', 0):.1f}s", f"[{record.get('trigger', '')}]",
             str(record.get("action") or record.get("gate") or "")]
    if v is not None:
        parts.append(f"|V|={len(v)} {v[:8]}".replace("]", ", ...]" if len(v) > 8 else "]"))
    if record.get("pan"):
        parts.append("after pan")
    if chosen is not None:
        c = costs.get(chosen)
        parts.append(f"-> frontier {chosen}" + (f" (cost {c:.2f})" if c is not None else ""))
    if record.get("recovery_to"):
        parts.append(f"recovery to {record['recovery_to']}")
    if record.get("validation") == "failed":
        parts.append("validation failed")
    return " ".join(p for p in parts if p)


def log_decision(rec, record: dict[str, Any], plan: np.ndarray | None = None) -> None:
    """A decision record (the decisions.jsonl entry): the text event, r_v around the decision
    pose, every frontier the record lists (a_f, coloured by cluster id), the candidate set V
    (labelled id: cost), the chosen frontier and its viewpoint, the planned path (the record's
    waypoints, else ``plan``)."""
    rr = require_rerun()
    level = "WARN" if record.get("validation") == "failed" or record.get("recovery_to") else "INFO"
    rec.log(DECISIONS, rr.TextLog(decision_text(record), level=level))
    pose = np.asarray(record.get("pose", [0, 0, 0])[:3], dtype=np.float32)
    r_v = record.get("r_v")
    if r_v is not None:
        rec.log(VICINITY, rr.Ellipsoids3D(centers=[pose], half_sizes=[[r_v, r_v, r_v]],
                                          colors=[(80, 160, 255, 70)], line_radii=np.float32(0.005),
                                          fill_mode="majorwireframe", labels=[f"r_v = {r_v:g} m"]))
    else:
        rec.log(VICINITY, rr.Clear(recursive=False))
    fr = {f.get("id"): f for f in record.get("frontiers") or []}
    all_ids = np.asarray(list(fr), dtype=np.int64)
    rec.log(DECISION_FRONTIERS, rr.Points3D(
        np.asarray([fr[i]["average"] for i in fr], dtype=np.float32).reshape(-1, 3),
        colors=id_colors(all_ids), radii=np.float32(0.08), labels=[str(i) for i in all_ids],
        show_labels=False))
    v = [i for i in (record.get("vicinity_ids") or []) if i in fr]
    cand = np.asarray([fr[i]["average"] for i in v], dtype=np.float32).reshape(-1, 3)
    labels = [f"{i}: {fr[i]['cost']:.2f}" if fr[i].get("cost") is not None else str(i) for i in v]
    rec.log(CANDIDATES, rr.Points3D(cand, colors=id_colors(np.asarray(v)), radii=np.float32(0.15), labels=labels))
    chosen = record.get("chosen_id")
    if chosen in fr:
        f = fr[chosen]
        pts = [f["average"]] + ([f["viewpoint"][:3]] if f.get("viewpoint") else [])
        rec.log(CHOSEN, rr.Points3D(np.asarray(pts, dtype=np.float32), colors=[(255, 40, 40)],
                                    radii=np.float32(0.22), labels=[f"chosen {chosen}"] + [""] * (len(pts) - 1)))
    else:
        rec.log(CHOSEN, rr.Clear(recursive=False))
    if record.get("plan") is not None:
        plan = np.asarray(record["plan"], dtype=np.float32).reshape(-1, 3)
    if plan is not None and len(plan) >= 2:
        rec.log(PLAN, rr.LineStrips3D([np.asarray(plan, dtype=np.float32)], colors=[PLAN_RGB],
                                      radii=np.float32(0.03)))


def depth_image(rr, depth: np.ndarray, max_range_m: float):
    """A depth frame as rerun's DepthImage in uint16 millimetres (half the bytes of float32)."""
    mm = np.nan_to_num(np.asarray(depth, dtype=np.float32) * 1000.0, nan=0.0, posinf=0.0)
    return rr.DepthImage(np.clip(mm, 0, 65535).astype(np.uint16), meter=1000.0,
                         depth_range=[0.0, 1000.0 * max_range_m])


def log_pinhole(rec, cam) -> None:
    """The camera's pinhole under the drone (FLU body frame), static."""
    rr = require_rerun()
    fx = 0.5 * cam.width_px / math.tan(math.radians(cam.hfov_deg) / 2)
    fy = 0.5 * cam.height_px / math.tan(math.radians(cam.vfov_deg) / 2)
    rec.log(CAMERA, rr.Pinhole(focal_length=[fx, fy], width=cam.width_px, height=cam.height_px,
                               camera_xyz=rr.ViewCoordinates.FLU, image_plane_distance=0.4), static=True)


def slab_image(grid: GridSpec, state: np.ndarray, z: float, frontier_cells: np.ndarray | None = None,
               frontier_ids: np.ndarray | None = None) -> np.ndarray:
    """uint8 (ny, nx, 3) top-down slab of the belief at height z: unknown grey, free white,
    occupied black, frontier cells in their cluster colour; north (+y) up."""
    nx, ny, nz = grid.shape
    k = int(np.clip(math.floor((z - grid.origin[2]) / grid.resolution), 0, nz - 1))
    s = np.asarray(state).reshape(grid.shape)[:, :, k]
    img = np.full((nx, ny, 3), 150, np.uint8)
    img[s == FREE_STATE] = 240
    img[s == OCCUPIED_STATE] = 20
    if frontier_cells is not None and len(frontier_cells):
        ijk = grid.unflat(frontier_cells)
        on = ijk[:, 2] == k
        img[ijk[on, 0], ijk[on, 1]] = id_colors(frontier_ids[on])
    return np.ascontiguousarray(img.transpose(1, 0, 2)[::-1])


# -- a live mission ----------------------------------------------------------------------------

class _Worker:
    """One thread that does the logging (rerun's conversions, the tiles' numpy work, RGB frames)
    beside the mission, as RViz runs beside FUEL's planner: the mission thread only takes
    snapshots. Jobs run in order; a full queue makes the mission wait (nothing is dropped); an
    error in a job is raised again in the mission thread at the next put or at close."""

    def __init__(self, maxsize: int = 64) -> None:
        self.busy_s = 0.0  # time the thread spent logging
        self._q: queue.Queue = queue.Queue(maxsize)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="opal-rerun-log", daemon=True)
        self._thread.start()

    def put(self, fn, *args) -> None:
        if self._error is not None:
            raise self._error
        self._q.put((fn, args))

    def _run(self) -> None:
        while True:
            job = self._q.get()
            if job is None:
                return
            if self._error is None:
                t0 = time.perf_counter()
                try:
                    job[0](*job[1])
                except BaseException as exc:  # noqa: BLE001 - raised again in the mission thread
                    self._error = exc
                self.busy_s += time.perf_counter() - t0

    def close(self) -> None:
        self._q.put(None)
        self._thread.join()
        if self._error is not None:
            raise self._error


class RerunLogger:
    """A mission observer logging to a ``rr.RecordingStream``: poses and coverage of every frame
    (sent in columns of ``POSE_BATCH`` frames), the heavy entities every ``log_every`` frames, at
    each decision and at the end. Each log costs what changed: the map's changed tiles, the tiles
    of the frontier clusters that appeared or vanished, the trace's new points. The mission
    thread takes snapshots (the changed map columns, the clusters' ids and cells, new trace
    rows); a worker thread converts and sends them (``threaded=False``: all in the caller)."""

    def __init__(self, rec, *, log_every: int = 10, rgb: bool = True, ground_truth: bool = False,
                 threaded: bool = True) -> None:
        if log_every < 1:
            raise OpalInputError(f"--log-every {log_every}: must be 1 or more")
        self.rr = require_rerun()
        self.rec = rec
        self.log_every = int(log_every)
        self.rgb = rgb
        self.ground_truth = ground_truth
        self._worker = _Worker() if threaded else None
        self._frames = 0
        self._started = False
        self._mission: Mission | None = None
        self._rows: list[tuple[float, ...]] = []  # poses and coverage not yet sent
        self._tiles: MapTiles | None = None
        self._fronts: FrontierTiles | None = None
        self._trace = TraceLog()
        self._n_changes = 0  # the mission's map_changes already logged
        self._traj_seen = 0  # the mission's trajectory rows already in the trace
        self.wall_s = 0.0  # time spent in the mission thread (the mission's wall time includes it)
        self.decisions = 0

    @property
    def worker_s(self) -> float:
        """Time the worker thread spent logging (0 unthreaded: it is in ``wall_s``)."""
        return self._worker.busy_s if self._worker is not None else 0.0

    def _do(self, fn, *args) -> None:
        if self._worker is not None:
            self._worker.put(fn, *args)
        else:
            fn(*args)

    def _start(self, m: Mission) -> None:
        self._started = True
        self._mission = m
        self._tiles = MapTiles(m.scene.grid)
        self._fronts = FrontierTiles(m.scene.grid)
        self._do(log_setup, self.rec, m.scene.grid)
        if self.ground_truth:
            self._do(log_ground_truth, self.rec, m.scene.grid, m.scene.occupied.copy())
        self._do(log_pinhole, self.rec, m.cfg.camera)

    def _send_poses(self) -> None:
        if self._rows:
            self._do(send_poses, self.rec, np.asarray(self._rows))
            self._rows.clear()

    def _heavy(self, m: Mission, depth: np.ndarray | None) -> None:
        """Snapshot what changed since the last heavy log and hand it to the worker."""
        assert self._tiles is not None
        window = self._tiles.window(m.omap.state, m.changed_box_since(self._n_changes))
        self._n_changes = len(m.map_changes)
        rows = m._traj[self._traj_seen:]
        self._traj_seen += len(rows)
        trace = np.asarray(rows, dtype=np.float32).reshape(-1, 6)[:, 1:4]
        rgb_pose = m.pose if (depth is not None and self.rgb
                              and self._frames % (RGB_EVERY * self.log_every) == 0) else None
        self._do(self._log_heavy, (m.clock.elapsed_s, m.distance_m), window,
                 FrontierTiles.snapshot(m.finder.active()), trace, depth, rgb_pose, m)

    def _log_heavy(self, when, window, fronts, trace, depth, rgb_pose, m: Mission) -> None:
        """(worker) The changed map tiles (ceilings at decisions and the end: ``depth`` None),
        the changed frontier tiles, the trace's new points, the depth and RGB frames."""
        rr, rec = self.rr, self.rec
        assert self._tiles is not None and self._fronts is not None
        set_time(rec, *when)
        if window is not None:
            box, off, win = window
            self._tiles.log(rec, win, box, offset=off, ceiling=depth is None)
        elif depth is None:
            self._tiles.log(rec, m.omap.state, None, ceiling=True)  # (reads no state)
        self._fronts.log(rec, fronts)
        self._trace.add(trace)
        self._trace.log(rec)
        if depth is not None:
            rec.log(f"{CAMERA}/depth", depth_image(rr, depth, m.cfg.camera.max_range_m))
        if rgb_pose is not None:
            from opal_explore.sensing.raycast import render_rgb

            rec.log(f"{CAMERA}/rgb", rr.Image(render_rgb(m.scene, m.camera, rgb_pose)))

    def frame(self, m: Mission, pose: Pose, state: str, depth: np.ndarray) -> None:
        t0 = time.perf_counter()
        self._frame(m, pose, depth)
        self.wall_s += time.perf_counter() - t0

    def _frame(self, m: Mission, pose: Pose, depth: np.ndarray) -> None:
        if not self._started:
            self._start(m)
        self._rows.append((m.clock.elapsed_s, m.distance_m, pose.x, pose.y, pose.z, pose.yaw, m.coverage_pct))
        if len(self._rows) >= max(POSE_BATCH, self.log_every):
            self._send_poses()
        if self._frames % self.log_every == 0:
            self._heavy(m, depth)
        self._frames += 1

    def pan(self, m: Mission, xyz: np.ndarray) -> None:
        t0 = time.perf_counter()
        self._do(_log_at, self.rec, (m.clock.elapsed_s, m.distance_m), log_pans, np.asarray(m.pan_positions))
        self.wall_s += time.perf_counter() - t0

    def decision(self, m: Mission, record: dict[str, Any], traj: Trajectory | None) -> None:
        t0 = time.perf_counter()
        self._decision(m, record, traj)
        self.wall_s += time.perf_counter() - t0

    def _decision(self, m: Mission, record: dict[str, Any], traj: Trajectory | None) -> None:
        self._send_poses()
        self.decisions += 1
        when = (record.get("t", m.clock.elapsed_s), m.distance_m)
        self._do(_log_at, self.rec, when, log_decision, dict(record), None if traj is None else traj.pos)
        self._heavy(m, None)
        fs = [f for f in m.finder.active() if f.n_cells]
        cells = np.concatenate([f.cells for f in fs]) if fs else np.zeros(0, np.int64)
        ids = np.concatenate([np.full(f.n_cells, f.id) for f in fs]) if fs else np.zeros(0, np.int64)
        slab = slab_image(m.scene.grid, m.omap.state, m.pose.z, cells, ids)
        self._do(_log_at, self.rec, when, lambda rec, img: rec.log(SLAB, self.rr.Image(img)), slab)

    def close(self) -> None:
        """The final state (poses, map, frontiers, trace), then wait for the worker and flush."""
        m = self._mission
        if m is not None:
            self._send_poses()
            self._heavy(m, None)
        if self._worker is not None:
            self._worker.close()
        self.rec.flush()


def _log_at(rec, when: tuple[float, float], fn, *args) -> None:
    set_time(rec, *when)
    fn(rec, *args)


# -- a finished run folder ---------------------------------------------------------------------

def _read_csv(path: Path) -> np.ndarray:
    try:
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except OSError as exc:
        raise OpalInputError(f"run folder {path.parent}: no {path.name}") from exc


def read_decisions(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        raise OpalInputError(f"run folder {path.parent}: no {path.name}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def replay_run(folder: str | Path, rec, *, log_every: int = 10, scene: Scene | None = None,
               rgb: bool = True, resense: bool = False) -> dict[str, int]:
    """Log a finished run folder into ``rec`` on the same entity paths and timelines as a live
    run, without simulating: poses and coverage (trajectory.csv, curve.csv), the trace, pans,
    each decision (decisions.jsonl: the event, r_v, the frontiers and viewpoints it lists, V, the
    choice, the planned path) and the final map (map.npz). With the run's ``scene``, the depth
    and RGB frames are rendered again at the recorded poses, at the live cadence. ``resense``
    (needs the scene): every recorded frame is sensed again into a fresh map, as the mission did,
    so the map grows in the recording as it did in flight and each decision gets its map slab;
    ``resensed_voxels_differing`` counts where the final map differs from map.npz (the poses
    are rounded in trajectory.csv). Returns counts."""
    from opal_explore.io import load_map

    folder = Path(folder)
    if not (folder / "metrics.json").exists():
        raise OpalInputError(f"{folder}: not a run folder (no metrics.json)")
    traj = _read_csv(folder / "trajectory.csv")  # t_s, x, y, z, yaw, state
    curve = _read_csv(folder / "curve.csv")  # distance_m, time_s, coverage_pct
    decisions = read_decisions(folder / "decisions.jsonl")
    grid, state, _ = load_map(folder / "map.npz")
    n = min(len(traj), len(curve))
    travelled = curve[:n, 0]
    log_setup(rec, grid)
    render = None
    if scene is not None:
        render = _Renderer(folder, scene, grid)
        log_pinhole(rec, render.camera_cfg)
    elif resense:
        raise OpalInputError(f"{folder}: sensing again needs the run's scene (--scene), not --no-frames")
    sensed = _Resensor(render) if resense and render is not None else None
    pans: list[np.ndarray] = []
    trace = TraceLog()
    counts = {"frames": n, "decisions": len(decisions), "pans": 0, "depth_frames": 0, "rgb_frames": 0}
    events = sorted([(float(d.get("t", 0.0)), 1, i) for i, d in enumerate(decisions)]
                    + [(float(traj[i, 0]), 0, i) for i in range(n)])
    send_poses(rec, np.column_stack([traj[:n, 0], travelled, traj[:n, 1:5], curve[:n, 2]]))
    for t, kind, i in events:
        if kind == 0:
            row = traj[i]
            trace.add(row[1:4])
            depth = None
            if sensed is not None:
                depth = sensed.frame(row[1:5], first=i == 0)
            if int(row[5]) == 1 and (i == 0 or int(traj[i - 1, 5]) != 1):
                pans.append(row[1:4])
                set_time(rec, t, travelled[i])
                log_pans(rec, np.asarray(pans))
            if i % log_every == 0 or i == n - 1:
                set_time(rec, t, travelled[i])
                trace.log(rec)
                if sensed is not None:
                    sensed.log_map(rec)
                if render is not None and i % log_every == 0:
                    with_rgb = rgb and i % (RGB_EVERY * log_every) == 0
                    render.log(rec, row[1:5], with_rgb, depth=depth)
                    counts["depth_frames"] += 1
                    counts["rgb_frames"] += int(with_rgb)
        else:
            d = decisions[i]
            set_time(rec, t, float(np.interp(t, curve[:n, 1], travelled)) if n else 0.0)
            log_decision(rec, d)
            if sensed is not None and d.get("pose"):
                sensed.log_map(rec)
                rec.log(SLAB, require_rerun().Image(slab_image(grid, sensed.omap.state, float(d["pose"][2]))))
            fr = [f for f in d.get("frontiers") or [] if f.get("viewpoint")]
            log_viewpoints(rec, [f["id"] for f in fr], [f["viewpoint"][:3] for f in fr])
    if n:
        set_time(rec, traj[n - 1, 0], travelled[n - 1])
    log_map(rec, grid, state)
    rec.flush()
    counts["pans"] = len(pans)
    if sensed is not None:
        counts["resensed_frames"] = sensed.frames
        counts["resensed_voxels_differing"] = int(np.count_nonzero(sensed.omap.state.ravel() != np.ravel(state)))
    return counts


class _Resensor:
    """A fresh map sensed again along a run's recorded poses, with the run's camera and map
    settings, as the mission did (the free sphere at the start, then one frame per pose)."""

    def __init__(self, render: _Renderer) -> None:
        from opal_explore.mapping.occupancy import OccupancyMap

        self.render = render
        self.omap = OccupancyMap(render.scene.grid, render.cfg.map)
        self.tiles = MapTiles(render.scene.grid)
        self.box: tuple[np.ndarray, np.ndarray] | None = None  # changed since the last log
        self.frames = 0

    def _grow(self, upd) -> None:
        if upd.box_lo is None:
            return
        lo, hi = np.asarray(upd.box_lo), np.asarray(upd.box_hi)
        self.box = (lo, hi) if self.box is None else (np.minimum(self.box[0], lo), np.maximum(self.box[1], hi))

    def frame(self, xyzyaw: np.ndarray, first: bool) -> np.ndarray:
        from opal_explore.geometry import Pose
        from opal_explore.sim.sensor import render_into_map

        x, y, z, yaw = (float(v) for v in xyzyaw)
        if first:
            self._grow(self.omap.mark_free_sphere(np.array([x, y, z]), self.render.cfg.map.start_free_radius_m))
        depth, upd = render_into_map(self.render.scene, self.render.camera, Pose(x, y, z, yaw), self.omap)
        self._grow(upd)
        self.frames += 1
        return depth

    def log_map(self, rec) -> None:
        """The map tiles that changed since the last call."""
        if self.box is None:
            return
        window = self.tiles.window(self.omap.state, self.box)
        self.box = None
        if window is not None:
            box, off, win = window
            self.tiles.log(rec, win, box, offset=off)


class _Renderer:
    """Depth and RGB frames of the run's scene at recorded poses (the run's camera settings)."""

    def __init__(self, folder: Path, scene: Scene, grid: GridSpec) -> None:
        from opal_explore.config import make_config
        from opal_explore.sensing.camera import CameraModel

        g = scene.grid
        if tuple(g.shape) != tuple(grid.shape) or not np.allclose(g.origin_array, grid.origin_array) \
                or g.resolution != grid.resolution:
            raise OpalInputError(f"scene {scene.name!r} is not on the run's grid ({tuple(grid.shape)} voxels "
                                 f"of {grid.resolution} m): not the scene of {folder}")
        cfg_path = folder / "config.yaml"
        cfg = make_config(yaml_path=cfg_path) if cfg_path.exists() else make_config()
        self.scene, self.cfg, self.camera_cfg = scene, cfg, cfg.camera
        self.camera = CameraModel(cfg.camera)

    def log(self, rec, xyzyaw: np.ndarray, with_rgb: bool, depth: np.ndarray | None = None) -> None:
        """The depth frame at the pose (``depth`` when it was rendered already) and the RGB one."""
        from opal_explore.geometry import Pose
        from opal_explore.sensing.raycast import render_depth, render_rgb

        rr = require_rerun()
        x, y, z, yaw = (float(v) for v in xyzyaw)
        pose = Pose(x, y, z, yaw)
        if depth is None:
            depth = render_depth(self.scene, self.camera, pose)
        rec.log(f"{CAMERA}/depth", depth_image(rr, depth, self.camera_cfg.max_range_m))
        if with_rgb:
            rec.log(f"{CAMERA}/rgb", rr.Image(render_rgb(self.scene, self.camera, pose)))
