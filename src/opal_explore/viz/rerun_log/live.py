"""A live mission in rerun: :class:`RerunLogger`, the mission observer, with its logging thread
beside the mission (the mission thread only takes snapshots)."""

from __future__ import annotations

import queue
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from opal_explore.config import ViewConfig
from opal_explore.errors import OpalInputError
from opal_explore.viz.rerun_log.entities import (
    CAMERA,
    POSE_BATCH,
    RGB_EVERY,
    SLAB,
    log_setup,
    set_time,
)
from opal_explore.viz.rerun_log.records import (
    depth_image,
    log_decision,
    log_ground_truth,
    log_pans,
    log_pinhole,
    send_poses,
    slab_image,
)
from opal_explore.viz.rerun_log.stream import require_rerun
from opal_explore.viz.rerun_log.tiles import FrontierTiles, MapTiles, TraceLog

if TYPE_CHECKING:
    from opal_explore.geometry import Pose
    from opal_explore.planning.trajectory import Trajectory
    from opal_explore.sim.mission import Mission


class _Worker:
    """One thread that does the logging (rerun's conversions, the tiles' numpy work, RGB frames)
    beside the mission, as RViz runs beside FUEL's planner: the mission thread only takes
    snapshots. Jobs run in order; a full queue makes the mission wait (nothing is dropped); an
    error in a job is raised again in the mission thread at the next put or at close."""

    def __init__(self, maxsize: int = ViewConfig.log_queue_jobs) -> None:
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

    def __init__(self, rec, *, log_every: int = ViewConfig.log_every, rgb: bool = True, ground_truth: bool = False,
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
