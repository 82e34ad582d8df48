"""Figures in the style of the paper's Figs. 5 and 6, from a sweep's results.

* ``bars_<metric>.png``: per-map grouped bars, one per method, of the per-map mean relative
  to the reference method's (the reference is 1.0), with the spread (standard deviation over
  runs, also relative) as error bars; each map's label carries the reference's absolute mean,
  as the paper's captions do ("reference values ranging from 138 m to 320 m").
* ``bars.png``: those panels stacked, (a), (b), ... as in the paper.
* ``curves_<scene>.png``: coverage against distance per map, mean with a min-max band, every
  run held at its final value up to the map's d_max (``viz.curves``).
* ``elapsed_vs_auc.png`` (figure key ``elapsed_vs_auc``): elapsed time against coverage-distance
  AUC, one panel per map, one point per method at its means, whiskers one standard deviation
  over the runs each way (the pan-policies experiment: what a cheaper pan keeps and saves).
* ``volume_<scene>.png``: explored volume (m³: the known part of the observable set, see
  ``metrics.explored_volume_m3``) against elapsed time and against travelled distance, as
  TARE, the CMU exploration environment and FALCON report it; drawn when the runs recorded
  their observable-set size (``observable_voxels``).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from opal_explore.evaluation.metrics import (
    METRICS,
    PLOT_FIGURES,
    MetricDef,
    read_curve,
    volume_curve_m3,
)
from opal_explore.evaluation.results import Results, Stats
from opal_explore.io import atomic_write_bytes
from opal_explore.viz.curves import (
    DPI,
    METHOD_COLORS,
    check_curves,
    coverage_curve_png,
    draw_curves,
)


def _bar_panel(ax, mdef: MetricDef, stats: dict[tuple[str, str], Stats], scenes: Sequence[str],
               methods: Sequence[str], reference: str, letter: str = "") -> None:
    """One panel: groups = maps, bars = methods, height = mean / reference mean."""
    n = len(methods)
    width = 0.8 / max(n, 1)
    x = np.arange(len(scenes), dtype=float)
    for i, m in enumerate(methods):
        rel, err = [], []
        for s in scenes:
            ref = stats.get((s, reference))
            st = stats.get((s, m))
            ok = ref is not None and st is not None and ref.mean != 0
            rel.append(st.mean / ref.mean if ok else np.nan)
            err.append(st.std / abs(ref.mean) if ok else 0.0)
        ax.bar(x - 0.4 + width * (i + 0.5), rel, width * 0.92, yerr=err, capsize=2,
               color=METHOD_COLORS[i % len(METHOD_COLORS)], label=m, error_kw={"lw": 0.8})
    ax.axhline(1.0, color="#444444", lw=0.8, ls="--")
    labels = []
    for s in scenes:
        ref = stats.get((s, reference))
        labels.append(f"{s}\n{ref.mean:.1f} {mdef.unit}" if ref is not None else s)
    ax.set_xticks(x, labels, fontsize=7)
    better = "higher is better" if mdef.higher_is_better else "lower is better"
    ax.set_ylabel(f"relative to {reference}", fontsize=8)
    title = f"{mdef.label} ({better}); reference values under the maps"
    ax.set_title(f"({letter}) {title}" if letter else title, fontsize=9, loc="left")
    ax.grid(True, axis="y", color="#dddddd", lw=0.6)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.tick_params(axis="y", labelsize=7)


def _save(fig: Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    atomic_write_bytes(path, buf.getvalue())


def bars_png(path: str | Path, results: Results, reference: str, metrics: Sequence[str]) -> None:
    """Stacked bar panels (a), (b), ... of ``metrics`` relative to ``reference``."""
    scenes, methods = results.scenes, results.methods
    n = len(metrics)
    width, height = max(6.0, 1.3 * len(scenes) * max(1, len(methods)) / 3 + 3), 2.4 * n + 0.5
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    # fixed margins in inches (a layout engine would cost more than the drawing itself): the
    # legend above, a title over each panel, two lines of map labels under it
    top, bottom, gap = 0.55, 0.45, 0.8
    panel = (height - top - bottom - (n - 1) * gap) / n
    axes = fig.subplots(n, 1, squeeze=False, gridspec_kw={
        "left": 0.75 / width, "right": 1.0 - 0.15 / width, "top": 1.0 - top / height,
        "bottom": bottom / height, "hspace": gap / panel})[:, 0]
    for k, (ax, key) in enumerate(zip(axes, metrics, strict=True)):
        mdef = METRICS[key]
        letter = "abcdefghijklmnopqrstuvwxyz"[k] if n > 1 else ""
        _bar_panel(ax, mdef, results.stats(mdef.column), scenes, methods, reference, letter)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0), ncol=min(len(methods), 4),
               fontsize=8, frameon=False)
    _save(fig, Path(path))


def _voxel_size_m(results: Results, row: dict[str, str]) -> float | None:
    """A run's voxel edge: results.csv's voxel_size_m, else the sweep's map.resolution_m."""
    for v in (row.get("voxel_size_m", ""), results.definition.config.get("map", {}).get("resolution_m")):
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            continue
        if f > 0:
            return f
    return None


def volume_png(path: str | Path, scene: str, by_time: dict[str, list[tuple[np.ndarray, np.ndarray]]],
               by_distance: dict[str, list[tuple[np.ndarray, np.ndarray]]], t_max: float | None = None,
               d_max: float | None = None) -> None:
    """Explored volume against elapsed time (left) and travelled distance (right), one map."""
    t_runs, d_runs = check_curves(by_time), check_curves(by_distance)
    top = max(float(y.max()) for runs in t_runs.values() for _, y in runs)
    fig = Figure(figsize=(11.0, 3.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2)
    draw_curves(left, t_runs, "elapsed time (s)", "explored volume (m³)",
                f"{scene}: explored volume vs time", x_max=t_max, y_max=top)
    draw_curves(right, d_runs, "distance (m)", "explored volume (m³)",
                f"{scene}: explored volume vs distance", x_max=d_max, y_max=top)
    _save(fig, Path(path))


def elapsed_auc_png(path: str | Path, results: Results) -> None:
    """Elapsed time against AUC per map: each method a point at its means, whiskers of one
    standard deviation over its runs in both; up and left is slower and covers less early."""
    scenes, methods = results.scenes, results.methods
    auc, elapsed = results.stats(METRICS["auc"].column), results.stats(METRICS["elapsed"].column)
    n = max(1, len(scenes))
    fig = Figure(figsize=(4.2 * n, 3.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, s in zip(axes, scenes, strict=False):
        for i, m in enumerate(methods):
            a, e = auc.get((s, m)), elapsed.get((s, m))
            if a is None or e is None:
                continue
            ax.errorbar([a.mean], [e.mean], xerr=[a.std], yerr=[e.std], fmt="o", ms=5, capsize=3, lw=0.9,
                        color=METHOD_COLORS[i % len(METHOD_COLORS)], label=m)
        ax.set_xlabel(f"{METRICS['auc'].label} ({METRICS['auc'].unit})", fontsize=8)
        ax.set_ylabel("elapsed time (s)", fontsize=8)
        ax.set_title(f"{s}: elapsed time vs AUC (mean ± sd over runs)", fontsize=9, loc="left")
        ax.grid(True, color="#dddddd", lw=0.6)
        ax.tick_params(labelsize=7)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4), fontsize=7, frameon=False)
    _save(fig, Path(path))


def write_figures(results: Results, reference: str, metrics: Sequence[str], folder: str | Path,
                  panels: bool = False) -> list[Path]:
    """The report's figures into ``folder``: ``bars.png`` (one panel per metric, as the paper's
    Figs. 5 and 6), a coverage-distance plot per map and, with ``panels``, each bar panel on its
    own as ``bars_<metric>.png`` (drawing them doubles the report's time); ``elapsed_vs_auc.png``
    when ``metrics`` names it. Returns the files."""
    folder = Path(folder)
    files: list[Path] = []
    if "elapsed_vs_auc" in metrics:
        files.append(folder / "elapsed_vs_auc.png")
        elapsed_auc_png(files[-1], results)
    metrics = [k for k in metrics if k not in PLOT_FIGURES]  # the rest are bar panels
    if metrics:
        if panels or len(metrics) == 1:
            for key in metrics:
                files.append(folder / f"bars_{key}.png")
                bars_png(files[-1], results, reference, [key])
        if len(metrics) > 1:
            files.append(folder / "bars.png")
            bars_png(files[-1], results, reference, metrics)
    for scene in results.scenes:
        curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        d_max = 0.0
        for r in results.done:
            if r["scene"] != scene:
                continue
            c = read_curve(results.out / "runs" / scene / r["method"] / r["run"] / "curve.csv")
            curves.setdefault(r["method"], []).append((c[:, 0], c[:, 2]))
            d_max = max(d_max, float(r["d_max_m"] or 0.0))
        ordered = {m: curves[m] for m in results.methods if m in curves}
        files.append(folder / f"curves_{scene}.png")
        coverage_curve_png(files[-1], ordered, xlabel="distance (m)",
                           title=f"{scene}: coverage vs distance (held to d_max = {d_max:.1f} m)",
                           x_max=d_max or None)
        volume = _volume_curves(results, scene)
        if volume is not None:
            files.append(folder / f"volume_{scene}.png")
            volume_png(files[-1], scene, volume[0], volume[1], d_max=d_max or None)
    return files


def _volume_curves(results: Results, scene: str):
    """Per method, (time, volume) and (distance, volume) runs of one map; None when a finished
    run lacks its observable-set size or voxel size (runs written before either was recorded)."""
    by_time: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    by_distance: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for r in results.done:
        if r["scene"] != scene:
            continue
        voxel = _voxel_size_m(results, r)
        try:
            observable = float(r.get("observable_voxels", ""))
        except ValueError:
            return None
        if voxel is None or not observable > 0:
            return None
        c = read_curve(results.out / "runs" / scene / r["method"] / r["run"] / "curve.csv")
        v = volume_curve_m3(c[:, 2], observable, voxel)
        by_time.setdefault(r["method"], []).append((c[:, 1], v))
        by_distance.setdefault(r["method"], []).append((c[:, 0], v))
    if not by_time:
        return None
    order = [m for m in results.methods if m in by_time]
    return {m: by_time[m] for m in order}, {m: by_distance[m] for m in order}
