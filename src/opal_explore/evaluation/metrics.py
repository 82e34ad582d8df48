"""The paper's metrics (Sec. IV-A, DESIGN.md "Metrics"): coverage-distance AUC over a per-map
common interval, and gains against a reference method.

For map m, method a and run r with coverage curve C(d) and terminal distance d_term:

    d_max(m)  = max over every method and run of map m of d_term          (paper Eq. 2)
    C~(d)     = C(d) for d <= d_term, C(d_term) up to d_max               (paper Eq. 3)
    AUC       = integral from 0 to d_max of C~(d) dd, in %·m              (paper Eq. 4)

C(d) is piecewise linear between the recorded samples (several samples at one distance, as
during a pan, are a vertical step) and held at its first value before the first sample.
Because C~ is constant past d_term, ``AUC = area(0, d_term) + C(d_term) · (d_max − d_term)``:
a run is read once (:func:`curve_summary`) and its AUC is then cheap for any d_max.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from opal_explore.errors import OpalInputError

CURVE_COLUMNS = ("distance_m", "time_s", "coverage_pct")


def read_curve(path: str | Path) -> np.ndarray:
    """curve.csv of a run folder as float (N, 3): distance_m, time_s, coverage_pct.

    OpalInputError names the file when it is missing, has other columns, no rows, non-finite
    values, or a distance that decreases.
    """
    path = Path(path)
    try:
        with path.open() as f, warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": checked below
            header = f.readline().strip()
            data = np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)
    except OSError as exc:
        raise OpalInputError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except ValueError as exc:
        raise OpalInputError(f"{path}: not a coverage curve ({str(exc).splitlines()[0]})") from exc
    if tuple(h.strip() for h in header.split(",")) != CURVE_COLUMNS:
        raise OpalInputError(f"{path}: expected the columns {','.join(CURVE_COLUMNS)}, got {header!r}")
    if data.shape[0] == 0 or data.shape[1] != 3:
        raise OpalInputError(f"{path}: the coverage curve has no rows")
    if not np.all(np.isfinite(data)):
        raise OpalInputError(f"{path}: the coverage curve has non-finite values")
    if data[0, 0] < 0 or np.any(np.diff(data[:, 0]) < 0):
        raise OpalInputError(f"{path}: the travelled distance is negative or decreases along the curve")
    return data


@dataclass(frozen=True)
class CurveSummary:
    """What the AUC of one run needs, whatever d_max turns out to be."""

    d_term_m: float  # terminal distance
    c_final_pct: float  # coverage at d_term (held up to d_max)
    area_pct_m: float  # integral of C from 0 to d_term
    # the curve's (distance_m, coverage_pct) samples, for the distance at a given coverage
    samples: np.ndarray | None = field(default=None, compare=False, repr=False)

    def distance_at(self, coverage_pct: float) -> float:
        """The distance at which the curve first reaches ``coverage_pct`` (nan when it never
        does, or when the summary holds no samples)."""
        if self.samples is None:
            return math.nan
        return distance_at_coverage(self.samples[:, 0], self.samples[:, 1], coverage_pct)

    def auc(self, d_max_m: float) -> float:
        """AUC up to ``d_max_m`` (>= d_term: the curve is held at its final value)."""
        if d_max_m < self.d_term_m - 1e-9:
            raise ValueError(f"d_max {d_max_m} is below the run's terminal distance {self.d_term_m}")
        return self.area_pct_m + self.c_final_pct * max(0.0, d_max_m - self.d_term_m)


def coverage_auc(distance_m, coverage_pct, d_max_m: float) -> float:
    """Exact integral from 0 to ``d_max_m`` of the held coverage curve C~(d), in %·m.

    ``distance_m`` must not decrease; repeated distances are vertical steps. Before the first
    sample the curve holds its first value, past the last one its final value; a ``d_max_m``
    inside the curve cuts it there.
    """
    d = np.asarray(distance_m, dtype=np.float64).ravel()
    c = np.asarray(coverage_pct, dtype=np.float64).ravel()
    if len(d) == 0 or len(d) != len(c):
        raise ValueError(f"curve has {len(d)} distances and {len(c)} coverages")
    if np.any(np.diff(d) < 0) or d[0] < 0:
        raise ValueError("distance must start at 0 or more and not decrease along the curve")
    if d_max_m <= 0.0:
        return 0.0
    if d_max_m <= d[0]:
        return float(c[0] * d_max_m)
    area = c[0] * d[0]  # held first value before the first sample
    i = int(np.searchsorted(d, d_max_m, side="right"))  # d[:i] <= d_max < d[i:], i >= 1
    if i == len(d):
        c_end = c[-1]
    else:
        w = (d_max_m - d[i - 1]) / (d[i] - d[i - 1])
        c_end = c[i - 1] + w * (c[i] - c[i - 1])
    xs = np.append(d[:i], d_max_m)
    ys = np.append(c[:i], c_end)
    area += np.sum(0.5 * (ys[1:] + ys[:-1]) * np.diff(xs))
    return float(area)


def distance_at_coverage(distance_m, coverage_pct, target_pct: float) -> float:
    """The first distance at which the piecewise-linear curve C(d) reaches ``target_pct`` (m);
    nan when it never does. The yardstick of ``distance_over_oracle``: each method's distance
    when it first knows as much as the oracle run knew at its end."""
    d = np.asarray(distance_m, dtype=np.float64).ravel()
    c = np.asarray(coverage_pct, dtype=np.float64).ravel()
    if len(d) == 0 or len(d) != len(c):
        raise ValueError(f"curve has {len(d)} distances and {len(c)} coverages")
    hit = np.flatnonzero(c >= target_pct)
    if len(hit) == 0:
        return math.nan
    i = int(hit[0])
    if i == 0 or d[i] == d[i - 1]:
        return float(d[i])
    w = (target_pct - c[i - 1]) / (c[i] - c[i - 1])
    return float(d[i - 1] + w * (d[i] - d[i - 1]))


def curve_summary(distance_m, coverage_pct, terminal_distance_m: float | None = None) -> CurveSummary:
    """Terminal distance, final coverage and the area up to it of one run's curve.

    The terminal distance is the run's reported distance (``metrics.json`` ``distance_m``) when
    given, else the last sample's; the later of the two is taken, so that a curve whose last
    sample is a rounding step short is held over the gap.
    """
    d = np.asarray(distance_m, dtype=np.float64).ravel()
    c = np.asarray(coverage_pct, dtype=np.float64).ravel()
    d_term = float(d[-1])
    if terminal_distance_m is not None and math.isfinite(terminal_distance_m):
        d_term = max(d_term, float(terminal_distance_m))
    return CurveSummary(d_term_m=d_term, c_final_pct=float(c[-1]),
                        area_pct_m=coverage_auc(d, c, d_term), samples=np.stack([d, c], axis=1))


def d_max_per_scene(terminals: Iterable[tuple[str, float]]) -> dict[str, float]:
    """d_max per scene from ``(scene, terminal distance)`` pairs of every finished run."""
    out: dict[str, float] = {}
    for scene, d_term in terminals:
        out[scene] = max(out.get(scene, 0.0), float(d_term))
    return out


def time_elapsed_minus_pan(metrics: Mapping[str, float]) -> float:
    """Elapsed time without the branch-point pans (paper Figs. 5d, 6d), s."""
    return float(metrics["time_elapsed_s"]) - float(metrics["time_pan_s"])


def explored_volume_m3(known_observable_voxels: float, voxel_size_m: float) -> float:
    """Explored volume: the voxels of the observable set the belief map knows (free or occupied)
    times the voxel volume, m³. The same set for every method of a map and start, so volumes
    and their rates compare across methods (a map's voxels outside the observable set, seen
    through a gap of a scan, do not count)."""
    return float(known_observable_voxels) * float(voxel_size_m) ** 3


def volume_curve_m3(coverage_pct, observable_voxels: float, voxel_size_m: float) -> np.ndarray:
    """A coverage curve (% of the observable set) as explored volume, m³ (curve.csv's rows)."""
    c = np.asarray(coverage_pct, dtype=np.float64)
    return c / 100.0 * float(observable_voxels) * float(voxel_size_m) ** 3


def volume_rate_m3ps(volume_m3: float, time_elapsed_s: float) -> float:
    """Exploration efficiency: the final explored volume over T_elapsed, m³/s (TARE, FALCON);
    NaN without elapsed time."""
    if not (math.isfinite(volume_m3) and math.isfinite(time_elapsed_s)) or time_elapsed_s <= 0:
        return math.nan
    return float(volume_m3) / float(time_elapsed_s)


def gain_pct(value: float, reference: float) -> float:
    """Relative change of a per-map mean against the reference's, in percent (Table I)."""
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0:
        return math.nan
    return 100.0 * (value / reference - 1.0)


def ratio(value: float, reference: float) -> float:
    """A per-map mean as a multiple of the reference's (Table I's "3.7x" for times)."""
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0:
        return math.nan
    return value / reference


@dataclass(frozen=True)
class MetricDef:
    """One reported metric: its results.csv column, how it reads, and how gains are shown."""

    key: str  # name in experiment files and figure file names
    column: str  # results.csv column
    label: str  # row label of Table I
    unit: str
    higher_is_better: bool
    gain: str  # "pct": relative change in %; "ratio": a multiple such as "3.7x"
    decimals: int = 1  # of the values in the tables


# Table I shows AUC, distance and computation as % gains and the elapsed time as a ratio.
METRICS: dict[str, MetricDef] = {m.key: m for m in (
    MetricDef("auc", "auc_pct_m", "Coverage-distance AUC", "%·m", True, "pct"),
    MetricDef("distance", "distance_m", "Distance", "m", False, "pct"),
    MetricDef("compute", "time_compute_s", "Computation", "s", False, "pct"),
    MetricDef("elapsed", "time_elapsed_s", "Time", "s", False, "ratio"),
    MetricDef("elapsed_minus_pan", "time_elapsed_minus_pan_s", "Time without pans", "s", False, "ratio"),
    MetricDef("exec", "time_exec_s", "Flight time", "s", False, "ratio"),
    MetricDef("pan", "time_pan_s", "Pan time", "s", False, "ratio"),
    MetricDef("coverage", "coverage_pct", "Coverage", "%", True, "pct"),
    MetricDef("volume", "explored_volume_m3", "Explored volume", "m³", True, "pct"),
    MetricDef("efficiency", "volume_rate_m3ps", "Exploration efficiency", "m³/s", True, "pct", 2),
    # with an oracle run of the scene (evaluation/store.py): at the oracle's final coverage
    MetricDef("over_oracle", "distance_over_oracle", "Distance over oracle (at its coverage)", "x", False, "pct"),
    MetricDef("total_over_oracle", "distance_total_over_oracle", "Distance over oracle (whole runs)", "x",
              False, "pct"),
)}
DEFAULT_TABLE = ("auc", "distance", "compute", "elapsed", "elapsed_minus_pan")
DEFAULT_FIGURES = ("auc", "distance", "elapsed", "elapsed_minus_pan", "compute")
FIELD_TABLE = ("efficiency",)  # added to every table whose runs have it (the field's usual figure)


# figures that are no metric's bars: elapsed time against AUC, one point per method (mean, whiskers
# over the runs) on each map (figures.elapsed_auc_png; the pan-policies experiment)
PLOT_FIGURES = ("elapsed_vs_auc",)


def check_figure_keys(keys: Iterable[str], where: str) -> tuple[str, ...]:
    """The figure keys (a metric's bars, or one of ``PLOT_FIGURES``), or OpalInputError naming the
    unknown one."""
    out = []
    for k in keys:
        if k not in METRICS and k not in PLOT_FIGURES:
            raise OpalInputError(f"{where}: unknown figure {k!r} (known: {', '.join([*METRICS, *PLOT_FIGURES])})")
        out.append(k)
    return tuple(out)


def check_metric_keys(keys: Iterable[str], where: str) -> tuple[str, ...]:
    """The keys, or OpalInputError naming the unknown one."""
    out = []
    for k in keys:
        if k not in METRICS:
            raise OpalInputError(f"{where}: unknown metric {k!r} (known: {', '.join(METRICS)})")
        out.append(k)
    return tuple(out)
