"""Sweeps: scenes × methods × runs, on a local process pool or a Ray cluster, resumable.

Run r of every method on a scene starts at the scene's start r mod 25 with seed r (the
paper: 25 valid starts a map, 50 runs, the same start for a given map and run index). The
start lists are computed once and stored in the result store (``store.py``), so that every
method and every later extension of the sweep uses the same.

The parent process loads each scene once, owns the result store and schedules; workers
receive the scene objects once each and fly the missions. A failing run (an exception, the
per-run wall-time limit, a worker that died) is recorded and the sweep goes on. This module
schedules and records; a run as a task is ``tasks.py``, the backends are ``pool.py`` (local
processes) and ``ray_backend.py``; ``opal bench`` is ``cli/bench.py``.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from opal_explore import warmup
from opal_explore.config import Config, SweepConfig, make_config, usable_cpus
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.experiments import Experiment, canonical_method, check_methods, dedupe
from opal_explore.evaluation.pool import ProcessPoolBackend
from opal_explore.evaluation.ray_backend import RayBackend
from opal_explore.evaluation.schedule import StudyClock, estimate_seconds, format_eta, longest_first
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
from opal_explore.evaluation.tasks import Runner, RunTask, TaskOutcome, default_runner
from opal_explore.world.scene import Scene


@dataclass
class SweepRequest:
    """What ``opal bench`` asks for."""

    out: Path
    scenes: tuple[str, ...]
    methods: tuple[str, ...]  # any spelling; stored canonical (nearest -> opal-nf@global)
    runs: int
    profile: str = Config.profile
    config_path: str | None = None
    sets: tuple[str, ...] = ()
    experiment: Experiment | None = None
    reference: str | None = None
    skip_missing: bool = False
    retry_failed: bool = False
    workers: int | None = None  # default: the CPUs this process may use (config.usable_cpus)
    backend: str = "process"  # "process" | "ray"
    address: str | None = None  # Ray cluster address ("auto"), or None for a local instance
    time_limit_s: float | None = SweepConfig.time_limit_s  # wall time a run may take; None or 0: no limit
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
    retried: int = 0  # runs sent again after their Ray node or worker was lost (each recorded once)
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
    cfg, runnable = _check_model_methods(req, cfg, runnable, missing, say)
    if missing and not req.skip_missing:
        by_reason: dict[str, list[str]] = {}
        for m, why in missing.items():
            by_reason.setdefault(why, []).append(m)
        names = "; ".join(f"{', '.join(ms)} ({why})" for why, ms in by_reason.items())
        raise OpalInputError(f"methods not available: {names}; the sweep did not start "
                             f"(--skip-missing runs the other {len(runnable)})")
    if not runnable:
        raise OpalInputError("none of the methods can run in this version: nothing to do")

    workers = req.workers or usable_cpus()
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


def fallback_flagged(out: Path) -> int:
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
                         say: Callable[[str], None]) -> tuple[Config, tuple[str, ...]]:
    """The language-model methods share one answer cache (``llm.cache_dir``, default
    ``OUT/llm-cache``) and are checked once here (extra, key, server): when the model cannot be
    used they are missing, with the reason. Returns the settings (with that cache folder) and
    the methods left runnable."""
    from opal_explore.strategies.registry import is_model_method

    model = [m for m in runnable if is_model_method(m)]
    if not model:
        return cfg, runnable
    if not cfg.llm.cache_dir:
        cfg = replace(cfg, llm=replace(cfg.llm, cache_dir=str((req.out / "llm-cache").expanduser().resolve())))
    from opal_explore.llm import open_client

    try:
        open_client(cfg.llm, say=say)
    except OpalInputError as exc:
        for m in model:
            missing[m] = str(exc)
        return cfg, tuple(m for m in runnable if m not in model)
    return cfg, runnable


def _run_locked(req: SweepRequest, runner: Runner, say: Callable[[str], None], store: ResultStore,
                stored: SweepDefinition | None, cfg: Config, runnable: tuple[str, ...],
                missing: dict[str, str], backend: Any, t_start: float, cpu_start: float) -> SweepSummary:
    from opal_explore.io import check_writable

    store.check_results_csv(stored)
    if stored is None:
        check_writable(req.out)
    loaded = _load_scenes(req, cfg)
    definition = _definition(req, cfg, loaded, stored, runnable, missing)
    records = store.scan(definition) if stored is not None else {}

    # Checked: from here on the folder is written.
    store.lock()
    store.write_definition(definition)
    store.clean_stale()
    store.write_results(records, definition)
    setup_s = time.perf_counter() - t_start

    scenes = {name: scene for name, (_, scene) in loaded.items()}
    pending = _pending(req, store, definition, scenes, runnable, records)
    estimates = estimate_seconds(pending, scenes, records)
    pending = longest_first(pending, estimates)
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
        + (" on Ray" if req.backend == "ray" and pending else "")
        + (f", longest first: about {sum(estimates.values()) / 60.0:.0f} min of missions (estimated)"
           if pending else ""))

    summary = SweepSummary(out=req.out, total=total, done=done0, failed=failed0, ran=0, left_out=dict(missing),
                           setup_s=setup_s)
    if pending and runner is default_runner and not warmup.is_warm():
        warmup.warm_up(say=say)  # once here, two processes at once; the workers then load them
    if pending:
        _fly(req, backend, pending, estimates, scenes, cfg, runner, store, definition, records, summary, counts, say)
    summary.done, summary.failed = counts()
    summary.wall_s = time.perf_counter() - t_start
    summary.parent_cpu_s = time.process_time() - cpu_start
    return summary


def _load_scenes(req: SweepRequest, cfg: Config) -> dict[str, tuple[str, Scene]]:
    """Every scene of the request, once each, by name: ``{name: (spec, scene)}``."""
    from opal_explore.world import load_scene

    loaded: dict[str, tuple[str, Scene]] = {}
    for spec in dedupe(_resolve_spec(s) for s in req.scenes):
        scene = load_scene(spec, resolution_m=cfg.map.resolution_m)
        _scene_name_check(loaded, spec, scene)
        loaded[scene.name] = (spec, scene)
    return loaded


def _definition(req: SweepRequest, cfg: Config, loaded: dict[str, tuple[str, Scene]],
                stored: SweepDefinition | None, runnable: tuple[str, ...],
                missing: dict[str, str]) -> SweepDefinition:
    """The request's sweep definition merged with the stored one (OpalInputError when they clash)."""
    exp = req.experiment
    new = SweepDefinition(
        config=cfg.to_dict(),
        scenes={name: definition_scene(name, spec, scene, stored) for name, (spec, scene) in loaded.items()},
        methods=list(runnable), runs=req.runs, profile=cfg.profile, sets=list(req.sets),
        experiments=[exp.name] if exp else [],
        reference=req.reference or (exp.reference if exp else None),
        table=list(exp.table) if exp else None, figures=list(exp.figures) if exp else None,
        left_out=dict(missing))
    return merge_definitions(stored, new, req.out)


def _pending(req: SweepRequest, store: ResultStore, definition: SweepDefinition, scenes: dict[str, Scene],
             runnable: tuple[str, ...], records: dict) -> list[RunTask]:
    """The runs still to fly, as tasks: run r from the scene's stored start r mod 25 with seed r."""
    pending = []
    for s, m, r in iter_pending(definition, scenes, runnable, req.runs, records, req.retry_failed):
        start = definition.scenes[s].starts[run_start_index(r)]
        pending.append(RunTask(scene=s, method=m, run=r, start_index=run_start_index(r),
                               start_xyz=(start[0], start[1], start[2]), seed=run_seed(r),
                               out=str(store.run_dir(s, m, r).resolve())))
    return pending


def _fly(req: SweepRequest, backend: Any, pending: list[RunTask], estimates: dict[tuple[str, str, int], float],
         scenes: dict[str, Scene], cfg: Config, runner: Runner, store: ResultStore, definition: SweepDefinition,
         records: dict, summary: SweepSummary, counts: Callable[[], tuple[int, int]],
         say: Callable[[str], None]) -> None:
    """Run the pending tasks on the backend (in the order given: longest first), recording each
    outcome as it comes (results.csv rewritten each time); the progress bar shows the ETA of
    ``schedule.StudyClock``. Ctrl-C stops the sweep with what is recorded kept."""
    def workers() -> int:
        return getattr(backend, "capacity", None) or getattr(backend, "workers", None) or 1

    clock = StudyClock([(t.scene, t.method, t.run) for t in pending], estimates, workers())

    def status() -> str:
        d, f = counts()
        return f"{d} done, {f} failed, {format_eta(clock.eta_s(workers()))}"

    bar = None
    if req.progress:
        from tqdm import tqdm

        done0, failed0 = counts()
        bar = tqdm(total=summary.total, initial=done0 + failed0, desc=status(), unit="run", mininterval=0.5,
                   bar_format="runs {n}/{total} |{bar}| {desc} [{elapsed}]")
    try:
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
                clock.finished(rec.key, outcome.runner_s, workers())
                if rec.status == "failed":
                    say(f"run failed: {rec.scene} / {rec.method} / run {rec.run}: {rec.error}")
                if bar is not None:
                    bar.set_description_str(status(), refresh=False)
                    bar.update(1)
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        if bar is not None:
            bar.close()
        summary.worker_startup_s = backend.startup_s
        summary.retried = getattr(backend, "retried", 0)
        if summary.retried:
            say(f"{summary.retried} run(s) sent to another worker after their Ray node or worker was lost")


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
