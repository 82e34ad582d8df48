"""The Ray backend of a sweep: the same runs as Ray tasks (one CPU each) on a local instance or
a cluster; run folders come back as bytes, so workers need no shared file system.

A cluster address is checked when the backend is made, before the sweep writes anything: an
address that does not accept a connection within ``ScheduleConfig.ray_probe_timeout_s`` is one
line and exit 2 (``ray.init`` itself would wait minutes). A run whose node or worker process
died (``NodeDiedError``, ``WorkerCrashedError``: a node stopped or lost mid-sweep) goes to the
cluster again, up to ``ray_node_lost_retries`` times, then it is recorded as failed (rerun with
``--retry-failed``); nothing of a lost attempt reaches the store, since a run folder comes back
only with a finished run, so a run is never recorded twice."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import time
from collections import deque
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from opal_explore.config import Config, ScheduleConfig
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
                 time_limit_s: float | None = None, schedule: ScheduleConfig | None = None) -> None:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise OpalInputError("--backend ray needs Ray: pip install 'opal-explore[ray]'")
        self.address = address
        self.workers = workers
        self.time_limit_s = time_limit_s
        self.schedule = schedule or ScheduleConfig()
        self.startup_s = 0.0
        self.capacity: int | None = workers  # runs at once: the cluster's CPUs once connected
        self.retried = 0  # runs sent again after their node or worker was lost
        probe_address(address, self.schedule.ray_probe_timeout_s)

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
        self.capacity = self.workers or _cluster_cpus()
        lost = (ray.exceptions.NodeDiedError, ray.exceptions.WorkerCrashedError)
        queue = deque(tasks)
        attempts: dict[RunTask, int] = {}
        inflight: dict[Any, tuple[RunTask, float]] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < self.capacity:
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
                        if isinstance(exc, lost) and attempts.get(task, 0) < self.schedule.ray_node_lost_retries:
                            attempts[task] = attempts.get(task, 0) + 1
                            self.retried += 1
                            queue.appendleft(task)  # to another worker, first in line
                            self.capacity = self.workers or _cluster_cpus()
                            continue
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


def _cluster_cpus() -> int:
    """CPUs of the cluster's live nodes (a node lost a moment ago may still be listed)."""
    import ray

    alive = [n for n in ray.nodes() if n.get("Alive")]
    cpus = sum(float(n.get("Resources", {}).get("CPU", 0.0)) for n in alive) if alive else \
        float(ray.cluster_resources().get("CPU", 1))
    return max(1, int(cpus))


def _host_port(address: str) -> tuple[str, int] | None:
    """``host:port`` of a cluster address (``ray://`` client addresses too), None if none."""
    text = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def probe_address(address: str | None, timeout_s: float) -> None:
    """OpalInputError (one line) when the Ray cluster the sweep would join does not answer: its
    address (``auto``: the one Ray finds, from ``RAY_ADDRESS`` or the last ``ray start``) does
    not accept a connection within ``timeout_s``. No address and no ``RAY_ADDRESS``: a local
    instance starts, nothing to check."""
    given = address or os.environ.get("RAY_ADDRESS") or None
    if given is None or given == "local":
        return
    where = given
    if given == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address

            where = canonicalize_bootstrap_address("auto") or ""
        except Exception as exc:  # no cluster found (ConnectionError), or Ray's internals moved
            text = str(exc).strip().splitlines()
            raise OpalInputError(f"--address auto: no running Ray cluster found "
                                 f"({text[0] if text else type(exc).__name__}); start one with 'ray start "
                                 "--head' or give its address") from exc
    hp = _host_port(where)
    if hp is None:
        raise OpalInputError(f"--address {given!r}: expected HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        with socket.create_connection(hp, timeout=timeout_s):
            pass
    except OSError as exc:
        raise OpalInputError(f"--address {given}: no Ray cluster answers at {hp[0]}:{hp[1]} "
                             f"({exc.strerror or type(exc).__name__}, {timeout_s:g} s): is 'ray start --head' "
                             "running there, and the port open?") from exc
