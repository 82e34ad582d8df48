"""Helpers of the benchmark scripts: benchmark scenes from the user cache and one mission run as plain data."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def shared_scene(name: str) -> str:
    """The YAML of a benchmark scene fetched into the user cache (``opal scenes fetch NAME``,
    world/registry.py); stops the script with the command that provides it when it is not there."""
    from opal_explore.world.registry import fetched_yaml, not_fetched_message

    path = fetched_yaml(name)
    if path is None:
        raise SystemExit(f"benchmarks: {not_fetched_message(name)}")
    return str(path)


def run_mission(scene_spec: str, method: str, start_index: int = 0, seed: int = 0,
                sets: list[str] | None = None, out: str | None = None) -> dict:
    """One mission; its metrics plus the scene load time. Writes the run folder when ``out``."""
    from opal_explore.config import make_config
    from opal_explore.evaluation.run import explore_metrics
    from opal_explore.world import load_scene

    cfg = make_config(sets=sets)
    t0 = time.perf_counter()
    scene = load_scene(scene_spec, resolution_m=cfg.map.resolution_m)
    load_s = time.perf_counter() - t0
    m = explore_metrics(scene, method, cfg, start_index=start_index, seed=seed, out=out)
    m["load_s"] = round(load_s, 2)
    return m


def add_run_options(ap: argparse.ArgumentParser, methods: list[str], starts: str, scenes: str | None,
                    scenes_help: str) -> None:
    """The options of a benchmark that flies scenes x methods x starts into run folders (or reads
    them back with ``--from``): workers, starts, methods, scenes, --from, --out, --set."""
    from opal_explore.config import usable_cpus

    ap.add_argument("--workers", type=int, default=usable_cpus(),
                    help="missions at once (default: the CPUs this process may use, %(default)s)")
    ap.add_argument("--starts", default=starts, help=f"start indices; start K flies with seed K (default {starts})")
    ap.add_argument("--methods", default=",".join(methods))
    ap.add_argument("--scenes", default=scenes, help=scenes_help)
    ap.add_argument("--from", dest="from_dir", default=None, help="read run folders instead of flying")
    ap.add_argument("--out", default=None, help="where the run folders go (default: a temporary folder)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one setting for every run (repeatable), as opal explore --set")


def run_job(job: tuple) -> tuple:
    """``(scene, method, start, out, sets)`` flown (start K with seed K): ``(scene, method, start, metrics)``."""
    scene, method, start, out, sets = job
    flown = method.partition("~")[0]  # a METHOD~SENSOR row (pan_policies.py) flies METHOD; its sets name the sensor
    return scene, method, start, run_mission(scene, flown, start_index=start, seed=start, sets=sets, out=out)


def fly_jobs(jobs: list[tuple], workers: int, name: Callable[[str], str] = str) -> list[tuple]:
    """Every job of :func:`run_job` in a process pool, one progress line each on stderr."""
    results = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, r in enumerate(pool.map(run_job, jobs), 1):
            results.append(r)
            print(f"[{i}/{len(jobs)}] {name(r[0])} {r[1]} start {r[2]}: {r[3]['distance_m']:.1f} m, "
                  f"{r[3]['time_elapsed_s']:.1f} s, {r[3]['coverage_pct']:.2f} %", file=sys.stderr, flush=True)
    return results
