"""One small real sweep through the whole stack: office-small, 2 methods x 2 runs, 2 workers
(missions cut at 8 m of flight so that it runs in seconds), then the report."""

from __future__ import annotations

import json

import pytest

from opal_explore.evaluation.report import write_report
from opal_explore.evaluation.store import read_results_csv
from opal_explore.evaluation.sweep import SweepRequest, run_sweep


def test_a_real_sweep_runs_resumes_and_reports(tmp_path):
    out = tmp_path / "q"
    req = SweepRequest(out=out, scenes=("office-small",), methods=("opal-nfp@10", "opal-nf@global"), runs=2,
                       workers=2, sets=("sim.max_distance_m=8",), progress=False)
    summary = run_sweep(req, log=lambda s: None)
    assert (summary.done, summary.failed) == (4, 0), read_results_csv(out / "results.csv")
    rows = read_results_csv(out / "results.csv")
    starts = json.loads((out / "sweep.json").read_text())["scenes"][0]["starts"]
    d_max = max(float(r["distance_m"]) for r in rows)
    for r in rows:
        metrics = json.loads((out / "runs" / "office-small" / r["method"] / r["run"] / "metrics.json").read_text())
        assert metrics["start_xyz"] == pytest.approx(starts[int(r["run"])])
        assert metrics["seed"] == int(r["run"])
        assert float(r["d_max_m"]) == pytest.approx(d_max, abs=0.01)
        assert 0 < float(r["auc_pct_m"]) <= 100.0 * float(r["d_max_m"])
        assert float(r["time_elapsed_minus_pan_s"]) == pytest.approx(
            float(r["time_elapsed_s"]) - float(r["time_pan_s"]), abs=1e-3)
        volume = metrics["known_observable_voxels"] * 0.1 ** 3  # the explored volume, m³
        assert metrics["explored_volume_m3"] == pytest.approx(volume, abs=1e-3) and volume > 10
        assert float(r["volume_rate_m3ps"]) == pytest.approx(volume / metrics["time_elapsed_s"], rel=1e-3)
        assert r["tsp_solver"] == metrics["tsp_solver"] == "lkh"
    assert run_sweep(req, log=lambda s: None).ran == 0
    rep = write_report(out)
    assert "opal-nf@global gain/loss w.r.t. opal-nfp@10" in rep.markdown
    assert (rep.folder / "curves_office-small.png").is_file()
    assert (rep.folder / "volume_office-small.png").is_file() and "Exploration efficiency (m³/s)" in rep.markdown
