"""``opal report``: the paper's tables and figures from a sweep's result store.

Table I (per-map): for each metric, the per-map mean of every method, then for each method
but the reference its gain or loss against the reference computed on the per-map means
(``+9.3%``; elapsed times as a ratio, ``3.7x``), with an average column that is the mean of
the per-map gains. Written as markdown, CSV and LaTeX, plus a long per-map summary
(mean, std, min, max, n) of every metric. Figures in the style of Figs. 5 and 6
(``figures.py``): per-map grouped bars relative to the reference, coverage-versus-distance
curves per map and the field's explored volume against time and distance. The table also
carries the exploration efficiency (m³/s, ``FIELD_TABLE``) when the runs record it. Failed runs
take no part.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.evaluation.metrics import (
    DEFAULT_FIGURES,
    DEFAULT_TABLE,
    FIELD_TABLE,
    METRICS,
    MetricDef,
    check_figure_keys,
    check_metric_keys,
    gain_pct,
    ratio,
)
from opal_explore.evaluation.results import Results, choose_reference, load_results
from opal_explore.evaluation.store import SweepDefinition
from opal_explore.io import atomic_write_text, write_csv

# ---------------------------------------------------------------- Table I


@dataclass
class TableRow:
    metric: str  # label on the first row of a block, else ''
    quantity: str  # method name, or "<method> gain/loss w.r.t. <ref>"
    method: str
    kind: str  # "value" | "gain"
    values: list[float]  # per map (nan: no data)
    average: float = math.nan  # gain rows: mean of the per-map gains
    best: list[bool] = field(default_factory=list)  # value rows: best on that map


@dataclass
class Table:
    scenes: list[str]
    reference: str
    blocks: list[tuple[MetricDef, list[TableRow]]]
    runs: dict[tuple[str, str], int]  # finished runs per (scene, method)
    # (scene, method) whose model answers fell back too often in some run (FALLBACK_MARK on its values)
    flagged: set[tuple[str, str]] = field(default_factory=set)


FALLBACK_MARK = "†"  # a value of runs whose model answers fell back to NFP's choice too often


@dataclass(frozen=True)
class FallbackFlag:
    """Finished runs of one (scene, method) whose fallback share (fallbacks / queries) exceeds
    ``llm.fallback_flag_share``: ``flagged`` of ``runs``, and the largest share."""

    flagged: int
    runs: int
    max_share: float


def fallback_flags(results: Results, threshold: float) -> dict[tuple[str, str], FallbackFlag]:
    """The (scene, method) pairs with a run whose model answers fell back more than ``threshold``
    of the time (the share from ``llm_fallback_share``, else ``llm_fallbacks / llm_queries``)."""
    shares: dict[tuple[str, str], list[float]] = {}
    for r in results.done:
        try:
            share = float(r.get("llm_fallback_share") or "nan")
            if not math.isfinite(share):
                queries = float(r.get("llm_queries") or 0)
                share = float(r.get("llm_fallbacks") or 0) / queries if queries > 0 else 0.0
        except ValueError:
            continue
        shares.setdefault((r["scene"], r["method"]), []).append(share)
    return {k: FallbackFlag(sum(x > threshold for x in v), len(v), max(v))
            for k, v in shares.items() if any(x > threshold for x in v)}


def fallback_threshold(definition: SweepDefinition) -> float:
    from opal_explore.config import LlmConfig

    try:
        return float(definition.config.get("llm", {}).get("fallback_flag_share", LlmConfig.fallback_flag_share))
    except (AttributeError, TypeError, ValueError):
        return LlmConfig.fallback_flag_share


def build_table(results: Results, reference: str, metrics: Sequence[str]) -> Table:
    """The per-map table: per-map means, gains on the means, average of the per-map gains."""
    scenes, methods = results.scenes, results.methods
    blocks = []
    for key in metrics:
        mdef = METRICS[key]
        st = results.stats(mdef.column)
        value_rows = []
        for m in methods:
            vals = [st[(s, m)].mean if (s, m) in st else math.nan for s in scenes]
            value_rows.append(TableRow("", m, m, "value", vals))
        for j in range(len(scenes)):
            col = [row.values[j] for row in value_rows]
            finite = [v for v in col if math.isfinite(v)]
            best = (max(finite) if mdef.higher_is_better else min(finite)) if finite else math.nan
            for row in value_rows:
                row.best.append(len(finite) > 1 and row.values[j] == best)
        ref_vals = next(r.values for r in value_rows if r.method == reference)
        gain_rows = []
        for row in value_rows:
            if row.method == reference:
                continue
            f = ratio if mdef.gain == "ratio" else gain_pct
            gains = [f(v, r) for v, r in zip(row.values, ref_vals, strict=True)]
            finite = [g for g in gains if math.isfinite(g)]
            gain_rows.append(TableRow("", f"{row.method} gain/loss w.r.t. {reference}", row.method, "gain",
                                      gains, float(np.mean(finite)) if finite else math.nan))
        rows = value_rows + gain_rows
        arrow = "↑" if mdef.higher_is_better else "↓"
        rows[0].metric = f"{mdef.label} ({mdef.unit}) {arrow}"
        blocks.append((mdef, rows))
    count = {k: v.n for k, v in results.stats("distance_m").items()}
    flagged = set(fallback_flags(results, fallback_threshold(results.definition)))
    return Table(scenes=scenes, reference=reference, blocks=blocks, runs=count, flagged=flagged)


def _fmt(row: TableRow, mdef: MetricDef, v: float) -> str:
    if not math.isfinite(v):
        return "–"
    if row.kind == "value":
        return f"{v:.{mdef.decimals}f}"
    return f"{v:.1f}x" if mdef.gain == "ratio" else f"{v:+.1f}%"


def _cells(table: Table) -> list[tuple[MetricDef, TableRow, list[str], str]]:
    out = []
    for mdef, rows in table.blocks:
        for row in rows:
            cells = [_fmt(row, mdef, v) for v in row.values]
            cells = [c + FALLBACK_MARK if (s, row.method) in table.flagged and c != "–" else c
                     for s, c in zip(table.scenes, cells, strict=True)]
            avg = _fmt(row, mdef, row.average) if row.kind == "gain" else ""
            out.append((mdef, row, cells, avg))
    return out


def render_markdown(table: Table, notes: Sequence[str] = ()) -> str:
    head = ["Metric", "Quantity", *table.scenes, "Average"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---", "---"] + [":-:"] * (len(head) - 2)) + "|"]
    for _, row, cells, avg in _cells(table):
        cells = [f"**{c}**" if row.kind == "value" and row.best[j] else c for j, c in enumerate(cells)]
        lines.append("| " + " | ".join([row.metric, row.quantity, *cells, avg]) + " |")
    counts = sorted(set(table.runs.values())) or [0]
    n = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    foot = [f"Per-map means over {n} finished runs per map and method; gains against {table.reference} "
            "computed on the per-map means (times as ratios); Average = mean of the per-map gains; "
            "best per map in bold."]
    return "\n".join(lines + [""] + foot + [f"Note: {n}" for n in notes if n]) + "\n"


def render_csv(table: Table) -> str:
    buf = io.StringIO()
    import csv

    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["metric", "quantity", *table.scenes, "average"])
    current = ""
    for mdef, row, cells, avg in _cells(table):
        current = mdef.key if row.metric else current
        w.writerow([current, row.quantity, *cells, avg])
    return buf.getvalue()


def latex_method(name: str) -> str:
    """The paper's spelling: opal-nfp@10 -> OPAL-NFP$_{10}$, opal-nf@global -> OPAL-NF$_{\\mathrm{global}}$,
    opal-nfp@10+partial -> OPAL-NFP$_{10}$ (partial)."""
    import re

    m = re.fullmatch(r"opal-([a-z]+)@([^+]+)(?:\+(.+))?", name)
    if m:
        sub = r"\mathrm{global}" if m.group(2) == "global" else m.group(2)
        return f"OPAL-{m.group(1).upper()}$_{{{sub}}}$" + (f" ({m.group(3)})" if m.group(3) else "")
    return _latex_escape(name.upper() if name in ("eden", "falcon", "fuel") else name)


def _latex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"), ("#", r"\#"),
                 ("_", r"\_"), ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\^{}")):
        text = text.replace(a, b)
    return text


def render_latex(table: Table, caption: str = "") -> str:
    n = len(table.scenes)
    lines = [r"\begin{table}[t]", r"\centering", r"\setlength{\tabcolsep}{3pt}",
             r"\resizebox{\columnwidth}{!}{%", r"\begin{tabular}{ll" + "c" * (n + 1) + "}", r"\hline",
             " & ".join(["Metric", "Quantity", *(_latex_escape(s) for s in table.scenes), "Average"]) + r" \\",
             r"\hline"]
    ref = latex_method(table.reference)
    for _, row, cells, avg in _cells(table):
        if row.metric and lines[-1] != r"\hline":
            lines.append(r"\hline")
        metric = row.metric.replace("↑", r"$\uparrow$").replace("↓", r"$\downarrow$").replace("%·m", r"\%$\cdot$m")
        metric = metric.replace("(%)", r"(\%)")
        quantity = (latex_method(row.method) if row.kind == "value"
                    else f"{latex_method(row.method)} gain/loss w.r.t. {ref}")
        cells = [c.replace("%", r"\%").replace("–", "--").replace(FALLBACK_MARK, r"$^{\dagger}$") for c in cells]
        cells = [rf"\textbf{{{c}}}" if row.kind == "value" and row.best[j] else c for j, c in enumerate(cells)]
        lines.append(" & ".join([metric, quantity, *cells, avg.replace("%", r"\%")]) + r" \\")
    lines += [r"\hline", r"\end{tabular}%", "}"]
    if caption:
        lines.append(rf"\caption{{{_latex_escape(caption)}}}")
    lines += [r"\end{table}"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- the report


@dataclass
class Report:
    folder: Path
    files: list[Path]
    markdown: str
    notes: list[str]
    wall_s: float


def oracle_section(results: Results) -> str:
    """Markdown: per map and method, the mean distance when the run first reached the oracle
    run's final coverage over the oracle's distance to it (empty without oracle runs)."""
    at = results.stats("distance_over_oracle")
    total = results.stats("distance_total_over_oracle")
    if not total:
        return ""
    lines = ["", "## Distance over the oracle at the oracle's final coverage", "",
             "| map | method | at equal coverage | runs there / runs | whole runs |", "|---|---|---:|---:|---:|"]
    for s in results.scenes:
        for m in results.methods:
            if (s, m) not in total:
                continue
            a = at.get((s, m))
            lines.append(f"| {s} | {m} | {f'{a.mean:.3f}' if a else 'not reached'} | {a.n if a else 0} / "
                         f"{total[(s, m)].n} | {total[(s, m)].mean:.3f} |")
    return "\n".join(lines) + "\n"


def write_report(out: str | Path, reference: str | None = None, report_dir: str | Path | None = None,
                 figures: bool = True, panels: bool = False) -> Report:
    """Tables (md, csv, tex), the per-map summary and the figures into ``OUT/report/``."""
    t0 = time.perf_counter()
    results = load_results(out)
    ref, note = choose_reference(results, reference)
    notes = [note] if note else []
    d = results.definition
    unused = [m for m in d.methods if m not in results.methods]
    if unused:
        notes.append(f"no finished run of {', '.join(unused)}")
    if d.left_out:
        notes.append("left out of the sweep (not available): " + ", ".join(d.left_out))
    policy = (d.config.get("opal") or {}).get("pan_policy", "full")
    if policy != "full":
        notes.append(f"pan policy {policy} (opal.pan_policy) for every OPAL method that pans without "
                     "a +POLICY in its name")
    failed = sum(1 for r in results.rows if r["status"] == "failed")
    if failed:
        notes.append(f"{failed} failed run(s) excluded (see results.csv)")
    threshold = fallback_threshold(d)
    flags = fallback_flags(results, threshold)
    if flags:
        notes.append(f"{FALLBACK_MARK} more than {100 * threshold:g} % of the model's answers fell back to "
                     "the NFP choice (column llm_fallback_share of results.csv): " + "; ".join(
                         f"{m} on {s} in {f.flagged} of {f.runs} runs (up to {100 * f.max_share:.0f} %)"
                         for (s, m), f in sorted(flags.items(), key=lambda kv: (kv[0][1], kv[0][0]))))
    table_keys = check_metric_keys(d.table or DEFAULT_TABLE, "sweep.json")
    table_keys += tuple(k for k in FIELD_TABLE if k not in table_keys and results.stats(METRICS[k].column))
    figure_keys = check_figure_keys(d.figures or DEFAULT_FIGURES, "sweep.json")
    folder = Path(report_dir) if report_dir is not None else Path(out) / "report"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OpalInputError(f"cannot create the report folder {folder}: {exc.strerror or exc}") from exc

    table = build_table(results, ref, table_keys)
    name = ", ".join(d.experiments) or "sweep"
    md = f"# {name}: per-map comparison\n\n" + render_markdown(table, notes) + oracle_section(results)
    files = [folder / "table.md", folder / "table.csv", folder / "table.tex", folder / "summary.csv"]
    atomic_write_text(files[0], md)
    atomic_write_text(files[1], render_csv(table))
    atomic_write_text(files[2], render_latex(table, caption=f"Per-map comparison against {ref} ({name})"))
    header = ["scene", "method", "metric", "n", "mean", "std", "min", "max"]
    summary = []
    for key, mdef in METRICS.items():
        st = results.stats(mdef.column)
        for s in results.scenes:
            for m in results.methods:
                if (s, m) in st:
                    x = st[(s, m)]
                    summary.append([s, m, key, x.n, round(x.mean, 4), round(x.std, 4), round(x.min, 4),
                                    round(x.max, 4)])
    write_csv(files[3], header, summary)
    if figures:
        from opal_explore.evaluation.figures import write_figures

        files += write_figures(results, ref, figure_keys, folder, panels=panels)
    return Report(folder=folder, files=files, markdown=md, notes=notes, wall_s=time.perf_counter() - t0)
