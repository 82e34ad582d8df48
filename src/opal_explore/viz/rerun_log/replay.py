"""A finished run folder in rerun: the same entity paths and timelines as a live run, without
simulating; with the run's scene, depth and RGB frames rendered again, and with ``resense`` the
map sensed again along the recorded poses."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from opal_explore.config import ViewConfig
from opal_explore.errors import OpalInputError
from opal_explore.viz.rerun_log.entities import CAMERA, RGB_EVERY, SLAB, log_setup, set_time
from opal_explore.viz.rerun_log.records import (
    depth_image,
    log_decision,
    log_pans,
    log_pinhole,
    log_viewpoints,
    send_poses,
    slab_image,
)
from opal_explore.viz.rerun_log.stream import require_rerun
from opal_explore.viz.rerun_log.tiles import MapTiles, TraceLog, log_map

if TYPE_CHECKING:
    from opal_explore.grid import GridSpec
    from opal_explore.world.scene import Scene


def _read_csv(path: Path) -> np.ndarray:
    try:
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except OSError as exc:
        raise OpalInputError(f"run folder {path.parent}: no {path.name}") from exc


def read_decisions(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        raise OpalInputError(f"run folder {path.parent}: no {path.name}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def replay_run(folder: str | Path, rec, *, log_every: int = ViewConfig.log_every, scene: Scene | None = None,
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
        from opal_explore.camera import CameraModel
        from opal_explore.config import make_config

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
