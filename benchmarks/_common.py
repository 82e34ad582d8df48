"""Helpers of the benchmark scripts: benchmark scenes from the user cache and one mission run as plain data."""

from __future__ import annotations

import time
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
