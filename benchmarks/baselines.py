"""The baselines against OPAL-NFP10 and the oracle, over several starts (issue 16, "Measured").

Flies every scene x method x start (start K with seed K) and prints, per scene and method, the
medians over the starts of: coverage, distance, elapsed time, mean flight speed (distance /
T_exec), stops per 100 m (speed below ``sim.stop_speed_mps`` after flying faster), AUC (common
``d_max`` per scene), T_compute (hovering for decisions), compute per metre (all planning, hovering
and in flight: ``time_planning_s`` / distance) and its ratio to OPAL-NFP10's in the same run,
planning time in flight, and distance over the oracle's at the oracle's final coverage (each
run's distance when it first reached the coverage the oracle run from the same start ended
with). Then the issue's targets, each with the figures it rests on. Prints, never asserts.

    python benchmarks/baselines.py [--workers 2] [--starts 0,1,2] [--methods ...] [--scenes ...]
    python benchmarks/baselines.py --from DIR   # tabulate run folders DIR/<scene>/<method>/<start>
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

from _common import add_run_options, fly_jobs, shared_scene

METHODS = ["opal-nfp@10", "fuel", "falcon", "eden", "oracle"]
REFERENCE = "opal-nfp@10"
BASELINES = ("fuel", "falcon", "eden")


def default_scenes() -> list[str]:
    return ["office-small", "office-medium", shared_scene("complex_office"), shared_scene("octa_maze")]


def _name(scene: str) -> str:
    return Path(scene).stem if scene.endswith(".yaml") else scene


def _folder(root: str, scene: str, method: str, start: int) -> Path:
    return Path(root) / _name(scene) / method.replace("@", "_") / str(start)


def _read(root: str, scene: str, method: str, start: int):
    p = _folder(root, scene, method, start) / "metrics.json"
    return (scene, method, start, json.loads(p.read_text())) if p.is_file() else None


def _distance_at(curve, coverage: float) -> float:
    """Distance at which a run first reached ``coverage`` (inf when it never did)."""
    import numpy as np

    hit = np.flatnonzero(curve[:, 2] >= coverage - 1e-9)
    return float(curve[hit[0], 0]) if len(hit) else float("inf")


def _med(values: list[float]) -> float:
    vals = [v for v in values if v == v]
    return statistics.median(vals) if vals else float("nan")


COLS = ["coverage %", "distance m", "elapsed s", "speed m/s", "stops/100 m", "turnbacks/100 m", "AUC %m", "T_compute s",
        "compute/m s", f"vs {REFERENCE}", "planning in flight s", "d / oracle @cov"]
CAUSES = ("arrival", "reversal", "brake")
# issue 16's targets for a baseline (the medians over the starts)
TARGET_SPEED_MPS = 1.2
TARGET_STOPS_PER_100M = 5.0
TARGET_COMPUTE_OVER_REFERENCE = 3.0
TARGET_COVERAGE_PCT = 95.0


def _arguments() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_options(ap, METHODS, "0,1,2", None, "comma-separated scene names or YAML files")
    return ap.parse_args()


def _results(args, root: str, scenes: list[str], methods: list[str], starts: list[int]) -> list:
    """(scene, method, start, metrics) of every run: read from ``--from``, else flown."""
    if args.from_dir:
        return [r for s in scenes for m in methods for k in starts if (r := _read(root, s, m, k))]
    jobs = [(s, m, k, str(_folder(root, s, m, k)), args.sets) for s in scenes for m in methods for k in starts]
    jobs.sort(key=lambda j: j[1] != "oracle")  # the oracle plans longest: first
    return fly_jobs(jobs, args.workers, _name)


def _columns(by: dict, curves: dict, s: str, m: str, starts: list[int], d_max: float) -> dict[str, list[float]]:
    """Each column's values over the starts of one scene and method."""
    from opal_explore.evaluation.metrics import coverage_auc

    acc: dict[str, list[float]] = {c: [] for c in COLS}
    for k in starts:
        r = by.get((s, m, k))
        if r is None:
            continue
        c = curves.get((s, m, k))
        acc["coverage %"].append(r["coverage_pct"])
        acc["distance m"].append(r["distance_m"])
        acc["elapsed s"].append(r["time_elapsed_s"])
        acc["speed m/s"].append(r.get("mean_flight_speed_mps", r["distance_m"] / max(r["time_exec_s"], 1e-9)))
        acc["stops/100 m"].append(r.get("stops_per_100m", float("nan")))
        acc["turnbacks/100 m"].append(100.0 * r.get("in_flight_turnbacks", float("nan")) / max(r["distance_m"], 1e-9))
        acc["AUC %m"].append(coverage_auc(c[:, 0], c[:, 2], d_max) if c is not None else float("nan"))
        acc["T_compute s"].append(r["time_compute_s"])
        planning = r.get("time_planning_s", r["time_compute_s"])  # hovering + in flight
        acc["compute/m s"].append(planning / max(r["distance_m"], 1e-9))
        acc["planning in flight s"].append(r.get("time_planning_in_flight_s", float("nan")))
        o, oc = by.get((s, "oracle", k)), curves.get((s, "oracle", k))
        if o is not None and c is not None and oc is not None:
            acc["d / oracle @cov"].append(_distance_at(c, o["coverage_pct"]) / max(o["distance_m"], 1e-9))
    return acc


def _medians_table(by: dict, curves: dict, scenes: list[str], methods: list[str], starts: list[int],
                   args) -> dict[tuple[str, str], dict[str, float]]:
    """Print the table of medians over the starts; return them per (scene, method)."""
    print(f"medians over starts {args.starts}" + (f", with {' '.join(args.sets)}" if args.sets else ""))
    print("| scene | method | " + " | ".join(COLS) + " |")
    print("|---" * (2 + len(COLS)) + "|")
    summary: dict[tuple[str, str], dict[str, float]] = {}
    for s in scenes:
        here = [m for m in methods if any((s, m, k) in by for k in starts)]
        if not here:
            continue
        d_max = max(by[(s, m, k)]["distance_m"] for m in here for k in starts if (s, m, k) in by)
        rows = {m: _columns(by, curves, s, m, starts, d_max) for m in here}
        ref_cpm = _med(rows[REFERENCE]["compute/m s"]) if REFERENCE in rows else float("nan")
        for m, acc in rows.items():
            med = {c: _med(v) for c, v in acc.items() if c != f"vs {REFERENCE}"}
            med[f"vs {REFERENCE}"] = med["compute/m s"] / ref_cpm if ref_cpm > 0 else float("nan")
            summary[(s, m)] = med
            cells = [f"{med[c]:.2f}" if c in ("speed m/s", f"vs {REFERENCE}", "d / oracle @cov") else
                     f"{med[c]:.4f}" if c == "compute/m s" else f"{med[c]:.1f}" for c in COLS]
            print(f"| {_name(s)} | {m} | " + " | ".join(cells) + " |")
    return summary


def _stops_table(by: dict, scenes: list[str], methods: list[str], starts: list[int]) -> None:
    print("\nstops per 100 m by cause (medians; arrival: a plan's end, reversal: a path that turns"
          " back, brake: the path blocked, a pan or a finish)")
    print("| scene | method | " + " | ".join(CAUSES) + " |")
    print("|---" * (2 + len(CAUSES)) + "|")
    for s in scenes:
        for m in methods:
            runs = [by[(s, m, k)] for k in starts if (s, m, k) in by and "stops_by_cause" in by[(s, m, k)]]
            if runs:
                per = [_med([100.0 * r["stops_by_cause"][c] / max(r["distance_m"], 1e-9) for r in runs]) for c in CAUSES]
                print(f"| {_name(s)} | {m} | " + " | ".join(f"{v:.1f}" for v in per) + " |")


def _baseline_fails(med: dict[str, float]) -> list[str]:
    """The targets one baseline's medians miss, each with the figure it rests on."""
    fails = []
    if not med["speed m/s"] >= TARGET_SPEED_MPS:
        fails.append(f"speed {med['speed m/s']:.2f} < {TARGET_SPEED_MPS:g} m/s")
    if not med["stops/100 m"] <= TARGET_STOPS_PER_100M:
        fails.append(f"{med['stops/100 m']:.1f} stops/100 m > {TARGET_STOPS_PER_100M:g}")
    if math.isnan(med[f"vs {REFERENCE}"]):
        fails.append(f"compute/m not compared ({REFERENCE} not flown)")
    elif not med[f"vs {REFERENCE}"] <= TARGET_COMPUTE_OVER_REFERENCE:
        fails.append(f"compute/m {med[f'vs {REFERENCE}']:.2f}x of {REFERENCE} > {TARGET_COMPUTE_OVER_REFERENCE:g}x")
    if not med["coverage %"] >= TARGET_COVERAGE_PCT:
        fails.append(f"coverage {med['coverage %']:.1f} % < {TARGET_COVERAGE_PCT:g} %")
    return fails


def _pairs(by: dict, scenes: list[str], a: str = "falcon", b: str = "fuel") -> None:
    """``a`` over ``b`` run by run (same scene, same start): distance and elapsed ratios, how many
    runs ``a`` flew no farther / finished no later, per scene and pooled over every scene. One
    start moves a method's flight by up to 25 % (docs/baselines.md), so the pooled figures over
    many scenes and starts are the ones an ordering can rest on."""
    pooled: dict[str, list[float]] = {"distance": [], "elapsed": []}
    lines = []
    for s in scenes:
        keys = sorted(k for (sc, m, k) in by if sc == s and m == a and (s, b, k) in by)
        if not keys:
            continue
        rd = [by[(s, a, k)]["distance_m"] / by[(s, b, k)]["distance_m"] for k in keys]
        re = [by[(s, a, k)]["time_elapsed_s"] / by[(s, b, k)]["time_elapsed_s"] for k in keys]
        pooled["distance"] += rd
        pooled["elapsed"] += re
        lines.append(f"  {_name(s)} (starts {','.join(map(str, keys))}): distance " + " ".join(f"{r:.3f}" for r in rd)
                     + f" (median {_med(rd):.3f}, no farther {sum(r <= 1 for r in rd)}/{len(rd)}); elapsed median "
                     f"{_med(re):.3f} (no later {sum(r <= 1 for r in re)}/{len(re)})")
    if not lines:
        return
    print(f"\n{a} over {b}, run by run (same scene and start):")
    print("\n".join(lines))
    n = len(pooled["distance"])
    print(f"  pooled over {n} runs: distance median {_med(pooled['distance']):.3f} "
          f"(no farther {sum(r <= 1 for r in pooled['distance'])}/{n}), elapsed median "
          f"{_med(pooled['elapsed']):.3f} (no later {sum(r <= 1 for r in pooled['elapsed'])}/{n})")


def _targets(by: dict, summary: dict[tuple[str, str], dict[str, float]], scenes: list[str]) -> None:
    _pairs(by, scenes)
    print("\ntargets (issue 16):")
    for s in scenes:
        f, fa = summary.get((s, "fuel")), summary.get((s, "falcon"))
        if f and fa:
            ok = fa["distance m"] <= f["distance m"] and fa["elapsed s"] <= f["elapsed s"]
            print(f"  {_name(s)}: falcon {fa['distance m']:.1f} m / {fa['elapsed s']:.1f} s vs fuel "
                  f"{f['distance m']:.1f} m / {f['elapsed s']:.1f} s: {'met' if ok else 'NOT met'}")
    for (s, m), med in summary.items():
        if m in BASELINES:
            fails = _baseline_fails(med)
            print(f"  {_name(s)} {m}: " + ("all met" if not fails else "; ".join(fails)))
    collisions = sum(r.get("collisions", 0) for r in by.values())
    print(f"  collisions over all {len(by)} runs: {collisions}")
    compiled = sum(r.get("kernels_compiled_in_mission", 0) for r in by.values())
    if compiled:
        print(f"  WARNING: {compiled} kernels compiled inside mission clocks (the warm-up misses them): "
              "T_compute is inflated")


def main() -> int:
    args = _arguments()
    try:
        starts = [int(s) for s in args.starts.split(",")]
    except ValueError:
        print(f"baselines.py: --starts takes start indices like 0,1,2, got {args.starts!r}", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("baselines.py: --workers must be at least 1", file=sys.stderr)
        return 2
    from opal_explore.evaluation.metrics import read_curve

    scenes = args.scenes.split(",") if args.scenes else default_scenes()
    methods = args.methods.split(",")
    root = args.from_dir or args.out or tempfile.mkdtemp(prefix="opal-baselines-")
    by = {(s, m, k): r for s, m, k, r in _results(args, root, scenes, methods, starts)}
    curves = {key: read_curve(_folder(root, *key) / "curve.csv") for key in by
              if (_folder(root, *key) / "curve.csv").is_file()}
    summary = _medians_table(by, curves, scenes, methods, starts, args)
    _stops_table(by, scenes, methods, starts)
    _targets(by, summary, scenes)
    print(f"\nrun folders under {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
