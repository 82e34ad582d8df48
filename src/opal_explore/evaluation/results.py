"""A sweep's results as the report and the figures read them: the sweep definition and
results.csv rows, checked (``load_results``), their per-map statistics (``Stats``) and the
reference method (``choose_reference``). Below both ``report.py`` and ``figures.py``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.evaluation.store import ResultStore, SweepDefinition, read_results_csv


@dataclass(frozen=True)
class Stats:
    """Per-map statistics of one metric of one method over its finished runs."""

    mean: float
    std: float  # population standard deviation (0 for one run)
    min: float
    max: float
    n: int


@dataclass
class Results:
    """A sweep's definition and results.csv rows, checked."""

    out: Path
    definition: SweepDefinition
    rows: list[dict[str, str]]

    @property
    def scenes(self) -> list[str]:
        """Scenes with at least one finished run, in sweep order."""
        have = {r["scene"] for r in self.done}
        return [s for s in self.definition.scenes if s in have]

    @property
    def methods(self) -> list[str]:
        have = {r["method"] for r in self.done}
        return [m for m in self.definition.methods if m in have]

    @property
    def done(self) -> list[dict[str, str]]:
        return [r for r in self.rows if r["status"] == "done"]

    def stats(self, column: str) -> dict[tuple[str, str], Stats]:
        """Per (scene, method): statistics of ``column`` over the finished runs."""
        values: dict[tuple[str, str], list[float]] = {}
        for r in self.done:
            try:
                v = float(r.get(column, ""))
            except ValueError:
                continue
            if math.isfinite(v):
                values.setdefault((r["scene"], r["method"]), []).append(v)
        return {k: Stats(float(np.mean(v)), float(np.std(v)), float(np.min(v)), float(np.max(v)), len(v))
                for k, v in values.items()}


def load_results(out: str | Path) -> Results:
    """The sweep under ``out``; OpalInputError when it is not one or its files are corrupt."""
    store = ResultStore(out)
    if not store.sweep_path.exists():
        raise OpalInputError(f"{out}: not a sweep folder (no sweep.json): run 'opal bench --out {out}' first")
    definition = store.read_definition()
    assert definition is not None
    if not store.results_path.exists():
        raise OpalInputError(f"{out}: no results.csv yet: the sweep has not recorded a run")
    rows = read_results_csv(store.results_path, definition)
    return Results(out=Path(out), definition=definition, rows=rows)


def choose_reference(results: Results, reference: str | None) -> tuple[str, str]:
    """The reference method and a note ('' when it is the one asked for or stored)."""
    from opal_explore.evaluation.experiments import canonical_method

    methods = results.methods
    if not methods:
        raise OpalInputError(f"{results.out}: no finished run to report on")
    if reference is not None:
        ref = canonical_method(reference)
        if ref not in results.definition.methods:
            raise OpalInputError(f"reference {reference!r} is not a method of the sweep "
                                 f"({', '.join(results.definition.methods)})")
        if ref not in methods:
            raise OpalInputError(f"reference {ref} has no finished run in {results.out}")
        return ref, ""
    stored = results.definition.reference
    if stored in methods:
        return stored, ""
    note = (f"the sweep's reference {stored} has no finished run: gains are against {methods[0]}"
            if stored else "")
    return methods[0], note
