"""The sweep harness with an injected fake runner: resumable, extendable, failures recorded.

The fake runner (tests/fake_sweep.py) has explore_metrics' signature and writes a small run
folder with a synthetic curve.csv whose terminal distance depends on the method and the run, so
that AUC and d_max can be computed by hand.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fake_sweep import METHODS, SCENE, fake_runner, fake_terminal, request
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.store import N_STARTS, read_results_csv
from opal_explore.evaluation.sweep import run_sweep


def rows_of(out: Path) -> list[dict[str, str]]:
    return read_results_csv(out / "results.csv")


def calls(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_sweep_stores_every_run_with_paper_auc_over_the_scene_d_max(tmp_path):
    out = tmp_path / "q"
    summary = run_sweep(request(out, workers=2), runner=fake_runner, log=lambda s: None)
    assert (summary.total, summary.done, summary.failed, summary.ran) == (6, 6, 0, 6)
    rows = rows_of(out)
    assert [(r["method"], int(r["run"])) for r in rows] == [(m, r) for m in METHODS for r in range(3)]
    d_max = max(fake_terminal(m, r) for m in METHODS for r in range(3))  # 19 m: nfp, run 2
    assert d_max == 19.0
    for r in rows:
        m, run = r["method"], int(r["run"])
        d_term = fake_terminal(m, run)
        # linear 10 -> 90 % up to d_term, then held at 90 %
        expected = 0.5 * (10.0 + 90.0) * d_term + 90.0 * (d_max - d_term)
        assert r["status"] == "done" and float(r["d_max_m"]) == pytest.approx(d_max)
        assert float(r["auc_pct_m"]) == pytest.approx(expected, abs=1e-3)
        assert int(r["seed"]) == run and int(r["start_index"]) == run % N_STARTS
        assert float(r["time_elapsed_minus_pan_s"]) == pytest.approx(70.0 + run)
        assert r["strategy.tree_nodes"] == "3"
        assert (out / "runs" / SCENE / m / str(run) / "curve.csv").is_file()


def test_the_start_list_is_stored_once_and_reused_by_every_method_and_extension(tmp_path, monkeypatch):
    out = tmp_path / "q"
    log = tmp_path / "calls.jsonl"
    monkeypatch.setenv("FAKE_CALLS", str(log))
    run_sweep(request(out, runs=2), runner=fake_runner, log=lambda s: None)
    sweep = json.loads((out / "sweep.json").read_text())
    starts = sweep["scenes"][0]["starts"]
    assert len(starts) == N_STARTS
    by_seed = {}
    for c in calls(log):
        by_seed.setdefault(c["seed"], set()).add(tuple(c["start"]))
    assert all(len(v) == 1 for v in by_seed.values())  # the same start for every method
    assert by_seed[1] == {tuple(starts[1])}
    # A later extension reads the stored list, whatever the scene would sample now.
    starts[2] = [starts[2][0] + 0.1, starts[2][1], starts[2][2]]
    (out / "sweep.json").write_text(json.dumps(sweep))
    log.unlink()
    run_sweep(request(out, runs=3), runner=fake_runner, log=lambda s: None)
    new = calls(log)
    assert sorted(c["seed"] for c in new) == [2, 2] and all(c["start"] == starts[2] for c in new)


def test_rerun_skips_finished_runs_and_extension_adds_methods_and_runs(tmp_path, monkeypatch):
    out = tmp_path / "q"
    log = tmp_path / "calls.jsonl"
    monkeypatch.setenv("FAKE_CALLS", str(log))
    run_sweep(request(out, methods=METHODS[:1], runs=2), runner=fake_runner, log=lambda s: None)
    assert len(calls(log)) == 2
    again = run_sweep(request(out, methods=METHODS[:1], runs=2), runner=fake_runner, log=lambda s: None)
    assert again.ran == 0 and len(calls(log)) == 2
    more = run_sweep(request(out, methods=METHODS, runs=3), runner=fake_runner, log=lambda s: None)
    assert more.ran == 4 and len(calls(log)) == 6
    seen = [(c["method"], c["seed"]) for c in calls(log)]
    assert len(set(seen)) == len(seen)  # no run flown twice
    assert len(rows_of(out)) == 6
    assert json.loads((out / "sweep.json").read_text())["methods"] == list(METHODS)


def test_a_run_that_raises_is_recorded_as_failed_and_the_others_complete(tmp_path, monkeypatch):
    out = tmp_path / "q"
    monkeypatch.setenv("FAKE_FAIL", "opal-nf@global:1")
    summary = run_sweep(request(out), runner=fake_runner, log=lambda s: None)
    assert (summary.done, summary.failed) == (5, 1)
    rows = {(r["method"], int(r["run"])): r for r in rows_of(out)}
    bad = rows[("opal-nf@global", 1)]
    assert bad["status"] == "failed" and "boom in opal-nf@global run 1" in bad["error"]
    assert bad["auc_pct_m"] == "" and bad["seed"] == "1"
    err = json.loads((out / "runs" / SCENE / "opal-nf@global" / "1" / "error.json").read_text())
    assert err["kind"] == "exception" and "RuntimeError" in err["traceback"]
    assert all(r["status"] == "done" for k, r in rows.items() if k != ("opal-nf@global", 1))
    # A plain rerun leaves the failure alone; --retry-failed reruns it.
    assert run_sweep(request(out), runner=fake_runner, log=lambda s: None).ran == 0
    monkeypatch.delenv("FAKE_FAIL")
    retry = run_sweep(request(out, retry_failed=True), runner=fake_runner, log=lambda s: None)
    assert (retry.ran, retry.done, retry.failed) == (1, 6, 0)
    assert not (out / "runs" / SCENE / "opal-nf@global" / "1" / "error.json").exists()


def test_failed_runs_take_no_part_in_d_max(tmp_path, monkeypatch):
    out = tmp_path / "q"
    monkeypatch.setenv("FAKE_FAIL", "opal-nfp@10:2")  # the longest run (19 m)
    run_sweep(request(out), runner=fake_runner, log=lambda s: None)
    d_max = {float(r["d_max_m"]) for r in rows_of(out) if r["status"] == "done"}
    assert d_max == {max(fake_terminal(m, r) for m in METHODS for r in range(3) if (m, r) != ("opal-nfp@10", 2))}


def test_a_run_past_its_time_limit_or_whose_worker_dies_is_failed_and_the_sweep_goes_on(tmp_path, monkeypatch):
    out = tmp_path / "q"
    monkeypatch.setenv("FAKE_HANG", "opal-nfp@10:0")
    monkeypatch.setenv("FAKE_DIE", "opal-nf@global:1")
    summary = run_sweep(request(out, time_limit_s=3.0, workers=2), runner=fake_runner, log=lambda s: None)
    assert (summary.done, summary.failed) == (4, 2)
    rows = {(r["method"], int(r["run"])): r for r in rows_of(out)}
    assert rows[("opal-nfp@10", 0)]["error"].startswith("time limit")
    assert "worker process died" in rows[("opal-nf@global", 1)]["error"]
    assert list((out / "runs").rglob(".*")) == []


def _sweep_script(out: Path) -> str:
    return (
        "import sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from fake_sweep import fake_runner, request\n"
        "from opal_explore.evaluation.sweep import run_sweep\n"
        "from pathlib import Path\n"
        f"run_sweep(request(Path({str(out)!r}), runs=4, workers=2), runner=fake_runner, log=lambda s: None)\n"
    )


def test_a_sweep_killed_part_way_resumes_with_every_run_once_and_none_recomputed(tmp_path, monkeypatch):
    out = tmp_path / "q"
    log = tmp_path / "calls.jsonl"
    monkeypatch.setenv("FAKE_CALLS", str(log))
    env = {**os.environ, "FAKE_CALLS": str(log), "FAKE_SLEEP_S": "0.6"}
    proc = subprocess.Popen([sys.executable, "-c", _sweep_script(out)], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            done = list((out / "runs").glob("*/*/[0-9]*/metrics.json")) if (out / "runs").exists() else []
            if len(done) >= 3:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    finally:
        proc.wait(10)
    finished_first = {(p.parents[1].name, int(p.parent.name)) for p in (out / "runs").glob("*/*/[0-9]*/metrics.json")}
    assert 3 <= len(finished_first) < 8
    n_first = len(calls(log))
    summary = run_sweep(request(out, runs=4, workers=2), runner=fake_runner, log=lambda s: None)
    assert summary.done == 8 and summary.failed == 0
    second = [(c["method"], c["seed"]) for c in calls(log)[n_first:]]
    assert not set(second) & finished_first  # no finished run recomputed
    assert len(second) == len(set(second)) == 8 - len(finished_first)
    rows = rows_of(out)
    assert sorted((r["method"], int(r["run"])) for r in rows) == sorted((m, r) for m in METHODS for r in range(4))
    leftovers = [p for p in (out / "runs").rglob(".*")]
    assert leftovers == []


def test_a_sweep_killed_alone_leaves_no_worker_running(tmp_path):
    """Only the sweep process is killed, not its group: its workers (forks of the fork server)
    notice within a second or two and end, and so does the server."""
    out = tmp_path / "q"
    log = tmp_path / "calls.jsonl"
    env = {**os.environ, "FAKE_CALLS": str(log), "FAKE_SLEEP_S": "30"}  # both workers mid-run
    proc = subprocess.Popen([sys.executable, "-c", _sweep_script(out)], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(calls(log)) < 2:
            time.sleep(0.05)
        assert len(calls(log)) == 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 10
        alive = True
        while alive and time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)  # anything left in the sweep's process group?
            except ProcessLookupError:
                alive = False
            else:
                time.sleep(0.1)
        assert not alive, "workers outlived the sweep"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_model_methods_without_a_model_stop_the_sweep_before_it_starts_unless_skipped(tmp_path, monkeypatch):
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    out = tmp_path / "q"
    with pytest.raises(OpalInputError, match=r"opal-v@3.5 \(no API key .*GEMINI_API_KEY.*--skip-missing"):
        run_sweep(request(out, methods=("opal-nfp@10", "eden", "opal-v@3.5")), runner=fake_runner,
                  log=lambda s: None)
    assert not out.exists()
    said: list[str] = []
    summary = run_sweep(request(out, methods=("opal-nfp@10", "opal-l@3.5"), runs=1, skip_missing=True),
                        runner=fake_runner, log=said.append)
    assert list(summary.left_out) == ["opal-l@3.5"] and "GEMINI_API_KEY" in summary.left_out["opal-l@3.5"]
    assert summary.done == 1
    assert any("left out" in s and "opal-l@3.5" in s for s in said)
    assert [r["method"] for r in rows_of(out)] == ["opal-nfp@10"]


def test_method_aliases_are_stored_under_their_canonical_name(tmp_path):
    out = tmp_path / "q"
    run_sweep(request(out, methods=("nearest", "opal-NFP@10.0"), runs=1), runner=fake_runner, log=lambda s: None)
    assert [r["method"] for r in rows_of(out)] == ["opal-nf@global", "opal-nfp@10"]
    assert run_sweep(request(out, methods=("opal-nf@global",), runs=1), runner=fake_runner).ran == 0


def test_an_unknown_method_is_bad_input_even_with_skip_missing(tmp_path):
    with pytest.raises(OpalInputError, match="unknown method 'opal-zz@3'"):
        run_sweep(request(tmp_path / "q", methods=("opal-zz@3",), skip_missing=True), runner=fake_runner)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}


@pytest.mark.parametrize("damage", ["settings", "scene", "results_csv", "metrics", "curve", "empty_run",
                                    "stray_method"])
def test_a_different_sweep_or_a_corrupt_store_is_refused_and_left_untouched(tmp_path, damage):
    out = tmp_path / "q"
    run_sweep(request(out, runs=1), runner=fake_runner, log=lambda s: None)
    run0 = out / "runs" / SCENE / METHODS[0] / "0"
    kw: dict = {"runs": 2}
    needle = ""
    if damage == "settings":
        kw["sets"] = ("vehicle.v_max_mps=1.5",)
        needle = "vehicle.v_max_mps"
    elif damage == "scene":
        sweep = json.loads((out / "sweep.json").read_text())
        sweep["scenes"][0]["digest"] = "0" * 64
        (out / "sweep.json").write_text(json.dumps(sweep))
        needle = "ground truth differs"
    elif damage == "results_csv":
        with (out / "results.csv").open("a") as f:
            f.write("office-small,opal-nfp@10\n")
        needle = "results.csv: line"
    elif damage == "metrics":
        (run0 / "metrics.json").write_text("{not json")
        needle = "metrics.json"
    elif damage == "curve":
        (run0 / "curve.csv").write_text("distance_m,time_s,coverage_pct\n1,2\n")
        needle = "curve.csv"
    elif damage == "empty_run":
        (out / "runs" / SCENE / METHODS[0] / "7").mkdir()
        needle = "neither metrics.json"
    elif damage == "stray_method":
        (out / "runs" / SCENE / "fuel").mkdir()
        needle = "not a method of the sweep"
    before = _snapshot(out)
    with pytest.raises(OpalInputError, match=needle) as info:
        run_sweep(request(out, **kw), runner=fake_runner, log=lambda s: None)
    assert "\n" not in str(info.value)
    assert _snapshot(out) == before


def test_an_output_folder_of_other_files_is_refused(tmp_path):
    out = tmp_path / "q"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OpalInputError, match="no sweep.json"):
        run_sweep(request(out), runner=fake_runner, log=lambda s: None)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_results_csv_is_plain_csv_with_one_row_per_run(tmp_path):
    out = tmp_path / "q"
    run_sweep(request(out, runs=2, workers=1), runner=fake_runner, log=lambda s: None)
    with (out / "results.csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 4
    assert json.loads(table[0]["start_xyz"]) == json.loads((out / "sweep.json").read_text())["scenes"][0]["starts"][0]
    assert all(math.isfinite(float(r["auc_pct_m"])) for r in table)
