"""A fake mission runner for the sweep tests (test_evaluation_sweep.py, test_evaluation_ray.py,
and the sweep process test_evaluation_sweep.py starts): explore_metrics' signature, a small run
folder with a synthetic curve.csv whose terminal distance depends on the method and the run (so
AUC and d_max can be computed by hand). Sweep workers are separate processes and Ray workers
import it by name: the runner must live at module level in a module of its own, not in a test.

Environment switches: FAKE_CALLS (a file each call is logged to), FAKE_SLEEP_S, FAKE_FAIL,
FAKE_HANG, FAKE_DIE ("method:seed": raise, hang mid-write, or kill the worker on that run),
FAKE_DIE_ONCE ("method:seed:FLAGFILE": kill the worker on that run unless FLAGFILE exists, which
the dying call creates: the run's next attempt finishes).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from opal_explore.evaluation.sweep import SweepRequest
from opal_explore.io import RunFolder, atomic_write_json, write_csv

SCENE = "office-small"
METHODS = ("opal-nfp@10", "opal-nf@global")


def fake_terminal(method: str, seed: int) -> float:
    return 10.0 + 2.0 * (seed % 3) + (5.0 if method.startswith("opal-nfp") else 0.0)


def fake_curve(method: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Coverage rising linearly from 10 % to 90 % over the run's distance."""
    d = np.linspace(0.0, fake_terminal(method, seed), 11)
    return d, 10.0 + 80.0 * d / d[-1]


def _log_call(method: str, seed: int, start_xyz) -> None:
    log = os.environ.get("FAKE_CALLS")
    if log:
        with open(log, "a") as f:
            f.write(json.dumps({"method": method, "seed": seed, "start": [float(v) for v in start_xyz]}) + "\n")


def fake_runner(scene, method, cfg, *, start_index=None, start_xyz=None, seed=0, out=None, progress=None):
    _log_call(method, seed, start_xyz)
    if os.environ.get("FAKE_SLEEP_S"):
        time.sleep(float(os.environ["FAKE_SLEEP_S"]))
    fail = os.environ.get("FAKE_FAIL")  # "method:seed"
    if fail and fail == f"{method}:{seed}":
        raise RuntimeError(f"boom in {method} run {seed}")
    d, c = fake_curve(method, seed)
    metrics = {"scene": scene.name, "method": method, "start_index": None,
               "start_xyz": [float(v) for v in start_xyz], "seed": seed, "coverage_pct": float(c[-1]),
               "distance_m": float(d[-1]), "time_elapsed_s": 100.0 + seed, "time_exec_s": 60.0 + seed,
               "time_pan_s": 30.0, "time_compute_s": 10.0, "time_onboard_s": 5.0, "pans": 3,
               "branch_points": 3, "recoveries": 0, "collisions": 0, "finished_reason": "no_frontier",
               "wall_s": time.perf_counter() % 1.0, "strategy": {"tree_nodes": 3}}
    with RunFolder(out) as stage:
        atomic_write_json(Path(stage) / "metrics.json", metrics)
        if os.environ.get("FAKE_HANG") == f"{method}:{seed}":  # killed mid-write
            time.sleep(60)
        if os.environ.get("FAKE_DIE") == f"{method}:{seed}":
            os._exit(3)
        once = os.environ.get("FAKE_DIE_ONCE", "").split(":", 2)
        if once[:2] == [method, str(seed)] and not Path(once[2]).exists():
            Path(once[2]).touch()
            os._exit(3)
        write_csv(Path(stage) / "curve.csv", ["distance_m", "time_s", "coverage_pct"],
                  [(f"{a:.4f}", f"{a:.4f}", f"{b:.4f}") for a, b in zip(d, c, strict=True)])
    return metrics


def request(out: Path, **kw) -> SweepRequest:
    base = {"scenes": (SCENE,), "methods": METHODS, "runs": 3, "workers": 1, "progress": False,
            "time_limit_s": 60.0}
    base.update(kw)
    return SweepRequest(out=out, **base)
