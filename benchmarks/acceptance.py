"""Acceptance matrix: opal-nfp@10, nearest and the baselines (fuel, falcon, eden) on every scene.

Each must finish with coverage >= 95 % of the observable set and zero collisions. Prints a table
(coverage, distance, times, pans, collisions, wall time) and exits 1 if any run misses.

    python benchmarks/acceptance.py [--workers 2] [--methods opal-nfp@10,nearest] [--scenes ...] [--out DIR]
    python benchmarks/acceptance.py --generated 21,22,23,24   # generated buildings instead

``--generated SEEDS``: one building per seed (``opal scenes generate``), its footprint (12-30 m
a side), storeys (1 or 2) and connector drawn from the seed: scenes nothing here was tuned on.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed

from _common import run_mission, shared_scene
from opal_explore.config import usable_cpus


def _scenes() -> list[str]:
    """The shared FALCON scenes and every built-in scene (``opal scenes list``)."""
    from opal_explore.world.builtin import builtin_names

    return [shared_scene("complex_office"), shared_scene("octa_maze"), shared_scene("simple_room"),
            *builtin_names()]
METHODS = ["opal-nfp@10", "nearest", "fuel", "falcon", "eden"]
COLUMNS = ["scene", "method", "coverage_pct", "distance_m", "time_elapsed_s", "time_exec_s", "time_pan_s",
           "time_compute_s", "compute_per_decision_median_ms", "pans", "recoveries", "replans", "replans_periodic", "redecisions_periodic",
           "collisions", "finished_reason",
           "wall_s"]


def generated_scenes(seeds: list[int], folder: str) -> list[str]:
    """Scene YAMLs of one generated building per seed, written under ``folder``."""
    import numpy as np

    from opal_explore.world.procedural import generate_building, write_scene

    paths = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        size = (float(rng.integers(12, 31)), float(rng.integers(12, 31)))
        storeys = int(rng.integers(1, 3))
        connector = str(rng.choice(["stairwell", "atrium"]))
        spec = generate_building(seed, size_m=size, storeys=storeys, connector=connector)
        paths.append(str(write_scene(spec, f"{folder}/building-s{seed}")))
        print(f"  generated building-s{seed}: {size[0]:g} x {size[1]:g} m, {storeys} storey(s)"
              + (f", {connector}" if storeys == 2 else ""), file=sys.stderr, flush=True)
    return paths


def _job(args):
    scene, method, out = args
    try:
        return run_mission(scene, method, out=out)
    except Exception as exc:  # reported in the table, the matrix goes on
        return {"scene": scene, "method": method, "error": f"{type(exc).__name__}: {exc}"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=usable_cpus(),
                    help="missions at once (default: the CPUs this process may use, %(default)s)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--scenes", default=None, help="comma-separated (default: shared scenes and every built-in)")
    ap.add_argument("--out", default=None, help="write each run folder under this folder")
    ap.add_argument("--generated", default=None, metavar="SEEDS",
                    help="comma-separated seeds: generated buildings instead of --scenes")
    args = ap.parse_args()
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: need at least 1")
    if args.generated and args.scenes:
        ap.error("--generated and --scenes: one or the other")
    scenes = args.scenes.split(",") if args.scenes else None
    if args.generated:
        import tempfile

        try:
            seeds = [int(v) for v in args.generated.split(",")]
        except ValueError:
            ap.error(f"--generated {args.generated!r}: comma-separated integer seeds")
        scenes = generated_scenes(seeds, args.out or tempfile.mkdtemp(prefix="opal-generated-"))
    jobs = []
    for scene in scenes or _scenes():
        for method in args.methods.split(","):
            out = None
            if args.out:
                name = scene.rsplit("/", 1)[-1].removesuffix(".yaml")
                out = f"{args.out}/{name}/{method.replace('@', '_')}"
            jobs.append((scene, method, out))
    rows = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futs = [pool.submit(_job, j) for j in jobs]
        for f in as_completed(futs):
            r = f.result()
            rows.append(r)
            status = r.get("error") or f"{r['coverage_pct']:.1f}% {r['distance_m']:.0f} m {r['wall_s']:.0f} s wall"
            print(f"  done {r.get('scene')} {r.get('method')}: {status}", file=sys.stderr, flush=True)
    rows.sort(key=lambda r: (str(r.get("scene")), str(r.get("method"))))
    print("| " + " | ".join(COLUMNS) + " | pass |")
    print("|" + "---|" * (len(COLUMNS) + 1))
    failed = 0
    for r in rows:
        if "error" in r:
            failed += 1
            print(f"| {r['scene']} | {r['method']} | error: {r['error']} |")
            continue
        ok = r["coverage_pct"] >= 95.0 and r["collisions"] == 0
        failed += not ok
        cells = [f"{r.get(c, '-'):.2f}" if isinstance(r.get(c), float) else str(r.get(c, "-")) for c in COLUMNS]
        print("| " + " | ".join(cells) + f" | {'yes' if ok else 'NO'} |")
    print(f"\n{len(rows) - failed}/{len(rows)} runs reach >= 95 % coverage with zero collisions")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
