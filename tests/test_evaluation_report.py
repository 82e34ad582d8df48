"""``opal report``: Table I from per-map means (gains on the means, times as ratios, the average
the mean of the per-map gains), and the figures, from a hand-made result store."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from opal_explore.cli import main
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.report import latex_method, write_report
from opal_explore.evaluation.store import N_STARTS, ResultStore, SceneEntry, SweepDefinition
from opal_explore.io import write_csv

# Two maps of the paper's Table I: (AUC, distance, computation, elapsed) per method.
TABLE_I = {
    ("map-130", "eden"): (22362.4, 164.9, 51.0, 134.1),
    ("map-130", "opal-nfp@10"): (24447.1, 152.3, 20.6, 506.9),
    ("map-195", "eden"): (34386.5, 266.9, 79.2, 204.9),
    ("map-195", "opal-nfp@10"): (37124.3, 247.4, 28.4, 663.1),
}
HEADER = ["scene", "method", "run", "status", "coverage_pct", "distance_m", "d_max_m", "auc_pct_m",
          "time_elapsed_s", "time_pan_s", "time_compute_s", "time_elapsed_minus_pan_s", "error"]


def make_store(out: Path) -> None:
    """Two runs per map and method whose means are Table I's numbers, plus one failed run."""
    scenes = {s: SceneEntry(s, s, "0" * 64, [[0.0, 0.0, 1.0]] * N_STARTS) for s in ("map-130", "map-195")}
    definition = SweepDefinition(config={}, scenes=scenes, methods=["eden", "opal-nfp@10"], runs=3,
                                 reference="eden", table=["auc", "distance", "compute", "elapsed"],
                                 figures=["auc", "elapsed"])
    store = ResultStore(out)
    store.lock()
    store.write_definition(definition)
    rows = []
    for (scene, method), (auc, dist, comp, elapsed) in TABLE_I.items():
        d_max = max(v[1] for (s, _), v in TABLE_I.items() if s == scene) + 1.0
        for run, delta in ((0, -1.0), (1, 1.0)):
            rows.append([scene, method, run, "done", 95.0, dist + delta, d_max, auc + delta, elapsed + delta,
                         10.0, comp + delta, elapsed + delta - 10.0, ""])
            folder = store.run_dir(scene, method, run)
            folder.mkdir(parents=True)
            d = np.linspace(0.0, dist + delta, 5)
            write_csv(folder / "curve.csv", ["distance_m", "time_s", "coverage_pct"],
                      [(a, a, 20.0 + 75.0 * a / d[-1]) for a in d])
        rows.append([scene, method, 2, "failed", "", "", "", "", "", "", "", "", "RuntimeError: boom"])
    write_csv(out / "results.csv", HEADER, rows)
    store.unlock()


def test_table_i_gains_are_computed_on_per_map_means_with_the_average_of_the_gains(tmp_path):
    out = tmp_path / "sweep"
    make_store(out)
    rep = write_report(out)
    md = (rep.folder / "table.md").read_text()
    assert "| Coverage-distance AUC (%·m) ↑ | eden | 22362.4 | 34386.5 |  |" in md
    assert "|  | opal-nfp@10 | **24447.1** | **37124.3** |  |" in md
    assert "|  | opal-nfp@10 gain/loss w.r.t. eden | +9.3% | +8.0% | +8.6% |" in md
    assert "|  | opal-nfp@10 gain/loss w.r.t. eden | -7.6% | -7.3% | -7.5% |" in md  # distance
    assert "|  | opal-nfp@10 gain/loss w.r.t. eden | -59.6% | -64.1% | -61.9% |" in md  # computation
    assert "|  | opal-nfp@10 gain/loss w.r.t. eden | 3.8x | 3.2x | 3.5x |" in md  # elapsed time
    assert "| Time (s) ↓ | eden | **134.1** | **204.9** |  |" in md
    assert "4 failed run(s) excluded" in md and "over 2 finished runs" in md
    with (rep.folder / "table.csv").open() as f:
        table = list(csv.reader(f))
    assert table[0] == ["metric", "quantity", "map-130", "map-195", "average"]
    assert table[3] == ["auc", "opal-nfp@10 gain/loss w.r.t. eden", "+9.3%", "+8.0%", "+8.6%"]
    tex = (rep.folder / "table.tex").read_text()
    assert r"OPAL-NFP$_{10}$ & \textbf{24447.1} & \textbf{37124.3} &  \\" in tex
    assert r"+9.3\% & +8.0\% & +8.6\% \\" in tex and r"3.8x & 3.2x & 3.5x \\" in tex
    with (rep.folder / "summary.csv").open() as f:
        summary = {(r["scene"], r["method"], r["metric"]): r for r in csv.DictReader(f)}
    assert summary[("map-130", "eden", "distance")]["n"] == "2"
    assert float(summary[("map-130", "eden", "distance")]["std"]) == pytest.approx(1.0)


def test_the_report_writes_the_papers_figures(tmp_path):
    out = tmp_path / "sweep"
    make_store(out)
    rep = write_report(out)
    names = sorted(p.name for p in rep.files if p.suffix == ".png")
    assert names == ["bars.png", "curves_map-130.png", "curves_map-195.png"]
    rep = write_report(out, panels=True)
    names = sorted(p.name for p in rep.files if p.suffix == ".png")
    assert names == ["bars.png", "bars_auc.png", "bars_elapsed.png", "curves_map-130.png", "curves_map-195.png"]
    for p in rep.files:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_another_reference_turns_the_gains_around(tmp_path):
    out = tmp_path / "sweep"
    make_store(out)
    md = write_report(out, reference="opal-nfp@10", figures=False).markdown
    assert "|  | eden gain/loss w.r.t. opal-nfp@10 | -8.5% | -7.4% | -8.0% |" in md
    with pytest.raises(OpalInputError, match="not a method of the sweep"):
        write_report(out, reference="nearest", figures=False)


def test_latex_names_follow_the_paper():
    assert latex_method("opal-nfp@10") == "OPAL-NFP$_{10}$"
    assert latex_method("opal-nf@global") == r"OPAL-NF$_{\mathrm{global}}$"
    assert latex_method("eden") == "EDEN"


def test_report_of_a_folder_that_is_not_a_sweep_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["report", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "not a sweep folder" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_report_of_a_corrupt_results_csv_is_refused(tmp_path, capsys):
    out = tmp_path / "sweep"
    make_store(out)
    (out / "results.csv").write_text("scene,method\nx\n")
    code = main(["report", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "results.csv" in err and not (out / "report").exists()
