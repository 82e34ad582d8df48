"""Watch a run in rerun: a live 3D view or an .rrd recording of a mission, or of a run folder.

One entity tree, on two timelines, ``sim_time`` (simulated seconds, T_elapsed) and
``travelled_cm`` (travelled distance, centimetres):

    world/map/occupied/<i>_<j> belief map: occupied voxel centres, coloured by height, one
                               entity per 2.4 m column tile (only changed tiles are re-sent)
    world/map/ceiling/<i>_<j>  occupied voxels with free space a metre under them (not in the
                               default 3D view, which they would close from above)
    world/frontiers            frontier cells, coloured by cluster id (class id = frontier id)
    world/viewpoints           each active frontier's best viewpoint
    world/drone                the drone's pose; world/drone/camera: pinhole, depth, rgb
    world/trace                executed trace
    world/plan                 planned path of the last decision
    world/pans                 where the drone panned
    world/decision/vicinity    the vicinity sphere r_v around the decision pose
    world/decision/candidates  the candidate set V (frontier averages a_f)
    world/decision/chosen      the chosen frontier's average and its viewpoint
    world/scene                ground-truth occupancy (off by default)
    decisions                  one text event per decisions.jsonl line (the decision record)
    slab                       top-down map slab at the drone's height, at each decision
    plots/coverage             coverage %, every frame

:class:`RerunLogger` is a :class:`~opal_explore.sim.mission.MissionObserver`; the heavy
entities (map, frontiers, depth, rgb, trace) are logged every ``log_every`` frames, at decisions,
and at the end. :func:`replay_run` rebuilds what a run folder holds (trajectory, coverage,
decisions, final map) without simulating. rerun is the optional extra ``[viz]``.
"""

from __future__ import annotations

import json
import math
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
SCENE = "world/scene"
DECISIONS = "decisions"
SLAB = "slab"
COVERAGE = "plots/coverage"

RGB_EVERY = 4  # an RGB frame (a second ray cast) every 4th depth frame logged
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
                web_port: int = 9090, name: str | None = None):
    """A new ``rr.RecordingStream`` (never the global one) sending to an .rrd file, a spawned or
    running viewer (``live``), and/or rerun's web viewer served from here (``web``)."""
    rr = require_rerun()
    rec = rr.RecordingStream(APP_ID)
    if name:
        rec.send_recording_name(name)
    sinks: list[Any] = []
    if rrd is not None:
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd)))
    if web:  # a gRPC server here, and rerun's web viewer (served here too) reading from it
        server = rr.GrpcServerSink(port=GRPC_PORT)
        sinks.append(server)
        rec.set_sinks(*sinks)
        rr.serve_web_viewer(connect_to=server.uri, open_browser=False, web_port=web_port)
        return rec
    if live:
        rr.spawn(connect=False)  # starts a viewer unless one listens on the port already
        sinks.append(rr.GrpcSink())
    if sinks:
        rec.set_sinks(*sinks)
    return rec


def web_viewer_url(web_port: int = 9090, grpc_port: int = GRPC_PORT) -> str:
    """The address to open: rerun's web viewer here, told where the recording streams from."""
    from urllib.parse import quote

    return f"http://localhost:{web_port}/?url=" + quote(f"rerun+http://localhost:{grpc_port}/proxy", safe="")


# -- colours ----------------------------------------------------------------------------------

def height_colors(z: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """uint8 (N, 3) turbo colours of heights z over [z_lo, z_hi]."""
    from matplotlib import colormaps

    t = np.clip((z - z_lo) / max(z_hi - z_lo, 1e-6), 0.0, 1.0)
    return (colormaps["turbo"](0.1 + 0.8 * t)[:, :3] * 255).astype(np.uint8)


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
            rrb.Spatial3DView(origin="/world", contents=["+ /world/**", f"- /{CEILING}/**"],
                              name="world: map (ceiling hidden), frontiers, decision",
                              eye_controls=rrb.EyeControls3D(position=eye, look_target=centre,
                                                             eye_up=[0.0, 0.0, 1.0])),
            rrb.Vertical(
                rrb.Spatial2DView(origin=f"/{SLAB}", name="map slab at the last decision"),
                rrb.Horizontal(rrb.Spatial2DView(origin=f"/{CAMERA}/depth", name="depth"),
                               rrb.Spatial2DView(origin=f"/{CAMERA}/rgb", name="rgb")),
                rrb.TimeSeriesView(origin="/plots", name="coverage %"),
                rrb.TextLogView(origin=f"/{DECISIONS}", name="decisions"),
                row_shares=[3, 2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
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


class MapTiles:
    """The belief map's occupied voxels in rerun, as one point cloud per ``TILE``-voxel column
    tile (world/map/occupied/<i>_<j>): each log sends only the tiles whose occupancy changed
    since the last, so a long mission stays light. Points are coloured by height."""

    TILE = 24  # voxels a side (2.4 m at 0.1 m)

    def __init__(self, grid: GridSpec) -> None:
        self.grid = grid
        self._last = np.zeros(grid.shape, dtype=bool)
        z = grid.origin[2] + (np.arange(grid.shape[2]) + 0.5) * grid.resolution
        self._layer_colors = height_colors(z, grid.origin[2], float(grid.upper[2]))

    def log(self, rec, state: np.ndarray) -> int:
        """Log the changed tiles; returns how many."""
        rr = require_rerun()
        g, t = self.grid, self.TILE
        occ = np.asarray(state).reshape(g.shape) == OCCUPIED_STATE
        changed = occ != self._last
        if not changed.any():
            return 0
        cols = changed.any(axis=2)
        ti, tj = np.nonzero(cols)
        tiles = np.unique(np.stack([ti // t, tj // t], axis=1), axis=0)
        free = np.asarray(state).reshape(g.shape) == FREE_STATE
        below = max(1, int(round(CEILING_GAP_M / g.resolution)))
        for a, b in tiles:
            sl = (slice(a * t, (a + 1) * t), slice(b * t, (b + 1) * t))
            block = occ[sl]
            # the ceiling: an occupied voxel with free space under it, still free a metre lower
            ceil = np.zeros_like(block)
            fb = free[sl]
            ceil[:, :, below:] = block[:, :, below:] & fb[:, :, below - 1:-1] & fb[:, :, :-below]
            for path, mask in ((f"{MAP}/{a}_{b}", block & ~ceil), (f"{CEILING}/{a}_{b}", ceil)):
                i, j, k = np.nonzero(mask)
                xyz = g.center_of(np.stack([i + a * t, j + b * t, k], axis=1)).astype(np.float32)
                rec.log(path, rr.Points3D(xyz, colors=self._layer_colors[k],
                                          radii=np.float32(0.5 * g.resolution)))
        self._last = occ
        return len(tiles)


def log_map(rec, grid: GridSpec, state: np.ndarray) -> None:
    """All occupied voxels of a belief ``state`` (flat or grid-shaped), tile by tile."""
    MapTiles(grid).log(rec, state)


def log_ground_truth(rec, grid: GridSpec, occupied: np.ndarray) -> None:
    rr = require_rerun()
    xyz = grid.center_of(grid.unflat(np.flatnonzero(np.asarray(occupied).ravel()))).astype(np.float32)
    rec.log(SCENE, rr.Points3D(xyz, colors=[(150, 150, 150)], radii=np.float32(0.3 * grid.resolution)),
            static=True)


def log_frontiers(rec, grid: GridSpec, frontiers: list) -> None:
    """Frontier cells coloured by cluster id, and each cluster's best viewpoint."""
    rr = require_rerun()
    fs = [f for f in frontiers if f.n_cells]
    if fs:
        cells = np.concatenate([f.cells for f in fs])
        ids = np.concatenate([np.full(f.n_cells, f.id, dtype=np.int64) for f in fs])
        xyz = grid.center_of(grid.unflat(cells)).astype(np.float32)
    else:
        xyz, ids = np.zeros((0, 3), np.float32), np.zeros(0, np.int64)
    rec.log(FRONTIERS, rr.Points3D(xyz, colors=id_colors(ids), class_ids=ids.astype(np.uint16),
                                   radii=np.float32(0.35 * grid.resolution)))
    vps = [(f.id, f.viewpoints[0].pos) for f in fs if f.viewpoints]
    vp_xyz = np.asarray([p for _, p in vps], dtype=np.float32).reshape(-1, 3)
    vp_ids = np.asarray([i for i, _ in vps], dtype=np.int64)
    rec.log(VIEWPOINTS, rr.Points3D(vp_xyz, colors=id_colors(vp_ids), radii=np.float32(0.06),
                                    labels=[str(i) for i in vp_ids] if len(vp_ids) <= 40 else None))


def log_trace(rec, xyz: np.ndarray) -> None:
    rr = require_rerun()
    if len(xyz) >= 2:
        rec.log(TRACE, rr.LineStrips3D([np.asarray(xyz, dtype=np.float32)], colors=[(230, 60, 200)],
                                       radii=np.float32(0.025)))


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
    pose, the candidate set V, the chosen frontier and its viewpoint, the planned path."""
    rr = require_rerun()
    level = "WARN" if record.get("validation") == "failed" or record.get("recovery_to") else "INFO"
    rec.log(DECISIONS, rr.TextLog(decision_text(record), level=level))
    pose = np.asarray(record.get("pose", [0, 0, 0])[:3], dtype=np.float32)
    r_v = record.get("r_v")
    if r_v is not None:
        rec.log(VICINITY, rr.Ellipsoids3D(centers=[pose], half_sizes=[[r_v, r_v, r_v]],
                                          colors=[(80, 160, 255, 120)], line_radii=np.float32(0.008),
                                          fill_mode="majorwireframe", labels=[f"r_v = {r_v:g} m"]))
    else:
        rec.log(VICINITY, rr.Clear(recursive=False))
    fr = {f.get("id"): f for f in record.get("frontiers") or []}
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
    if plan is not None and len(plan) >= 2:
        rec.log(PLAN, rr.LineStrips3D([np.asarray(plan, dtype=np.float32)], colors=[(40, 220, 255)],
                                      radii=np.float32(0.03)))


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

class RerunLogger:
    """A mission observer logging to a ``rr.RecordingStream``: the cheap entities (pose,
    coverage) every frame, the heavy ones every ``log_every`` frames and at each decision."""

    def __init__(self, rec, *, log_every: int = 10, rgb: bool = True, ground_truth: bool = False) -> None:
        if log_every < 1:
            raise OpalInputError(f"--log-every {log_every}: must be 1 or more")
        self.rr = require_rerun()
        self.rec = rec
        self.log_every = int(log_every)
        self.rgb = rgb
        self.ground_truth = ground_truth
        self._frames = 0
        self._started = False
        self._mission: Mission | None = None
        self._rows: list[tuple[float, ...]] = []  # poses and coverage not yet sent
        self._tiles: MapTiles | None = None
        self.wall_s = 0.0  # time spent logging (the mission's wall time includes it)
        self.decisions = 0

    def _start(self, m: Mission) -> None:
        rr, rec, cam = self.rr, self.rec, m.cfg.camera
        self._started = True
        self._tiles = MapTiles(m.scene.grid)
        log_setup(rec, m.scene.grid)
        if self.ground_truth:
            log_ground_truth(rec, m.scene.grid, m.scene.occupied)
        fx = 0.5 * cam.width_px / math.tan(math.radians(cam.hfov_deg) / 2)
        fy = 0.5 * cam.height_px / math.tan(math.radians(cam.vfov_deg) / 2)
        rec.log(CAMERA, rr.Pinhole(focal_length=[fx, fy], width=cam.width_px, height=cam.height_px,
                                   camera_xyz=rr.ViewCoordinates.FLU, image_plane_distance=0.4), static=True)

    def _heavy(self, m: Mission, depth: np.ndarray | None) -> None:
        rr, rec, grid = self.rr, self.rec, m.scene.grid
        send_poses(rec, np.asarray(self._rows))
        self._rows.clear()
        assert self._tiles is not None
        self._tiles.log(rec, m.omap.state)
        log_frontiers(rec, grid, m.finder.active())
        log_trace(rec, np.asarray(m._traj, dtype=np.float32)[:, 1:4] if m._traj else np.zeros((0, 3)))
        if depth is not None:
            rec.log(f"{CAMERA}/depth", rr.DepthImage(np.asarray(depth, dtype=np.float32), meter=1.0,
                                                     depth_range=[0.0, m.cfg.camera.max_range_m]))
            if self.rgb and self._frames % (RGB_EVERY * self.log_every) == 0:
                from opal_explore.sensing.raycast import render_rgb

                rec.log(f"{CAMERA}/rgb", rr.Image(render_rgb(m.scene, m.camera, m.pose)))

    def frame(self, m: Mission, pose: Pose, state: str, depth: np.ndarray) -> None:
        t0 = time.perf_counter()
        self._frame(m, pose, depth)
        self.wall_s += time.perf_counter() - t0

    def _frame(self, m: Mission, pose: Pose, depth: np.ndarray) -> None:
        if not self._started:
            self._start(m)
            self._mission = m
        self._rows.append((m.clock.elapsed_s, m.distance_m, pose.x, pose.y, pose.z, pose.yaw, m.coverage_pct))
        if self._frames % self.log_every == 0:
            set_time(self.rec, m.clock.elapsed_s, m.distance_m)
            self._heavy(m, depth)
        self._frames += 1

    def pan(self, m: Mission, xyz: np.ndarray) -> None:
        t0 = time.perf_counter()
        set_time(self.rec, m.clock.elapsed_s, m.distance_m)
        log_pans(self.rec, np.asarray(m.pan_positions))
        self.wall_s += time.perf_counter() - t0

    def decision(self, m: Mission, record: dict[str, Any], traj: Trajectory | None) -> None:
        t0 = time.perf_counter()
        self._decision(m, record, traj)
        self.wall_s += time.perf_counter() - t0

    def _decision(self, m: Mission, record: dict[str, Any], traj: Trajectory | None) -> None:
        set_time(self.rec, record.get("t", m.clock.elapsed_s), m.distance_m)
        self.decisions += 1
        log_decision(self.rec, record, None if traj is None else traj.pos)
        self._heavy(m, None)
        fs = [f for f in m.finder.active() if f.n_cells]
        cells = np.concatenate([f.cells for f in fs]) if fs else np.zeros(0, np.int64)
        ids = np.concatenate([np.full(f.n_cells, f.id) for f in fs]) if fs else np.zeros(0, np.int64)
        self.rec.log(SLAB, self.rr.Image(slab_image(m.scene.grid, m.omap.state, m.pose.z, cells, ids)))

    def close(self) -> None:
        """The final state (map, frontiers, trace), then flush the stream."""
        m = self._mission
        if m is not None:
            set_time(self.rec, m.clock.elapsed_s, m.distance_m)
            self._heavy(m, None)
        self.rec.flush()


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


def replay_run(folder: str | Path, rec, *, log_every: int = 10) -> dict[str, int]:
    """Log a finished run folder (trajectory, coverage, pans, decisions, final map) into ``rec``
    on the same entity paths and timelines as a live run. Returns counts of what was logged."""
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
    pans: list[np.ndarray] = []
    events = sorted([(float(d.get("t", 0.0)), 1, i) for i, d in enumerate(decisions)]
                    + [(float(traj[i, 0]), 0, i) for i in range(n)])
    send_poses(rec, np.column_stack([traj[:n, 0], travelled, traj[:n, 1:5], curve[:n, 2]]))
    for t, kind, i in events:
        if kind == 0:
            row = traj[i]
            set_time(rec, t, travelled[i])
            if int(row[5]) == 1 and (i == 0 or int(traj[i - 1, 5]) != 1):
                pans.append(row[1:4])
                log_pans(rec, np.asarray(pans))
            if i % log_every == 0 or i == n - 1:
                log_trace(rec, traj[: i + 1, 1:4])
        else:
            d = decisions[i]
            set_time(rec, t, float(np.interp(t, curve[:n, 1], travelled)) if n else 0.0)
            log_decision(rec, d)
    if n:
        set_time(rec, traj[n - 1, 0], travelled[n - 1])
    log_map(rec, grid, state)
    rec.flush()
    return {"frames": n, "decisions": len(decisions), "pans": len(pans)}
