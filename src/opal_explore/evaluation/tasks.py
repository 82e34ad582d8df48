"""One run of a sweep as a task: what a backend ships to a worker (``RunTask``), what comes back
(``TaskOutcome``) and how a worker flies it (``execute``: an exception becomes a failed outcome).
Shared by the local pool (``pool.py``) and Ray (``ray_backend.py``)."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opal_explore.config import Config
from opal_explore.world.scene import Scene

Runner = Callable[..., Any]  # the signature of opal_explore.evaluation.run.explore_metrics


def default_runner(scene: Scene, method: str, cfg: Config, **kwargs: Any) -> dict[str, Any]:
    """``explore_metrics``, imported in the worker."""
    from opal_explore.evaluation.run import explore_metrics

    return explore_metrics(scene, method, cfg, **kwargs)


@dataclass(frozen=True)
class RunTask:
    scene: str
    method: str
    run: int
    start_index: int
    start_xyz: tuple[float, float, float]
    seed: int
    out: str  # the run folder (absolute)


@dataclass
class TaskOutcome:
    task: RunTask
    status: str  # "done" | "failed"
    kind: str = ""  # failure kind: exception | time_limit | worker_died
    error: str = ""
    traceback: str = ""
    runner_s: float = 0.0  # wall time inside the runner
    task_s: float = 0.0  # wall time of the whole task in the worker
    files: dict[str, bytes] | None = None  # the run folder's files, when it ran elsewhere (Ray)


def execute(task: RunTask, scene: Scene, cfg: Config, runner: Runner, out: str | Path) -> TaskOutcome:
    """Fly one run into the run folder ``out``; an exception becomes a failed outcome."""
    t0 = time.perf_counter()
    try:
        runner(scene, task.method, cfg, start_index=task.start_index,
               start_xyz=np.asarray(task.start_xyz, dtype=float), seed=task.seed, out=out)
    except Exception as exc:  # a failing run is recorded, the sweep goes on
        msg = str(exc).strip().splitlines()
        return TaskOutcome(task, "failed", kind="exception",
                           error=f"{type(exc).__name__}: {msg[0] if msg else ''}".rstrip(": "),
                           traceback=traceback.format_exc(), runner_s=time.perf_counter() - t0)
    return TaskOutcome(task, "done", runner_s=time.perf_counter() - t0)


def single_thread_env() -> dict[str, str]:
    """One BLAS/numba thread per worker: the pool owns the parallelism."""
    return {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                             "NUMBA_NUM_THREADS")}
