"""A sweep's order and its end (issue 19, item 4): longest missions first, and an ETA.

A sweep of many runs on W workers ends when its last run does; flown in the store's order (run
index first), a long mission started last leaves the other workers idle for minutes. So the
runs of each run index go longest first (the longest-processing-time rule, within each run
index so that an interrupted sweep still has every method's first runs): the sweep ends on the
short missions, the last worker's lone tail at most one short mission long.

How long is a mission? Wall time is almost all sensing, frames at a fixed rate over the
simulated flight, and the flight grows with the space to explore: the cost model is the
method's factor (``config.ScheduleConfig``, wall seconds per m³ of free space on one quiet core)
times the scene's free volume (voxels not occupied in the exploration box). The factors were
calibrated from measured runs; a sweep that finds finished runs in its store (a resume, an
extension) rescales the model by what they took: a (scene, method) already measured gets the
median of its runs' ``wall_s``, every other the model times the median measured / modelled
ratio (the machine's speed today). The ETA does the same with the runs that finish meanwhile.
"""

from __future__ import annotations

import contextlib
import heapq
import statistics
import time
from collections import deque
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from opal_explore.config import ScheduleConfig
from opal_explore.evaluation.tasks import RunTask
from opal_explore.world.scene import Scene

Key = tuple[str, str, int]  # (scene, method, run)


def free_volume_m3(scene: Scene) -> float:
    """The scene's free space: voxels of the exploration box not occupied, in m³."""
    return float(scene.occupied.size - np.count_nonzero(scene.occupied)) * scene.grid.resolution ** 3


def method_factor(method: str, cfg: ScheduleConfig) -> float:
    """Wall seconds per m³ of free space of a method's mission (canonical method names)."""
    if method.startswith(("opal-v@", "opal-of@", "opal-l@")):
        return cfg.model_s_per_m3
    for family in ("eden", "falcon", "fuel", "oracle"):
        if method == family or method.startswith(family + "@"):
            return float(getattr(cfg, f"{family}_s_per_m3"))
    return cfg.opal_s_per_m3  # OPAL without a model, and any other method


def model_seconds(volume_m3: float, method: str, cfg: ScheduleConfig) -> float:
    """The cost model: one mission's wall seconds on one quiet core."""
    return method_factor(method, cfg) * volume_m3


def _measured_wall(records: Mapping[Key, Any]) -> dict[tuple[str, str], list[float]]:
    """Wall seconds of the finished runs, by (scene, method)."""
    out: dict[tuple[str, str], list[float]] = {}
    for (s, m, _), rec in records.items():
        wall = (rec.metrics or {}).get("wall_s") if rec.status == "done" else None
        if isinstance(wall, int | float) and wall > 0:
            out.setdefault((s, m), []).append(float(wall))
    return out


def estimate_seconds(tasks: Iterable[RunTask], scenes: Mapping[str, Scene], records: Mapping[Key, Any],
                     cfg: ScheduleConfig | None = None) -> dict[Key, float]:
    """Each task's expected wall seconds: the median of its (scene, method)'s measured runs when
    the store has some, else the cost model rescaled by the measured runs of other cells."""
    cfg = cfg or ScheduleConfig()
    volumes = {name: free_volume_m3(scene) for name, scene in scenes.items()}
    measured = _measured_wall(records)
    ratios = [w / model_seconds(volumes[s], m, cfg) for (s, m), walls in measured.items() if s in volumes
              for w in walls if model_seconds(volumes[s], m, cfg) > 0]
    scale = statistics.median(ratios) if ratios else 1.0
    out: dict[Key, float] = {}
    for t in tasks:
        walls = measured.get((t.scene, t.method))
        out[(t.scene, t.method, t.run)] = (statistics.median(walls) if walls
                                           else scale * model_seconds(volumes[t.scene], t.method, cfg))
    return out


def longest_first(tasks: list[RunTask], estimates: Mapping[Key, float]) -> list[RunTask]:
    """The tasks by run index, and within a run index longest first (ties keep their order)."""
    return sorted(tasks, key=lambda t: (t.run, -estimates[(t.scene, t.method, t.run)]))


class StudyClock:
    """The ETA of a sweep: its remaining runs laid out on the workers as the backends hand them
    out (in order, each to the first worker free), at the estimated durations rescaled by how
    the finished runs compared with theirs.

    The clock follows the dispatch: the first W runs start when it starts, and each finished run
    frees its worker for the next in the order. A run in flight is expected to end ``ratio ·
    estimate`` after its start (or now, when it is already late), ``ratio`` = Σ runner seconds
    of the finished runs / Σ of their estimates (1 before the first); the queue is then dealt to
    the earliest free worker, and the ETA is when the last one ends."""

    def __init__(self, order: Iterable[Key], estimates: Mapping[Key, float], workers: int) -> None:
        self.estimates = dict(estimates)
        self.workers = max(1, workers)
        self.queue: deque[Key] = deque(order)
        self.running: dict[Key, float] = {}  # key -> when it started (time.monotonic)
        self._est_done = 0.0
        self._actual_done = 0.0
        self._fill(self.workers)

    def _fill(self, workers: int) -> None:
        now = time.monotonic()
        while self.queue and len(self.running) < workers:
            self.running[self.queue.popleft()] = now

    def finished(self, key: Key, runner_s: float, workers: int | None = None) -> None:
        """A run ended (done or failed) after ``runner_s`` seconds in its worker."""
        if self.running.pop(key, None) is None:
            with contextlib.suppress(ValueError):
                self.queue.remove(key)  # ended before the clock saw it start
        est = self.estimates.get(key, 0.0)
        if est > 0 and runner_s > 0:
            self._est_done += est
            self._actual_done += runner_s
        self._fill(max(1, workers or self.workers))

    @property
    def ratio(self) -> float:
        return self._actual_done / self._est_done if self._est_done > 0 else 1.0

    def eta_s(self, workers: int | None = None) -> float:
        w = max(1, workers or self.workers)
        now, r = time.monotonic(), self.ratio
        free = [max(0.0, r * self.estimates.get(k, 0.0) - (now - t)) for k, t in self.running.items()]
        free += [0.0] * max(0, w - len(free))
        heapq.heapify(free)
        for k in self.queue:
            heapq.heappush(free, heapq.heappop(free) + r * self.estimates.get(k, 0.0))
        return max(free) if free else 0.0


def format_eta(seconds: float) -> str:
    """``ETA 12m30s (21:43)``: the time left and the wall-clock time of the end."""
    s = int(round(seconds))
    left = f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")
    return f"ETA {left} ({time.strftime('%H:%M', time.localtime(time.time() + seconds))})"
