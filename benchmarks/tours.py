"""Tour solvers on the baselines' real tours (issue 17, item 4): which ``tsp.solver`` default.

Flies a few real missions (FUEL and FALCON on office-small and office-medium, the oracle on
office-small) with ``planning.tsp.solve_open_tour`` wrapped so that every cost matrix a
strategy hands to the solver is kept (those too small for the exact DP left out, at most
``--per-mission`` of them evenly spaced), saves them into a folder, then solves each with every
solver and prints, per solver and mission, the median and worst tour cost over LKH's and the
median time per solve. Prints, never asserts.

    python benchmarks/tours.py                       # record into a temp folder, then compare
    python benchmarks/tours.py --record DIR          # ... keep the matrices in DIR
    python benchmarks/tours.py --matrices DIR        # compare on matrices recorded before
    python benchmarks/tours.py --budgets-ms 5,20,50  # the time budgets of ortools and fast-tsp
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

MISSIONS = [("office-small", "fuel"), ("office-small", "falcon"), ("office-medium", "fuel"),
            ("office-medium", "falcon"), ("office-small", "oracle")]


def record(folder: Path, missions: list[tuple[str, str]], per_mission: int) -> None:
    """Fly each mission with the solver wrapped; one ``<scene>__<method>.npz`` per mission."""
    from opal_explore.config import make_config
    from opal_explore.evaluation.run import explore
    from opal_explore.planning import tsp
    from opal_explore.strategies import falcon, fuel

    folder.mkdir(parents=True, exist_ok=True)
    original = tsp.solve_open_tour
    for scene, method in missions:
        kept: list[np.ndarray] = []

        def wrapped(cost, cfg, use_lkh=True, timeout_s=None, _kept=kept):
            c = np.asarray(cost, dtype=np.float64)
            if use_lkh and c.shape[0] - 1 > cfg.exact_max_nodes:
                _kept.append(c.copy())
            return original(cost, cfg, use_lkh=use_lkh, timeout_s=timeout_s)

        for mod in (tsp, fuel, falcon):
            mod.solve_open_tour = wrapped
        try:
            cfg = make_config()
            t0 = time.perf_counter()
            m = explore(scene, method, cfg, start_index=0, seed=0).metrics.to_dict()
            wall = time.perf_counter() - t0
        finally:
            for mod in (tsp, fuel, falcon):
                mod.solve_open_tour = original
        pick = np.unique(np.linspace(0, len(kept) - 1, min(per_mission, len(kept))).round().astype(int)) if kept else []
        arrays = {f"m{k:04d}": kept[i] for k, i in enumerate(pick)}
        np.savez_compressed(folder / f"{scene}__{method}.npz", **arrays)
        info = {"scene": scene, "method": method, "solves": len(kept), "kept": len(arrays),
                "nodes": [int(a.shape[0]) for a in arrays.values()], "wall_s": round(wall, 1),
                "coverage_pct": m["coverage_pct"], "distance_m": m["distance_m"]}
        (folder / f"{scene}__{method}.json").write_text(json.dumps(info) + "\n")
        print(f"recorded {scene} {method}: {len(kept)} solves, kept {len(arrays)} "
              f"({min(info['nodes'], default=0)}-{max(info['nodes'], default=0)} nodes), "
              f"mission {wall:.0f} s, {m['coverage_pct']:.1f} %, {m['distance_m']:.0f} m", flush=True)


def solvers(budgets_ms: list[float]):
    """(label, solve(cost) -> order) for LKH as configured by default and the alternatives."""
    from opal_explore.config import TspConfig
    from opal_explore.planning import tsp

    base = TspConfig()
    out = [("lkh (runs=1)", lambda c: tsp._lkh_tour(c, replace(base, solver="lkh")))]
    out.append(("greedy+or-opt", lambda c: tsp.greedy_tour(c)))
    out.append(("ortools descent", lambda c: tsp._ortools_tour(c, base, 1.0, guided=False)))
    for ms in budgets_ms:
        out.append((f"ortools gls {ms:g} ms", lambda c, ms=ms: tsp._ortools_tour(c, base, ms / 1000.0)))
    for ms in budgets_ms:
        out.append((f"fast-tsp {ms:g} ms", lambda c, ms=ms: tsp._fast_tsp_tour(c, base, ms / 1000.0)))
    return out


def compare(folder: Path, budgets_ms: list[float], repeats: int = 3) -> None:
    """Every solver on every matrix, interleaved; the time of a solve is the best of ``repeats``."""
    from opal_explore.config import TspConfig
    from opal_explore.planning.tsp import _lkh_tour, tour_cost

    files = sorted(folder.glob("*.npz"))
    if not files:
        sys.exit(f"no matrices in {folder}: run with --record first")
    table = []
    everything: dict[str, list[tuple[float, float]]] = {}
    for f in files:
        mats = list(np.load(f).values())
        if not mats:
            continue
        ref = [tour_cost(c, _lkh_tour(c, TspConfig())) for c in mats]
        results: dict[str, tuple[list[float], list[float], list[int]]] = {}
        for c, r in zip(mats, ref, strict=True):
            for label, solve in solvers(budgets_ms):  # interleaved: the machine's load hits all alike
                ratios, times, fails = results.setdefault(label, ([], [], [0]))
                best_t, order = float("inf"), None
                for _ in range(repeats):
                    t0 = time.process_time()  # CPU time: the machine's other jobs do not count
                    try:
                        order = solve(c)
                    except Exception:  # noqa: BLE001 - counted
                        order = None
                        break
                    best_t = min(best_t, time.process_time() - t0)
                if order is None:
                    fails[0] += 1
                    continue
                times.append(best_t)
                ratios.append(tour_cost(c, order) / r if r > 0 else 1.0)
        for label, (ratios, times, fails) in results.items():
            everything.setdefault(label, []).extend(zip(ratios, times, strict=True))
            table.append((f.stem.replace("__", " "), label, len(mats), ratios, times, fails[0]))
    head = f"{'solver':<20} {'n':>3} {'median/LKH':>11} {'mean/LKH':>9} {'max/LKH':>9} {'>0.1% longer':>13} {'median CPU ms':>14}"
    print(f"\n{'mission':<22} {head} fails")
    for mission, label, _n, ratios, times, fails in table:
        print(f"{mission:<22} {_row(label, ratios, times)} {fails}")
    print(f"\n{'all missions':<22} {head}")
    for label, pairs in everything.items():
        print(f"{'':<22} {_row(label, [p[0] for p in pairs], [p[1] for p in pairs])}")


def _row(label: str, ratios: list[float], times: list[float]) -> str:
    if not ratios:
        return f"{label:<20} {0:>3} (no tour)"
    worse = 100.0 * sum(r > 1.001 for r in ratios) / len(ratios)
    return (f"{label:<20} {len(ratios):>3} {statistics.median(ratios):>11.4f} {statistics.fmean(ratios):>9.4f} "
            f"{max(ratios):>9.4f} {worse:>12.1f}% {1000 * statistics.median(times):>14.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", help="fly the missions and keep the matrices in this folder")
    ap.add_argument("--matrices", help="compare on the matrices in this folder (recorded before)")
    ap.add_argument("--per-mission", type=int, default=40, help="matrices kept per mission")
    ap.add_argument("--budgets-ms", default="5,20,50", help="time budgets of ortools gls and fast-tsp")
    ap.add_argument("--repeats", type=int, default=3, help="solves per matrix and solver: the best time counts")
    args = ap.parse_args()
    budgets = [float(v) for v in args.budgets_ms.split(",") if v]
    if args.matrices:
        compare(Path(args.matrices), budgets, args.repeats)
        return
    with tempfile.TemporaryDirectory(prefix="opal-tours-") as tmp:
        folder = Path(args.record or tmp)
        record(folder, MISSIONS, args.per_mission)
        compare(folder, budgets, args.repeats)


if __name__ == "__main__":
    main()
