"""The field's usual figures (issue 17, item 7): explored volume (m³) against time and distance,
and the exploration efficiency (m³/s) in the report's table, from a hand-made result store."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from opal_explore.config import Config
from opal_explore.evaluation.metrics import explored_volume_m3, volume_curve_m3, volume_rate_m3ps
from opal_explore.evaluation.report import write_report
from opal_explore.evaluation.run import field_metrics
from opal_explore.evaluation.store import (
    N_STARTS,
    ResultStore,
    SceneEntry,
    SweepDefinition,
    _volume_columns,
)
from opal_explore.io import write_csv
from opal_explore.viz.curves import DPI

HEADER = ["scene", "method", "run", "status", "coverage_pct", "distance_m", "d_max_m", "auc_pct_m",
          "time_elapsed_s", "time_pan_s", "time_compute_s", "time_elapsed_minus_pan_s",
          "observable_voxels", "known_observable_voxels", "voxel_size_m", "explored_volume_m3",
          "volume_rate_m3ps", "error"]
OBSERVABLE = 400_000  # voxels of 0.1 m: 400 m³
# (method) -> (final coverage %, elapsed s, distance m); runs 0 and 1 differ by +-10 s
RUNS = {"fuel": (90.0, 200.0, 150.0), "opal-nfp@10": (99.0, 300.0, 120.0)}


def test_volume_formulas():
    assert explored_volume_m3(250_000, 0.1) == pytest.approx(250.0)
    assert explored_volume_m3(1000, 0.2) == pytest.approx(8.0)
    assert volume_rate_m3ps(250.0, 125.0) == pytest.approx(2.0)
    assert math.isnan(volume_rate_m3ps(250.0, 0.0))
    assert volume_curve_m3([0.0, 50.0, 100.0], 400_000, 0.1) == pytest.approx([0.0, 200.0, 400.0])


def test_results_csv_volume_columns_come_from_metrics_or_the_sweeps_resolution():
    definition = SweepDefinition(config={"map": {"resolution_m": 0.1}}, scenes={}, methods=[], runs=1)
    old_run = {"known_observable_voxels": 300_000, "time_elapsed_s": 150.0}  # written before the volume
    assert _volume_columns(old_run, definition) == {"voxel_size_m": 0.1, "explored_volume_m3": 300.0,
                                                   "volume_rate_m3ps": 2.0}
    new_run = {**old_run, "voxel_size_m": 0.2, "explored_volume_m3": 2400.0}
    assert _volume_columns(new_run, definition)["volume_rate_m3ps"] == pytest.approx(16.0)
    assert _volume_columns({"time_elapsed_s": 1.0}, definition) == {}


def test_a_runs_metrics_name_its_volume_rate_and_tour_solver():
    cfg = Config()
    m = field_metrics(123_000, 60.0, 0.1, cfg)
    assert m == {"voxel_size_m": 0.1, "explored_volume_m3": 123.0, "volume_rate_m3ps": 2.05,
                 "tsp_solver": cfg.tsp.solver}


def make_store(out: Path) -> dict[str, float]:
    """One map, two methods x two runs; returns each method's mean efficiency (m³/s)."""
    scenes = {"map-1": SceneEntry("map-1", "map-1", "0" * 64, [[0.0, 0.0, 1.0]] * N_STARTS)}
    definition = SweepDefinition(config={"map": {"resolution_m": 0.1}}, scenes=scenes,
                                 methods=list(RUNS), runs=2, reference="fuel",
                                 table=["distance", "elapsed"], figures=["distance"])
    store = ResultStore(out)
    store.lock()
    store.write_definition(definition)
    rows, means = [], {}
    for method, (cov, elapsed, dist) in RUNS.items():
        rates = []
        for run, dt in ((0, -10.0), (1, 10.0)):
            t = elapsed + dt
            known = int(OBSERVABLE * cov / 100.0)
            volume = known * 0.001
            rates.append(volume / t)
            rows.append(["map-1", method, run, "done", cov, dist, 150.0, 1000.0, t, 0.0, 5.0, t,
                         OBSERVABLE, known, 0.1, volume, round(volume / t, 5), ""])
            folder = store.run_dir("map-1", method, run)
            folder.mkdir(parents=True)
            s = np.linspace(0.0, 1.0, 20)
            write_csv(folder / "curve.csv", ["distance_m", "time_s", "coverage_pct"],
                      [(dist * a, t * a, cov * np.sqrt(a)) for a in s])
        means[method] = float(np.mean(rates))
    write_csv(out / "results.csv", HEADER, rows)
    store.unlock()
    return means


def test_the_report_tables_the_efficiency_and_draws_volume_against_time_and_distance(tmp_path):
    out = tmp_path / "sweep"
    means = make_store(out)
    assert means["fuel"] == pytest.approx(0.5 * (360 / 190 + 360 / 210))
    rep = write_report(out)
    md = rep.markdown
    gain = 100.0 * (means["opal-nfp@10"] / means["fuel"] - 1.0)
    assert f"| Exploration efficiency (m³/s) ↑ | fuel | **{means['fuel']:.2f}** |  |" in md
    assert f"|  | opal-nfp@10 | {means['opal-nfp@10']:.2f} |  |" in md
    assert f"|  | opal-nfp@10 gain/loss w.r.t. fuel | {gain:+.1f}% | {gain:+.1f}% |" in md
    png = rep.folder / "volume_map-1.png"
    assert png in rep.files and (rep.folder / "curves_map-1.png") in rep.files
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[:2] == (round(3.8 * DPI), round(11.0 * DPI))
    assert (img.min(axis=2) < 200).mean() > 0.02  # axes, labels and the curves: not blank
    # both methods' colours are drawn (Okabe-Ito blue and vermilion)
    for rgb in ((0x00, 0x72, 0xB2), (0xD5, 0x5E, 0x00)):
        assert (np.abs(img.astype(int) - rgb).sum(axis=2) < 40).sum() > 200


def test_runs_without_an_observable_set_size_get_no_volume_figure(tmp_path):
    out = tmp_path / "sweep"
    make_store(out)
    text = (out / "results.csv").read_text().replace(f",{OBSERVABLE},", ",,")
    (out / "results.csv").write_text(text)
    rep = write_report(out)
    assert not (rep.folder / "volume_map-1.png").exists()
