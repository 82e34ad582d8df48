"""First run on a fresh machine against a warm one, printed as one JSON line.

Runs the demo's mission (``opal explore --scene office-small --method opal-nfp@10 --start 0
--seed 0``) in fresh processes, each timed from the outside (wall time of the whole command):

    first_run_wall_s          with an empty kernel cache folder: the command compiles every
                              kernel before the mission (its ``compile_s``), as a user who
                              never ran ``make`` would
    warm_run_wall_s           the same command again, the kernels cached
    first_over_warm           their ratio
    t_compute_cold_over_warm  the first run's ``time_compute_s`` over the warm run's: the
                              mission's compute never includes compilation
    warmup_s                  ``opal warmup`` into another empty cache folder (what ``make``
                              runs at install time)
    demo_after_warmup_wall_s  the demo right after it (what ``make demo`` then runs), and its
                              ratio to the warm run, ``after_warmup_over_warm``

Every figure is the median of ``--repeats`` cold/warm pairs (each pair its own empty cache).

Targets: first_over_warm <= 3 (the issue's), after_warmup_over_warm <= 3, t_compute ratio
within 5 % (or 0.2 s). The machine's other load shows in every figure: run it on a quiet one.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO = ["explore", "--scene", "office-small", "--method", "opal-nfp@10", "--start", "0",
        "--seed", "0", "--quiet"]


def opal(args: list[str], cache: Path, out: Path | None = None) -> tuple[float, dict]:
    """Wall seconds of ``opal ARGS`` in a fresh process with kernel cache root ``cache``; the
    run's metrics when it wrote a run folder ``out``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "opal_explore.cli", *args] + (["--out", str(out)] if out else [])
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    metrics = json.loads((out / "metrics.json").read_text()) if out else {}
    return wall, metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3,
                    help="cold/warm pairs, each with its own empty cache (default: %(default)s); "
                         "the figures are medians")
    args = ap.parse_args()
    firsts, warms, ratios, tc_cold, tc_warm, compiles, same = [], [], [], [], [], [], True
    with tempfile.TemporaryDirectory(prefix="opal-coldstart-") as tmp:
        t = Path(tmp)
        for rep in range(args.repeats):
            cache = t / f"cache-{rep}"
            first_wall, cold = opal(DEMO, cache, t / f"cold-{rep}")
            warm_wall, warm = opal(DEMO, cache, t / f"warm-{rep}")
            print(f"  pair {rep + 1}: empty cache {first_wall:.1f} s (compile_s {cold['compile_s']:.1f}, "
                  f"T_compute {cold['time_compute_s']:.2f} s), warm {warm_wall:.1f} s "
                  f"(T_compute {warm['time_compute_s']:.2f} s): {first_wall / warm_wall:.2f}x",
                  file=sys.stderr)
            firsts.append(first_wall)
            warms.append(warm_wall)
            ratios.append(first_wall / warm_wall)
            tc_cold.append(cold["time_compute_s"])
            tc_warm.append(warm["time_compute_s"])
            compiles.append(cold["compile_s"])
            same = same and (cold["distance_m"], cold["coverage_pct"]) == (warm["distance_m"],
                                                                         warm["coverage_pct"])
        warmup_wall, _ = opal(["warmup"], t / "cache-warmup")
        after_wall, after = opal(DEMO, t / "cache-warmup", t / "after")
        print(f"  opal warmup: {warmup_wall:.1f} s, then the demo {after_wall:.1f} s",
              file=sys.stderr)
        same = same and after["distance_m"] == warm["distance_m"]
    warm_med = statistics.median(warms)
    out = {
        "compile_s": round(statistics.median(compiles), 2),
        "first_run_wall_s": round(statistics.median(firsts), 2),
        "warm_run_wall_s": round(warm_med, 2),
        "first_over_warm": round(statistics.median(ratios), 2),
        "t_compute_cold_over_warm": round(statistics.median(tc_cold) / statistics.median(tc_warm), 3),
        "t_compute_cold_s": round(statistics.median(tc_cold), 4),
        "t_compute_warm_s": round(statistics.median(tc_warm), 4),
        "warmup_s": round(warmup_wall, 2),
        "demo_after_warmup_wall_s": round(after_wall, 2),
        "after_warmup_over_warm": round(after_wall / warm_med, 2),
        "repeats": args.repeats,
        "same_flight": same,
        "targets": {"first_over_warm": 3.0, "after_warmup_over_warm": 3.0,
                    "t_compute_cold_over_warm": 1.05},
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
