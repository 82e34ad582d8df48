"""The observable set's and the oracle's speed, and the oracle distance against opal-nfp@10's.

    observable_first_s   observable set of a generated 40 x 40 x 4 m building (seed 7, as
                         perf.py), first use: nothing cached (target <= 60 s)
    observable_cached_s  the same set loaded from the cache in a fresh scene object (target < 1 s)
    oracle_plan_s        the oracle's planning on that building: set cover, path lengths, LKH
                         tour (target <= 120 s)
    per scene            oracle, opal-nfp@10 and nearest distance and coverage from start 0,
                         seed 0, ``distance / oracle distance`` of opal-nfp@10 and of nearest,
                         and whether the oracle's distance is not longer than either (issue 8
                         asks so on the built-in scenes), as a table

Usage: ``python benchmarks/oracle.py [--quick | --scenes] [--workers N]`` (``--quick``: the
building only; ``--scenes``: the per-scene rows only; ``--workers``: missions in parallel, 1 by
default). The cache folder is a fresh temporary one, so "first use" really is first.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from _common import run_mission, shared_scene

SHARED = ["complex_office", "octa_maze"]
METHODS = ["oracle", "opal-nfp@10", "nearest"]


def scene_names() -> list[str]:
    """The shared scenes above, then every built-in scene."""
    from opal_explore.world.builtin import builtin_names

    return SHARED + list(builtin_names())


def building() -> dict:
    from opal_explore.config import Config
    from opal_explore.strategies.oracle import GroundTruthOracle
    from opal_explore.world import load_scene
    from opal_explore.world.observable import compute_observable
    from opal_explore.world.procedural import generate_building, write_scene

    cfg = Config()
    folder = tempfile.mkdtemp(prefix="opal_oracle_bench_")
    spec = generate_building(seed=7, size_m=(40.0, 40.0), storeys=1, storey_height_m=4.0)
    path = write_scene(spec, folder)
    t0 = time.perf_counter()
    scene = load_scene(path)
    load_s = time.perf_counter() - t0
    start = scene.starts[0]
    t0 = time.perf_counter()
    obs = compute_observable(scene, cfg, start)
    first_s = time.perf_counter() - t0
    assert not obs.from_cache
    again = load_scene(path)
    t0 = time.perf_counter()
    cached = compute_observable(again, cfg, start)
    cached_s = time.perf_counter() - t0
    assert cached.from_cache and cached.count == obs.count
    oracle = GroundTruthOracle()
    oracle.read_ground_truth(scene, cfg, start)
    return {"load_s": round(load_s, 2), "observable_voxels": obs.count, "poses": len(obs.positions),
            "observable_first_s": round(first_s, 2), "observable_cached_s": round(cached_s, 3),
            "oracle_plan_s": oracle.info["plan_s"], "oracle": oracle.info}


def _mission(job: tuple[str, str]) -> tuple[str, str, dict]:
    name, method = job
    spec = shared_scene(name) if name in ("complex_office", "octa_maze", "simple_room") else name
    return name, method, run_mission(spec, method)


def scene_row(name: str, by: dict) -> dict:
    o, n, g = by[(name, "oracle")], by[(name, "opal-nfp@10")], by[(name, "nearest")]
    return {"scene": name, "oracle_m": o["distance_m"], "oracle_cov": o["coverage_pct"],
            "oracle_plan_s": o["strategy"]["plan_s"], "viewpoints": o["strategy"]["viewpoints"],
            "nfp10_m": n["distance_m"], "nfp10_cov": n["coverage_pct"],
            "nearest_m": g["distance_m"], "nearest_cov": g["coverage_pct"],
            "nfp10_over_oracle": round(n["distance_m"] / o["distance_m"], 3),
            "nearest_over_oracle": round(g["distance_m"] / o["distance_m"], 3),
            "oracle_not_longer": bool(o["distance_m"] <= min(n["distance_m"], g["distance_m"]))}


def table(rows: list[dict]) -> str:
    head = ("| scene | oracle m | oracle cov % | viewpoints | opal-nfp@10 m | nearest m | nfp10 / oracle | "
            "nearest / oracle | oracle not longer |\n" + "|---" * 9 + "|")
    lines = [f"| {r['scene']} | {r['oracle_m']:.1f} | {r['oracle_cov']:.2f} | {r['viewpoints']} | "
             f"{r['nfp10_m']:.1f} | {r['nearest_m']:.1f} | {r['nfp10_over_oracle']:.3f} | "
             f"{r['nearest_over_oracle']:.3f} | {'yes' if r['oracle_not_longer'] else 'NO'} |" for r in rows]
    return "\n".join([head, *lines])


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    only = ap.add_mutually_exclusive_group()
    only.add_argument("--quick", action="store_true", help="the building's figures only")
    only.add_argument("--scenes", action="store_true", help="the per-scene rows only")
    ap.add_argument("--workers", type=int, default=1, help="missions in parallel (default 1)")
    args = ap.parse_args()
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: need at least 1")
    os.environ["OPAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="opal_oracle_cache_")
    workers = args.workers
    b = {} if args.scenes else building()
    print(f"40x40x4 m building: {json.dumps(b)}", file=sys.stderr)
    rows = []
    if not args.quick:
        jobs = [(s, m) for s in scene_names() for m in METHODS]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            by = {(s, m): r for s, m, r in pool.map(_mission, jobs)}
        rows = [scene_row(s, by) for s in scene_names()]
        print(table(rows), file=sys.stderr)
    print(json.dumps({"observable_first_s": b.get("observable_first_s"),
                      "observable_cached_s": b.get("observable_cached_s"),
                      "oracle_plan_s": b.get("oracle_plan_s"), "scenes": rows}))


if __name__ == "__main__":
    main()
