"""The paper's metrics (Sec. IV-A): AUC over a per-map d_max with curves held at their final value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from opal_explore.errors import OpalInputError
from opal_explore.evaluation.metrics import (
    coverage_auc,
    curve_summary,
    d_max_per_scene,
    gain_pct,
    ratio,
    read_curve,
)


def test_auc_and_d_max_on_a_hand_computed_example_with_different_terminal_distances():
    # Run A: a pan at d = 0 lifts coverage 10 -> 20 %, then linear to 60 % at 10 m.
    a_d, a_c = [0.0, 0.0, 10.0], [10.0, 20.0, 60.0]
    # Run B: 0 -> 50 % over 5 m, then 50 -> 80 % up to 20 m.
    b_d, b_c = [0.0, 5.0, 20.0], [0.0, 50.0, 80.0]
    d_max = d_max_per_scene([("m", 10.0), ("m", 20.0), ("other", 3.0)])
    assert d_max == {"m": 20.0, "other": 3.0}
    # A: 10 m at a mean of 40 %, then held at 60 % for the remaining 10 m.
    assert coverage_auc(a_d, a_c, 20.0) == pytest.approx(10 * 40 + 10 * 60)
    # B: 5 m at a mean of 25 %, then 15 m at a mean of 65 %.
    assert coverage_auc(b_d, b_c, 20.0) == pytest.approx(5 * 25 + 15 * 65)
    sa, sb = curve_summary(a_d, a_c), curve_summary(b_d, b_c)
    assert (sa.d_term_m, sa.c_final_pct, sa.area_pct_m) == (10.0, 60.0, pytest.approx(400.0))
    assert sa.auc(20.0) == pytest.approx(1000.0) and sb.auc(20.0) == pytest.approx(1100.0)


def test_the_curve_is_held_before_its_first_sample_and_cut_inside_it():
    d, c = [2.0, 4.0], [10.0, 30.0]
    assert coverage_auc(d, c, 1.0) == pytest.approx(10.0)  # held first value
    assert coverage_auc(d, c, 3.0) == pytest.approx(2 * 10 + 1 * 15)  # cut at 3 m: C(3) = 20
    assert coverage_auc(d, c, 6.0) == pytest.approx(20 + 2 * 20 + 2 * 30)
    assert coverage_auc(d, c, 0.0) == 0.0


def test_the_fast_summary_auc_equals_the_direct_integral():
    rng = np.random.default_rng(3)
    d = np.sort(rng.uniform(0, 40, 200))
    d = np.concatenate([[0.0, 0.0], np.sort(np.round(d, 1))])  # repeated distances included
    c = np.maximum.accumulate(rng.uniform(0, 100, len(d)))
    s = curve_summary(d, c)
    for d_max in (d[-1], d[-1] + 5.0, 100.0):
        assert s.auc(d_max) == pytest.approx(coverage_auc(d, c, d_max))


def test_the_terminal_distance_is_the_reported_one_when_the_curve_stops_short():
    s = curve_summary([0.0, 9.99], [0.0, 50.0], terminal_distance_m=10.0)
    assert s.d_term_m == 10.0
    assert s.area_pct_m == pytest.approx(9.99 * 25 + 0.01 * 50)


def test_gains_are_relative_changes_of_means_and_times_are_ratios():
    # Table I, map 130: AUC EDEN 22362.4 vs OPAL-NFP10 24447.1 -> +9.3 %; time 134.1 vs 506.9 -> 3.8x
    assert f"{gain_pct(24447.1, 22362.4):+.1f}%" == "+9.3%"
    assert f"{gain_pct(152.3, 164.9):+.1f}%" == "-7.6%"
    assert f"{ratio(506.9, 134.1):.1f}x" == "3.8x"
    assert math.isnan(gain_pct(1.0, 0.0)) and math.isnan(ratio(math.nan, 1.0))


@pytest.mark.parametrize(("text", "needle"), [
    ("distance_m,time_s,coverage_pct\n", "no rows"),
    ("d,t,c\n0,0,1\n", "expected the columns"),
    ("distance_m,time_s,coverage_pct\n0,0,1\nx,1,2\n", "not a coverage curve"),
    ("distance_m,time_s,coverage_pct\n2,0,1\n1,1,2\n", "decreases"),
    ("distance_m,time_s,coverage_pct\n0,0,nan\n", "non-finite"),
])
def test_a_bad_curve_file_is_named(tmp_path, text, needle):
    p = tmp_path / "curve.csv"
    p.write_text(text)
    with pytest.raises(OpalInputError, match=needle):
        read_curve(p)
