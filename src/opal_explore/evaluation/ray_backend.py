"""The Ray backend of a sweep: the same runs as Ray tasks (one CPU each) on a local instance or
a cluster; run folders come back as bytes, so workers need no shared file system."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from collections import deque
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from opal_explore.config import Config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.tasks import Runner, RunTask, TaskOutcome, execute, single_thread_env
from opal_explore.world.scene import Scene

_RAY_SCENES: dict[str, Scene] = {}  # per Ray worker process: scenes already fetched


def _ray_execute(task: RunTask, scene_box: list, cfg: Config, runner: Runner) -> TaskOutcome:
    """A Ray task: fly into a local temporary folder and ship the run folder's files back, so
    that workers need no shared file system (nor the scene files: scenes come from the object
    store, fetched once per worker process)."""
    import ray

    t0 = time.perf_counter()
    name, ref = scene_box
    scene = _RAY_SCENES.get(name)
    if scene is None:
        scene = _RAY_SCENES[name] = ray.get(ref)
    tmp = Path(tempfile.mkdtemp(prefix="opal-run-"))
    try:
        out = tmp / "run"
        outcome = execute(task, scene, cfg, runner, out)
        if outcome.status == "done" and out.is_dir():
            outcome.files = {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
                             if p.is_file()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    outcome.task_s = time.perf_counter() - t0
    return outcome


class RayBackend:
    """The same runs as Ray tasks (one CPU each) on a local instance or a cluster (``address``)."""

    def __init__(self, address: str | None = None, workers: int | None = None,
                 time_limit_s: float | None = None) -> None:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise OpalInputError("--backend ray needs Ray: pip install 'opal-explore[ray]'")
        self.address = address
        self.workers = workers
        self.time_limit_s = time_limit_s
        self.startup_s = 0.0

    def run(self, tasks: list[RunTask], scenes: Mapping[str, Scene], cfg: Config,
            runner: Runner) -> Iterator[TaskOutcome]:
        import ray

        started_here = False
        if not ray.is_initialized():
            t0 = time.perf_counter()
            try:
                ray.init(address=self.address, include_dashboard=False, log_to_driver=False,
                         runtime_env={"env_vars": single_thread_env()})
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise OpalInputError(f"--backend ray: cannot reach Ray at {self.address or 'a new local instance'} "
                                     f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from exc
            self.startup_s += time.perf_counter() - t0
            started_here = True
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
        refs = {name: ray.put(scene) for name, scene in scenes.items()}
        cfg_ref, runner_ref = ray.put(cfg), ray.put(runner)
        capacity = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        queue = deque(tasks)
        inflight: dict[Any, tuple[RunTask, float]] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < capacity:
                    task = queue.popleft()
                    ref = remote.remote(task, [task.scene, refs[task.scene]], cfg_ref, runner_ref)
                    deadline = time.monotonic() + self.time_limit_s if self.time_limit_s else float("inf")
                    inflight[ref] = (task, deadline)
                timeout = max(0.0, min(d for _, d in inflight.values()) - time.monotonic())
                ready, _ = ray.wait(list(inflight), num_returns=1,
                                    timeout=None if timeout == float("inf") else timeout)
                for ref in ready:
                    task, _ = inflight.pop(ref)
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        text = str(exc).strip().splitlines()
                        yield TaskOutcome(task, "failed", kind="worker_died",
                                          error=f"Ray: {type(exc).__name__}: {text[0] if text else ''}")
                now = time.monotonic()
                for ref, (task, deadline) in list(inflight.items()):
                    if now >= deadline:
                        ray.cancel(ref, force=True)
                        del inflight[ref]
                        yield TaskOutcome(task, "failed", kind="time_limit",
                                          error=f"time limit: the run took more than {self.time_limit_s:g} s "
                                                "of wall time")
        finally:
            for ref in inflight:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()
