"""A sweep's order and its ETA (evaluation/schedule.py, issue 19 item 4): longest missions first
within each run index, the cost model rescaled by measured runs, and the clock's arithmetic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fake_sweep import fake_runner, request
from opal_explore.config import ScheduleConfig
from opal_explore.evaluation import schedule
from opal_explore.evaluation.schedule import (
    StudyClock,
    estimate_seconds,
    format_eta,
    free_volume_m3,
    longest_first,
    method_factor,
)
from opal_explore.evaluation.store import RunRecord
from opal_explore.evaluation.sweep import run_sweep
from opal_explore.evaluation.tasks import RunTask
from opal_explore.grid import GridSpec
from opal_explore.world.scene import Scene


def _scene(name: str, free_voxels: int) -> Scene:
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (10, 10, 10))
    occupied = np.ones(grid.shape, dtype=bool)
    occupied.reshape(-1)[:free_voxels] = False
    return Scene(name=name, grid=grid, occupied=occupied, colors=None, starts=np.zeros((1, 3)), source="test")


def _task(scene: str, method: str, run: int) -> RunTask:
    return RunTask(scene=scene, method=method, run=run, start_index=run, start_xyz=(0.0, 0.0, 0.0), seed=run,
                   out="/nowhere")


def test_free_volume_and_the_method_factors():
    assert free_volume_m3(_scene("a", 400)) == pytest.approx(0.4)  # 400 voxels of 1 litre
    cfg = ScheduleConfig()
    assert method_factor("opal-nfp@10", cfg) == method_factor("opal-nf@global", cfg) == cfg.opal_s_per_m3
    assert method_factor("opal-v@3.5", cfg) == cfg.model_s_per_m3
    assert method_factor("falcon", cfg) == cfg.falcon_s_per_m3
    assert method_factor("eden", cfg) == cfg.eden_s_per_m3
    assert method_factor("oracle", cfg) == cfg.oracle_s_per_m3


def test_estimates_follow_the_model_and_are_rescaled_by_measured_runs():
    cfg = ScheduleConfig(opal_s_per_m3=10.0, falcon_s_per_m3=30.0)
    scenes = {"big": _scene("big", 800), "small": _scene("small", 200)}
    tasks = [_task(s, m, r) for r in range(2) for s in scenes for m in ("opal-nfp@10", "falcon")]
    est = estimate_seconds(tasks, scenes, {}, cfg)
    assert est[("big", "opal-nfp@10", 0)] == pytest.approx(8.0)  # 10 s/m³ × 0.8 m³
    assert est[("small", "falcon", 1)] == pytest.approx(6.0)  # 30 s/m³ × 0.2 m³
    # Measured: big/opal-nfp@10 took 16 and 20 s (twice and 2.5 times the model): that cell gets the
    # median of its runs, the others the model times the median ratio (2.25).
    records = {("big", "opal-nfp@10", r): RunRecord("big", "opal-nfp@10", r, "done", metrics={"wall_s": w})
               for r, w in ((5, 16.0), (6, 20.0))}
    records[("big", "falcon", 7)] = RunRecord("big", "falcon", 7, "failed", error="boom")  # not a measure
    est = estimate_seconds(tasks, scenes, records, cfg)
    assert est[("big", "opal-nfp@10", 0)] == pytest.approx(18.0)
    assert est[("small", "falcon", 0)] == pytest.approx(6.0 * 2.25)
    assert est[("big", "falcon", 1)] == pytest.approx(24.0 * 2.25)


def test_longest_first_within_each_run_index():
    tasks = [_task("s", m, r) for r in range(2) for m in ("a", "b", "c")]
    est = {("s", "a", 0): 1.0, ("s", "b", 0): 5.0, ("s", "c", 0): 3.0,
           ("s", "a", 1): 2.0, ("s", "b", 1): 2.0, ("s", "c", 1): 9.0}
    order = [(t.method, t.run) for t in longest_first(tasks, est)]
    assert order == [("b", 0), ("c", 0), ("a", 0), ("c", 1), ("a", 1), ("b", 1)]  # ties keep their order


def test_the_clock_lays_the_runs_left_on_the_workers(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(schedule.time, "monotonic", lambda: now[0])
    order = [("s", "a", 0), ("s", "b", 0), ("s", "c", 0), ("s", "d", 0)]
    est = dict(zip(order, (40.0, 30.0, 20.0, 10.0), strict=True))
    clock = StudyClock(order, est, workers=2)
    # a and b start; c goes to b's worker at 30 s, d to a's at 40 s: the last ends at 50 s
    assert clock.eta_s() == pytest.approx(50.0)
    now[0] += 45.0  # b finished late, at 45 s (1.5 times its estimate); c starts now
    clock.finished(("s", "b", 0), 45.0)
    assert clock.ratio == pytest.approx(1.5)
    # a is late (60 s expected, 45 s gone: 15 s left), then d (15 s): 30 s; c: 30 s
    assert clock.eta_s() == pytest.approx(30.0)
    assert clock.eta_s(workers=1) == pytest.approx(30.0)  # both in flight already
    now[0] += 1000.0  # everything in flight overdue: d is left to fly, on the first worker free
    assert clock.eta_s() == pytest.approx(15.0)
    clock.finished(("s", "a", 0), 1045.0)
    assert clock.eta_s() == pytest.approx(clock.ratio * 10.0)  # d started at once, nothing gone yet
    assert format_eta(125.0).startswith("ETA 2m05s (") and format_eta(7300).startswith("ETA 2h01m (")


def test_a_sweep_flies_the_longest_missions_of_each_run_first(tmp_path, monkeypatch):
    log = tmp_path / "calls.jsonl"
    monkeypatch.setenv("FAKE_CALLS", str(log))
    # OPAL's factor is above EDEN's (its pans): on the same scene its runs go first
    assert method_factor("opal-nfp@10", ScheduleConfig()) > method_factor("eden", ScheduleConfig())
    summary = run_sweep(request(tmp_path / "q", methods=("eden", "opal-nfp@10"), runs=2, workers=1),
                        runner=fake_runner, log=lambda s: None)
    assert (summary.done, summary.failed) == (4, 0)
    calls = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(c["method"], c["seed"]) for c in calls] == [("opal-nfp@10", 0), ("eden", 0),
                                                         ("opal-nfp@10", 1), ("eden", 1)]
