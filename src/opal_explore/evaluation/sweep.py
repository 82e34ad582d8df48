"""Sweeps: scenes × methods × runs, on a local process pool or a Ray cluster, resumable.

Run r of every method on a scene starts at the scene's start r mod 25 with seed r (the
paper: 25 valid starts a map, 50 runs, the same start for a given map and run index). The
start lists are computed once and stored in the result store (``store.py``), so that every
method and every later extension of the sweep uses the same.

The parent process loads each scene once, owns the result store and schedules; workers
receive the scene objects once each and fly the missions. A failing run (an exception, the
per-run wall-time limit, a worker that died) is recorded and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from opal_explore import compiled
from opal_explore.config import Config, make_config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.experiments import Experiment, canonical_method, check_methods, dedupe
from opal_explore.evaluation.store import (
    ResultStore,
    RunRecord,
    SweepDefinition,
    definition_scene,
    iter_pending,
    merge_definitions,
    run_seed,
    run_start_index,
)
from opal_explore.world.scene import Scene

Runner = Callable[..., Any]  # the signature of opal_explore.sim.run.explore_metrics


def default_runner(scene: Scene, method: str, cfg: Config, **kwargs: Any) -> dict[str, Any]:
    """``explore_metrics``, imported in the worker."""
    from opal_explore.sim.run import explore_metrics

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


def _single_thread_env() -> dict[str, str]:
    """One BLAS/numba thread per worker: the pool owns the parallelism."""
    return {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                             "NUMBA_NUM_THREADS")}


# ---------------------------------------------------------------- local process pool

# What a worker imports before its first run: the fork server imports it once, and every worker
# (a new one after a crash or a time limit too) starts as a fork of it, in milliseconds instead of
# the second or two a fresh interpreter needs for numpy, numba and scipy.
WORKER_PRELOAD = ("opal_explore.sim.run", "opal_explore.evaluation.sweep")


def _worker_context(runner: Runner):
    """The multiprocessing context for pool workers: a fork server where the platform has one
    (no fork of this process, which may hold threads, scenes and a model client), else spawn.
    A runner defined in a script's ``__main__`` needs spawn, which imports the script in the
    worker (the fork server does not)."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods() or getattr(runner, "__module__", "") == "__main__":
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(WORKER_PRELOAD))
    return ctx


def _watch_parent(sweep_pid: int) -> None:
    """End this worker when the sweep process dies (a killed sweep must not leave runs going).
    A worker forked by the fork server is the server's child, and the server ends with the
    sweep, so a change of parent or a vanished sweep process both mean: stop."""
    parent = os.getppid()
    while True:
        if os.getppid() != parent:
            os._exit(1)
        try:
            os.kill(sweep_pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # alive, as another user's process: not ours to judge
            pass
        time.sleep(0.5)


def _worker_main(conn, parent_pid: int) -> None:
    """A pool worker: setup (config, runner), scenes, then tasks, until told to stop."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    scenes: dict[str, Scene] = {}
    cfg: Config | None = None
    runner: Runner | None = None
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "context":  # the sweep's environment, folder and import path of now
            env, folder, path = msg[1], msg[2], msg[3]
            os.environ.clear()
            os.environ.update(env)
            os.chdir(folder)
            sys.path[:] = path
        elif msg[0] == "setup":
            cfg, runner = msg[1], msg[2]
            conn.send(("setup_done",))
        elif msg[0] == "scene":
            scenes[msg[1]] = msg[2]
        elif msg[0] == "task":
            t_task = time.perf_counter()
            task: RunTask = msg[1]
            assert cfg is not None and runner is not None
            outcome = execute(task, scenes[task.scene], cfg, runner, task.out)
            outcome.task_s = time.perf_counter() - t_task
            conn.send(("outcome", outcome))
        else:
            return


@dataclass
class _Worker:
    proc: Any
    conn: Any
    scenes: set[str] = field(default_factory=set)
    task: RunTask | None = None
    deadline: float = float("inf")
    ready: bool = False  # set up (imports done, config and runner received)
    spawned: float = field(default_factory=time.monotonic)


class ProcessPoolBackend:
    """Long-lived worker processes (forks of a fork server), one run at a time each; kills a
    run past its time limit and replaces a worker that died."""

    def __init__(self, workers: int, time_limit_s: float | None = None) -> None:
        if workers < 1:
            raise OpalInputError(f"--workers {workers}: need at least 1")
        self.workers = workers
        self.time_limit_s = time_limit_s
        self.startup_s = 0.0  # summed worker start-up (interpreter, imports, setup)

    def _spawn(self, ctx, cfg: Config, runner: Runner) -> _Worker:
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        saved = {k: os.environ.get(k) for k in _single_thread_env()}
        os.environ.update(_single_thread_env())
        try:
            proc = ctx.Process(target=_worker_main, args=(child_conn, os.getpid()), daemon=True)
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child_conn.close()
        # a forked worker has the fork server's environment, folder and sys.path, which is
        # this process's as it was when the server started: send today's (spawn does the same)
        parent_conn.send(("context", {**os.environ, **_single_thread_env()}, os.getcwd(), list(sys.path)))
        parent_conn.send(("setup", cfg, runner))
        return _Worker(proc, parent_conn)

    def run(self, tasks: list[RunTask], scenes: Mapping[str, Scene], cfg: Config,
            runner: Runner) -> Iterator[TaskOutcome]:
        from multiprocessing.connection import wait

        ctx = _worker_context(runner)
        queue = deque(tasks)
        pool: list[_Worker] = []
        try:
            for _ in range(min(self.workers, len(queue))):
                pool.append(self._spawn(ctx, cfg, runner))
            while queue or any(w.task is not None for w in pool):
                for w in pool:
                    if w.task is None and queue:
                        task = queue.popleft()
                        w.task = task
                        with contextlib.suppress(OSError):  # a dead worker shows at its sentinel
                            if task.scene not in w.scenes:
                                w.conn.send(("scene", task.scene, scenes[task.scene]))
                                w.scenes.add(task.scene)
                            w.conn.send(("task", task))
                        w.deadline = (time.monotonic() + self.time_limit_s) if self.time_limit_s else float("inf")
                if not pool:  # every worker died and nothing is queued
                    break
                timeout = max(0.0, min(w.deadline for w in pool) - time.monotonic())
                ready = wait([w.conn for w in pool] + [w.proc.sentinel for w in pool],
                             timeout=None if timeout == float("inf") else timeout)
                for w in list(pool):
                    died = False
                    if w.conn in ready:
                        try:
                            msg = w.conn.recv()
                        except (EOFError, OSError):
                            died = True
                        else:
                            if msg[0] == "setup_done":
                                self.startup_s += time.monotonic() - w.spawned
                                w.ready = True
                            elif msg[0] == "outcome":
                                w.task, w.deadline = None, float("inf")
                                yield msg[1]
                    elif w.proc.sentinel in ready:
                        died = True
                    timed_out = not died and w.task is not None and time.monotonic() >= w.deadline
                    if not (died or timed_out):
                        continue
                    task, w.task = w.task, None
                    self._stop(w)
                    if died and not w.ready:
                        raise RuntimeError(
                            f"a sweep worker could not start (exit code {w.proc.exitcode}): a script that "
                            "runs a sweep must guard it with if __name__ == '__main__'")
                    pool.remove(w)
                    if queue:
                        pool.append(self._spawn(ctx, cfg, runner))
                    if task is None:
                        continue
                    if died:
                        yield TaskOutcome(task, "failed", kind="worker_died",
                                          error=f"the worker process died (exit code {w.proc.exitcode})")
                    else:
                        yield TaskOutcome(task, "failed", kind="time_limit",
                                          error=f"time limit: the run took more than {self.time_limit_s:g} s "
                                                "of wall time")
        finally:
            for w in pool:
                with contextlib.suppress(OSError, ValueError):
                    if w.task is None:
                        w.conn.send(("stop",))
            for w in pool:
                if w.task is not None:
                    self._stop(w)
                else:
                    w.proc.join(2)
                    if w.proc.is_alive():
                        self._stop(w)
                with contextlib.suppress(OSError):
                    w.conn.close()

    @staticmethod
    def _stop(w: _Worker) -> None:
        if w.proc.is_alive():
            w.proc.kill()
        w.proc.join(5)


# ---------------------------------------------------------------- Ray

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
                         runtime_env={"env_vars": _single_thread_env()})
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


# ---------------------------------------------------------------- the sweep


@dataclass
class SweepRequest:
    """What ``opal bench`` asks for."""

    out: Path
    scenes: tuple[str, ...]
    methods: tuple[str, ...]  # any spelling; stored canonical (nearest -> opal-nf@global)
    runs: int
    profile: str = "falcon-sim"
    config_path: str | None = None
    sets: tuple[str, ...] = ()
    experiment: Experiment | None = None
    reference: str | None = None
    skip_missing: bool = False
    retry_failed: bool = False
    workers: int | None = None  # default: the number of cores
    backend: str = "process"  # "process" | "ray"
    address: str | None = None  # Ray cluster address ("auto"), or None for a local instance
    time_limit_s: float | None = 3600.0  # wall time a run may take; None or 0: no limit
    progress: bool = True


def request_for(experiment: Experiment | None, out: str | Path, *, scenes: tuple[str, ...] | None = None,
                methods: tuple[str, ...] | None = None, runs: int | None = None, **kwargs: Any) -> SweepRequest:
    """A request from an experiment (its scenes, methods, runs, settings), overridden by the
    explicit ``scenes``/``methods``/``runs``; without an experiment those are required."""
    if experiment is None:
        if not scenes or not methods:
            raise OpalInputError("give --experiment NAME, or --scenes and --methods")
        return SweepRequest(out=Path(out), scenes=scenes, methods=methods, runs=runs or 1, **kwargs)
    kwargs.setdefault("profile", experiment.profile)
    sets = tuple(experiment.sets) + tuple(kwargs.pop("sets", ()))
    return SweepRequest(out=Path(out), scenes=scenes or experiment.scenes, methods=methods or experiment.methods,
                        runs=runs or experiment.runs, experiment=experiment, sets=sets, **kwargs)


@dataclass
class SweepSummary:
    out: Path
    total: int  # runs of the requested sweep
    done: int
    failed: int
    ran: int  # runs flown by this call
    left_out: dict[str, str]  # methods skipped as missing -> reason
    wall_s: float = 0.0
    interrupted: bool = False
    # harness accounting (benchmarks/sweep.py): seconds
    setup_s: float = 0.0  # parent: scenes, starts, store checks before the first run
    store_s: float = 0.0  # parent: recording finished runs and rewriting results.csv
    parent_cpu_s: float = 0.0  # parent process CPU time over the whole sweep
    worker_startup_s: float = 0.0
    worker_overhead_s: float = 0.0  # in workers, outside the runner
    runner_s: float = 0.0  # in workers, inside the runner (the missions)


def _scene_name_check(loaded: dict[str, tuple[str, Scene]], spec: str, scene: Scene) -> None:
    if scene.name in loaded and loaded[scene.name][0] != spec:
        raise OpalInputError(f"scenes {loaded[scene.name][0]} and {spec} are both named {scene.name!r}: "
                             "results are stored by scene name; give one a different name")


def _resolve_spec(spec: str) -> str:
    """Built-in names stay; files become absolute paths (workers and later runs may start elsewhere)."""
    from opal_explore.world.builtin import BUILTINS

    name = spec[len("builtin:"):] if spec.startswith("builtin:") else spec
    if name in BUILTINS:
        return name
    path = Path(spec).expanduser()
    return str(path.resolve()) if path.exists() else spec


def run_sweep(req: SweepRequest, runner: Runner = default_runner,
              log: Callable[[str], None] | None = None) -> SweepSummary:
    """Run every missing run of the request into ``req.out``; resume and extend what is there.

    Everything is checked before anything is written: unknown methods or scenes, missing
    methods (unless ``skip_missing``), a folder holding another sweep, corrupt files.
    """
    say = log or (lambda s: print(s, file=sys.stderr))
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    runnable, missing = check_methods(dedupe(canonical_method(m) for m in req.methods))
    cfg = make_config(req.profile, req.config_path, list(req.sets))
    runnable = _check_model_methods(req, cfg, runnable, missing, say)
    if missing and not req.skip_missing:
        by_reason: dict[str, list[str]] = {}
        for m, why in missing.items():
            by_reason.setdefault(why, []).append(m)
        names = "; ".join(f"{', '.join(ms)} ({why})" for why, ms in by_reason.items())
        raise OpalInputError(f"methods not available: {names}; the sweep did not start "
                             f"(--skip-missing runs the other {len(runnable)})")
    if not runnable:
        raise OpalInputError("none of the methods can run in this version: nothing to do")

    workers = req.workers or os.cpu_count() or 1
    limit = req.time_limit_s if req.time_limit_s else None
    if req.backend == "process":
        backend: Any = ProcessPoolBackend(workers, time_limit_s=limit)
    elif req.backend == "ray":
        backend = RayBackend(req.address, workers=req.workers, time_limit_s=limit)
    else:
        raise OpalInputError(f"unknown backend {req.backend!r} (known: process, ray)")

    store = ResultStore(req.out)
    stored = store.read_definition()
    if stored is not None:
        store.lock()  # check under the lock: no other sweep writes here meanwhile
    try:
        return _run_locked(req, runner, say, store, stored, cfg, runnable, missing, backend, t_start, cpu_start)
    finally:
        store.unlock()


def _fallback_flagged(out: Path) -> int:
    """Finished runs of results.csv whose model answers fell back too often (llm_fallback_flag)."""
    from opal_explore.evaluation.store import RESULTS_FILE, read_results_csv

    path = Path(out) / RESULTS_FILE
    if not path.is_file():
        return 0
    try:
        rows = read_results_csv(path)
    except OpalInputError:
        return 0
    return sum(1 for r in rows if r.get("status") == "done" and r.get("llm_fallback_flag") == "true")


def _check_model_methods(req: SweepRequest, cfg: Config, runnable: tuple[str, ...], missing: dict[str, str],
                         say: Callable[[str], None]) -> tuple[str, ...]:
    """The language-model methods share one answer cache (``llm.cache_dir``, default
    ``OUT/llm-cache``) and are checked once here (extra, key, server): when the model cannot be
    used they are missing, with the reason. Returns the methods left runnable."""
    from opal_explore.strategies.registry import is_model_method

    model = [m for m in runnable if is_model_method(m)]
    if not model:
        return runnable
    if not cfg.llm.cache_dir:
        cfg.llm.cache_dir = str((req.out / "llm-cache").expanduser().resolve())
    from opal_explore.llm import open_client

    try:
        open_client(cfg.llm, say=say)
    except OpalInputError as exc:
        for m in model:
            missing[m] = str(exc)
        return tuple(m for m in runnable if m not in model)
    return runnable


def _run_locked(req: SweepRequest, runner: Runner, say: Callable[[str], None], store: ResultStore,
                stored: SweepDefinition | None, cfg: Config, runnable: tuple[str, ...],
                missing: dict[str, str], backend: Any, t_start: float, cpu_start: float) -> SweepSummary:
    from opal_explore.io import check_writable
    from opal_explore.world import load_scene

    store.check_results_csv(stored)
    if stored is None:
        check_writable(req.out)
    loaded: dict[str, tuple[str, Scene]] = {}
    for spec in dedupe(_resolve_spec(s) for s in req.scenes):
        scene = load_scene(spec, resolution_m=cfg.map.resolution_m)
        _scene_name_check(loaded, spec, scene)
        loaded[scene.name] = (spec, scene)
    exp = req.experiment
    new = SweepDefinition(
        config=cfg.to_dict(),
        scenes={name: definition_scene(name, spec, scene, stored) for name, (spec, scene) in loaded.items()},
        methods=list(runnable), runs=req.runs, profile=cfg.profile, sets=list(req.sets),
        experiments=[exp.name] if exp else [],
        reference=req.reference or (exp.reference if exp else None),
        table=list(exp.table) if exp else None, figures=list(exp.figures) if exp else None,
        left_out=dict(missing))
    definition = merge_definitions(stored, new, req.out)
    records = store.scan(definition) if stored is not None else {}

    # Checked: from here on the folder is written.
    store.lock()
    store.write_definition(definition)
    store.clean_stale()
    store.write_results(records, definition)
    setup_s = time.perf_counter() - t_start

    scenes = {name: scene for name, (_, scene) in loaded.items()}
    pending = []
    for s, m, r in iter_pending(definition, scenes, runnable, req.runs, records, req.retry_failed):
        start = definition.scenes[s].starts[run_start_index(r)]
        pending.append(RunTask(scene=s, method=m, run=r, start_index=run_start_index(r),
                               start_xyz=(start[0], start[1], start[2]), seed=run_seed(r),
                               out=str(store.run_dir(s, m, r).resolve())))
    keys = {(s, m, r) for s in scenes for m in runnable for r in range(req.runs)}
    total = len(keys)

    def counts() -> tuple[int, int]:
        d = sum(1 for k in keys if k in records and records[k].status == "done")
        f = sum(1 for k in keys if k in records and records[k].status == "failed")
        return d, f

    done0, failed0 = counts()
    workers = getattr(backend, "workers", None) or 0
    if missing:
        say(f"left out (not available): {', '.join(f'{m} ({why})' for m, why in missing.items())}")
    say(f"sweep {req.out}: {len(scenes)} scenes x {len(runnable)} methods x {req.runs} runs = {total} runs; "
        f"{done0} done, {failed0} failed before; {len(pending)} to run"
        + (f" on {min(workers, len(pending))} workers" if workers and pending else "")
        + (" on Ray" if req.backend == "ray" and pending else ""))

    summary = SweepSummary(out=req.out, total=total, done=done0, failed=failed0, ran=0, left_out=dict(missing),
                           setup_s=setup_s)
    if pending and runner is default_runner and not compiled.is_warm():
        compiled.warm_up(say=say)  # once here, two processes at once; the workers then load them

    bar = None
    if req.progress and pending:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=done0 + failed0, desc=f"{done0} done, {failed0} failed", unit="run",
                   mininterval=0.5, bar_format="runs {n}/{total} |{bar}| {desc} [{elapsed}<{remaining}]")
    try:
        if pending:
            with contextlib.closing(backend.run(pending, scenes, cfg, runner)) as outcomes:
                for outcome in outcomes:
                    t0 = time.perf_counter()
                    rec = _record(store, outcome)
                    records[rec.key] = rec
                    store.write_results(records, definition)
                    summary.store_s += time.perf_counter() - t0
                    summary.ran += 1
                    summary.runner_s += outcome.runner_s
                    summary.worker_overhead_s += max(0.0, outcome.task_s - outcome.runner_s)
                    if rec.status == "failed":
                        say(f"run failed: {rec.scene} / {rec.method} / run {rec.run}: {rec.error}")
                    if bar is not None:
                        d, f = counts()
                        bar.set_description_str(f"{d} done, {f} failed", refresh=False)
                        bar.update(1)
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        if bar is not None:
            bar.close()
        summary.worker_startup_s = backend.startup_s
    summary.done, summary.failed = counts()
    summary.wall_s = time.perf_counter() - t_start
    summary.parent_cpu_s = time.process_time() - cpu_start
    return summary


def _record(store: ResultStore, outcome: TaskOutcome) -> RunRecord:
    """Store a finished task: its run folder checked (written here when it ran elsewhere), or its
    failure as error.json. A run folder the runner left unreadable counts as a failure."""
    t = outcome.task
    if outcome.status == "done":
        try:
            if outcome.files is not None:
                store.write_files(t.scene, t.method, t.run, outcome.files)
            return store.read_run(t.scene, t.method, t.run)
        except OpalInputError as exc:
            outcome = TaskOutcome(t, "failed", kind="bad_run_folder", error=str(exc).split("; delete")[0],
                                  runner_s=outcome.runner_s, task_s=outcome.task_s)
    return store.write_failure(t.scene, t.method, t.run, outcome.error, outcome.kind,
                               {"start_index": t.start_index, "start_xyz": list(t.start_xyz), "seed": t.seed,
                                "runner_s": round(outcome.runner_s, 3), "traceback": outcome.traceback})


# ---------------------------------------------------------------- opal bench


def _split(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if not items:
        raise OpalInputError(f"expected a comma-separated list, got {text!r}")
    return items


def cmd_bench(args: Any) -> int:
    """``opal bench``: parse, run the sweep, say where the results are."""
    from opal_explore.evaluation.experiments import load_experiment, parse_methods

    experiment = load_experiment(args.experiment) if args.experiment else None
    if args.runs is not None and args.runs < 1:
        raise OpalInputError(f"--runs {args.runs}: need at least 1")
    if args.workers is not None and args.workers < 1:
        raise OpalInputError(f"--workers {args.workers}: need at least 1")
    if args.time_limit_s is not None and args.time_limit_s < 0:
        raise OpalInputError(f"--time-limit-s {args.time_limit_s:g}: must not be negative")
    methods = parse_methods(args.methods) if args.methods else None
    extra: dict[str, Any] = {}
    if args.profile:
        extra["profile"] = args.profile
    from opal_explore.cli import llm_sets

    req = request_for(experiment, args.out, scenes=_split(args.scenes), methods=methods, runs=args.runs,
                      config_path=args.config, sets=(*args.set, *llm_sets(args)), reference=args.reference,
                      skip_missing=args.skip_missing, retry_failed=args.retry_failed, workers=args.workers,
                      backend=args.backend, address=args.address, time_limit_s=args.time_limit_s or None,
                      progress=not args.quiet, **extra)
    summary = run_sweep(req)
    print(f"{summary.out}: {summary.done} of {summary.total} runs done, {summary.failed} failed"
          + (" (--retry-failed reruns them)" if summary.failed else "")
          + f"; {summary.ran} flown now in {summary.wall_s:.0f} s")
    print(f"  results   {summary.out / 'results.csv'}")
    flagged = _fallback_flagged(summary.out)
    if flagged:
        print(f"  warning   {flagged} model run(s) fell back to the NFP choice on more than "
              "llm.fallback_flag_share of their queries (results.csv llm_fallback_flag; † in the report)")
    if summary.interrupted:
        print("  interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    print(f"  report    opal report {summary.out}")
    return 0
