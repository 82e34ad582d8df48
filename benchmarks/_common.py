"""Shared helpers of the benchmark scripts: scene paths and one mission run as plain data."""

from __future__ import annotations

import os
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _shared_scenes() -> Path:
    """``OPAL_SHARED_SCENES``, else the first ``shared/scenes`` beside the checkout or a parent,
    else the workspace's ``/work/shared/scenes`` (the FALCON scenes are read in place)."""
    env = os.environ.get("OPAL_SHARED_SCENES")
    if env:
        return Path(env)
    for c in [p / "shared" / "scenes" for p in REPO.parents] + [Path("/work/shared/scenes")]:
        if (c / "complex_office.yaml").is_file():
            return c
    return REPO.parent / "shared" / "scenes"


SHARED_SCENES = _shared_scenes()


def shared_scene(name: str) -> str:
    return str(SHARED_SCENES / f"{name}.yaml")


def run_mission(scene_spec: str, method: str, start_index: int = 0, seed: int = 0,
                sets: list[str] | None = None, out: str | None = None) -> dict:
    """One mission; its metrics plus the scene load time. Writes the run folder when ``out``."""
    from opal_explore.config import make_config
    from opal_explore.sim.run import explore_metrics
    from opal_explore.world import load_scene

    cfg = make_config(sets=sets)
    t0 = time.perf_counter()
    scene = load_scene(scene_spec, resolution_m=cfg.map.resolution_m)
    load_s = time.perf_counter() - t0
    m = explore_metrics(scene, method, cfg, start_index=start_index, seed=seed, out=out)
    m["load_s"] = round(load_s, 2)
    return m
