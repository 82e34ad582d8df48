"""Sweep throughput and harness overhead (issue 3, "Speed"): prints, never asserts.

    python benchmarks/sweep.py                 # office-small, 2 methods x 8 runs, full missions
    python benchmarks/sweep.py --runs 2 --max-distance-m 20

Runs the same small sweep at 1 and at 2 workers (fresh result folders), prints runs per hour
for each and their ratio (target >= 1.8 on a 2-core machine), then writes the report of the
2-worker sweep and prints what the harness itself cost: scheduling and result store in the
parent, per-task work in the workers outside the mission, the report; worker start-up
(interpreter and imports, once per worker) is shown on its own.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from opal_explore.evaluation.report import write_report
from opal_explore.evaluation.sweep import SweepRequest, SweepSummary, run_sweep


def _burn(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t


def machine_parallelism() -> float:
    """How many cores' worth a CPU-bound loop gets in 2 processes against 1, right now (2.0 on an
    idle 2-core machine): the ceiling of any 2-worker speed-up while other programs run."""
    import multiprocessing as mp

    n = 8_000_000
    one = _burn(n)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1000, 1000])  # start-up outside the timing
        t = time.perf_counter()
        pool.map(_burn, [n, n])
        two = time.perf_counter() - t
    return 2.0 * one / two


def sweep(out: Path, workers: int, args: argparse.Namespace) -> SweepSummary:
    sets = (f"sim.max_distance_m={args.max_distance_m}",) if args.max_distance_m else ()
    req = SweepRequest(out=out, scenes=(args.scene,), methods=tuple(args.methods.split(",")), runs=args.runs,
                       workers=workers, sets=sets, progress=False)
    s = run_sweep(req, log=lambda line: None)
    if s.failed:
        print(f"  warning: {s.failed} runs failed (see {out / 'results.csv'})")
    return s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="office-small")
    p.add_argument("--methods", default="opal-nfp@10,opal-nf@global")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--max-distance-m", type=float, default=None, help="cut missions short (default: full)")
    args = p.parse_args()
    n = args.runs * len(args.methods.split(","))
    print(f"sweep: {args.scene}, {args.methods}, {args.runs} runs each = {n} runs; "
          f"{os.cpu_count()} cores; load average before: {os.getloadavg()[0]:.2f}; "
          f"2-process parallelism of the machine now: {machine_parallelism():.2f}x")
    with tempfile.TemporaryDirectory(prefix="opal-bench-") as tmp:
        # Warm-up: the scene's voxel cache and numba's compile cache, so that both timed sweeps
        # start equally warm.
        warm = SweepRequest(out=Path(tmp) / "warm", scenes=(args.scene,), methods=(args.methods.split(",")[0],),
                            runs=1, workers=1, sets=("sim.max_distance_m=2",), progress=False)
        run_sweep(warm, log=lambda line: None)
        results = {}
        for workers in (1, 2):
            s = sweep(Path(tmp) / f"w{workers}", workers, args)
            results[workers] = s
            print(f"  {workers} worker{'s' if workers > 1 else ' '}: {s.wall_s:7.1f} s wall, "
                  f"{s.done} runs -> {3600.0 * s.done / s.wall_s:6.1f} runs/hour "
                  f"(missions {s.runner_s:.1f} s summed)")
        ratio = results[1].wall_s / results[2].wall_s
        print(f"  speed-up 2 vs 1 workers: {ratio:.2f}x (target >= 1.8; machine parallelism after the "
              f"sweeps: {machine_parallelism():.2f}x)")
        slower = (results[2].runner_s / results[2].done) / (results[1].runner_s / results[1].done)
        print(f"  each mission took {slower:.2f}x as long at 2 workers (cores shared with other processes: "
              f"load average now {os.getloadavg()[0]:.2f}); speed-up per mission-second: {ratio * slower:.2f}x")

        s = results[2]
        t0 = time.perf_counter()
        rep = write_report(s.out)
        report_s = time.perf_counter() - t0
        scheduling_s = max(0.0, s.parent_cpu_s - s.setup_s - s.store_s)
        harness = s.setup_s + s.store_s + scheduling_s + s.worker_overhead_s + report_s
        print(f"harness of the 2-worker sweep ({s.wall_s:.1f} s wall):")
        print(f"  setup (scenes, starts, store checks)   {s.setup_s:7.3f} s")
        print(f"  result store (record + results.csv)    {s.store_s:7.3f} s")
        print(f"  scheduling (parent CPU otherwise)      {scheduling_s:7.3f} s")
        print(f"  workers outside the missions           {s.worker_overhead_s:7.3f} s")
        print(f"  report ({len(rep.files)} files)                    {report_s:7.3f} s")
        print(f"  harness total {harness:.2f} s = {100.0 * harness / s.wall_s:.2f}% of the sweep's wall time "
              "(target < 2%)")
        per_run = (s.store_s + scheduling_s + s.worker_overhead_s) / max(1, s.done)
        print(f"  of which per run {1000.0 * per_run:.1f} ms ({100.0 * per_run / (s.runner_s / max(1, s.done)):.2f}% "
              f"of a mission); fixed (setup + report) {s.setup_s + report_s:.2f} s")
        print(f"  worker start-up (interpreter + imports, {2} workers, in parallel): {s.worker_startup_s:.2f} s "
              f"summed = {100.0 * s.worker_startup_s / 2 / s.wall_s:.2f}% of the wall time")
        idle = 1.0 - s.runner_s / (2 * s.wall_s)
        print(f"  share of worker time not in a mission (start-up, tail of the last runs, harness): "
              f"{100.0 * idle:.1f}%")


if __name__ == "__main__":
    main()
