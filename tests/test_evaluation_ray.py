"""The Ray backend gives the same results.csv as the process pool (wall times aside), on a local
Ray instance started here. Skipped only when Ray is not installed (the dev extra installs it)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fake_sweep import fake_runner, request
from opal_explore.evaluation.store import WALL_COLUMNS, read_results_csv
from opal_explore.evaluation.sweep import run_sweep

ray = pytest.importorskip("ray")

TESTS = Path(__file__).resolve().parent


def _without_wall_times(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in rows]


def test_ray_backend_gives_the_same_results_as_the_process_pool(tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_FAIL", "opal-nf@global:1")
    pool = run_sweep(request(tmp_path / "pool", runs=3, workers=2), runner=fake_runner, log=lambda s: None)
    path = os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": path, "FAKE_FAIL": "opal-nf@global:1"}})
    try:
        via_ray = run_sweep(request(tmp_path / "ray", runs=3, backend="ray"), runner=fake_runner,
                            log=lambda s: None)
    finally:
        ray.shutdown()
    assert (via_ray.done, via_ray.failed) == (pool.done, pool.failed) == (5, 1)
    a = read_results_csv(tmp_path / "pool" / "results.csv")
    b = read_results_csv(tmp_path / "ray" / "results.csv")
    assert list(a[0]) == list(b[0])  # same columns
    assert _without_wall_times(a) == _without_wall_times(b)
    # The run folders came back from the Ray workers whole.
    for run in (tmp_path / "pool" / "runs").glob("*/*/*"):
        twin = tmp_path / "ray" / run.relative_to(tmp_path / "pool")
        assert sorted(p.name for p in run.iterdir()) == sorted(p.name for p in twin.iterdir())
        if (run / "curve.csv").exists():
            assert (run / "curve.csv").read_bytes() == (twin / "curve.csv").read_bytes()


def test_a_run_whose_ray_worker_died_is_sent_again_and_recorded_once(tmp_path):
    flag = tmp_path / "died-once"
    path = os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": path, "FAKE_DIE_ONCE": f"opal-nf@global:1:{flag}"}})
    try:
        summary = run_sweep(request(tmp_path / "ray", runs=3, backend="ray"), runner=fake_runner, log=lambda s: None)
    finally:
        ray.shutdown()
    assert flag.exists()  # the worker did die mid-run
    assert (summary.done, summary.failed, summary.retried, summary.ran) == (6, 0, 1, 6)
    rows = read_results_csv(tmp_path / "ray" / "results.csv")
    assert sorted((r["method"], r["run"], r["status"]) for r in rows) == sorted(
        (m, str(k), "done") for m in ("opal-nfp@10", "opal-nf@global") for k in range(3))


def test_a_ray_address_that_does_not_answer_is_one_line_exit_2_before_anything_is_written(tmp_path, capsys):
    import socket

    from opal_explore.cli import main

    with socket.socket() as s:  # a loopback port nobody listens on (bound, then freed)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "q"
    code = main(["bench", "--quiet", "--scenes", "office-small", "--methods", "opal-nfp@10", "--out", str(out),
                 "--backend", "ray", "--address", f"127.0.0.1:{port}"])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("opal: error: --address 127.0.0.1:") and f"no Ray cluster answers at 127.0.0.1:{port}" in err[0]
    assert not out.exists()
    code = main(["bench", "--quiet", "--scenes", "office-small", "--methods", "opal-nfp@10", "--out", str(out),
                 "--backend", "ray", "--address", "nohost"])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]
    assert code == 2 and len(err) == 1 and "expected HOST:PORT" in err[0], err
