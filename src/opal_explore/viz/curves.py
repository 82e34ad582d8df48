"""Coverage curves of one map: coverage % against distance (or time), one colour per method.

With several runs of a method the figure shows their mean and a min–max band, after holding
each run at its final value up to the longest run of the map (the ``C̃(d)`` of the paper's AUC,
DESIGN.md "Metrics"), so that a method whose runs end early is not averaged against nothing.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from opal_explore.errors import OpalInputError
from opal_explore.io import atomic_write_bytes

# Okabe–Ito colours (readable by colour-blind readers), then matplotlib's tab10 for more methods.
METHOD_COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
                 "#000000", "#8c564b", "#7f7f7f", "#bcbd22", "#17becf"]
DPI = 150
GRID_POINTS = 600  # samples of the common distance grid

Run = tuple[np.ndarray, np.ndarray]


def _check_run(method: str, n: int, run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Both arrays 1-D, same length, x non-decreasing, finite: else say which run is wrong."""
    try:
        x, y = run
    except (TypeError, ValueError) as exc:
        raise OpalInputError(f"curve {method!r} run {n}: expected a pair (x, coverage)") from exc
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if len(x) == 0 or len(x) != len(y):
        raise OpalInputError(f"curve {method!r} run {n}: x has {len(x)} samples, coverage {len(y)}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise OpalInputError(f"curve {method!r} run {n}: non-finite values")
    if np.any(np.diff(x) < 0):
        raise OpalInputError(f"curve {method!r} run {n}: x must not decrease")
    return x, y


def hold_resample(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``y(x)`` linearly interpolated onto ``grid``, held at its first value before the first
    sample and at its final value after the last one."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(x) == 1:
        return np.full(len(grid), y[0])
    return np.interp(grid, x, y, left=y[0], right=y[-1])


def check_curves(curves: Mapping[str, Sequence[Run]]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Every run of every method checked (OpalInputError naming the one that is wrong)."""
    if not curves:
        raise OpalInputError("no coverage curves to plot")
    checked: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for method, runs in curves.items():
        if len(runs) == 0:
            raise OpalInputError(f"curve {method!r} has no runs")
        checked[method] = [_check_run(method, n, run) for n, run in enumerate(runs)]
    return checked


def draw_curves(ax, checked: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]], xlabel: str,
                ylabel: str, title: str = "", x_max: float | None = None, y_max: float | None = None) -> None:
    """One panel of held curves (see :func:`coverage_curve_png`) on the matplotlib axes ``ax``;
    the y axis from 0 to ``y_max`` (default: the largest value, at least 100)."""
    x_end = max(float(x[-1]) for runs in checked.values() for x, _ in runs)
    x_start = min(0.0, min(float(x[0]) for runs in checked.values() for x, _ in runs))
    if x_max is None:
        x_max = x_end
    if not x_max > x_start:
        x_max = x_start + 1.0
    grid = np.linspace(x_start, x_max, GRID_POINTS)
    any_end = False
    for n, (method, runs) in enumerate(checked.items()):
        color = METHOD_COLORS[n % len(METHOD_COLORS)]
        ys = np.stack([hold_resample(x, y, grid) for x, y in runs])
        label = method if len(runs) == 1 else f"{method} (n={len(runs)})"
        if len(runs) > 1:
            ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=color, alpha=0.18,
                            linewidth=0)
        ax.plot(grid, ys.mean(axis=0), color=color, lw=1.8, label=label)
        # Where each run really ended: past it the curve is held, not measured.
        ends = np.array([[x[-1], y[-1]] for x, y in runs if x[-1] < x_max])
        if len(ends):
            ax.plot(ends[:, 0], ends[:, 1], ls="", marker="|", ms=7, mew=1.2, color=color)
            any_end = True
    if any_end:
        ax.plot([], [], ls="", marker="|", ms=7, mew=1.2, color="#555555", label="run ends (held after)")

    ax.set_xlim(x_start, x_max)
    if y_max is None:
        y_max = max(100.0, max(float(y.max()) for runs in checked.values() for _, y in runs))
    ax.set_ylim(0.0, max(float(y_max), 1e-9) * 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, color="#dddddd", lw=0.6)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.legend(loc="lower right", fontsize=8, frameon=True, framealpha=0.9, edgecolor="#cccccc")


def coverage_curve_png(path: str | Path, curves: Mapping[str, Sequence[Run]],
                       xlabel: str = "distance (m)", title: str = "",
                       ylabel: str = "coverage (%)", x_max: float | None = None) -> None:
    """Write the coverage-curve figure of one map to ``path`` (PNG).

    ``curves`` maps a method name to its runs, each ``(x, coverage_percent)`` with ``x`` the
    travelled distance (or elapsed time, with ``xlabel`` to match). Every run is held at its final
    value up to ``x_max`` (default: the longest run over all methods). One run: its line; several:
    the mean line over a min–max band. Methods keep the order of ``curves``.
    """
    checked = check_curves(curves)
    fig = Figure(figsize=(6.0, 3.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    draw_curves(fig.add_subplot(), checked, xlabel, ylabel, title, x_max)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    atomic_write_bytes(path, buf.getvalue())
