"""The observable set's and the oracle's speed, and the oracle distance against opal-nfp@10's.

    observable_first_s   observable set of a generated 40 x 40 x 4 m building (seed 7, as
                         perf.py), first use: nothing cached (target <= 60 s)
    observable_cached_s  the same set loaded from the cache in a fresh scene object (target < 1 s)
    oracle_plan_s        the oracle's planning on that building: set cover, path lengths, LKH
                         tour (target <= 120 s)
    per scene            oracle and opal-nfp@10 distance and coverage from start 0, seed 0, and
                         ``distance / oracle distance`` of opal-nfp@10

Usage: ``python benchmarks/oracle.py [--quick | --scenes]`` (``--quick``: the building only;
``--scenes``: the per-scene rows only). The cache
folder is a fresh temporary one, so "first use" really is first.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from _common import run_mission, shared_scene

SCENES = ["complex_office", "octa_maze", "office-small", "office-medium", "two-storey",
          "two-storey-stairwell", "leaky-tunnel"]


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


def scene_row(name: str) -> dict:
    spec = shared_scene(name) if name in ("complex_office", "octa_maze", "simple_room") else name
    o = run_mission(spec, "oracle")
    n = run_mission(spec, "opal-nfp@10")
    return {"scene": name, "oracle_m": o["distance_m"], "oracle_cov": o["coverage_pct"],
            "oracle_plan_s": o["strategy"]["plan_s"], "viewpoints": o["strategy"]["viewpoints"],
            "nfp10_m": n["distance_m"], "nfp10_cov": n["coverage_pct"],
            "nfp10_over_oracle": round(n["distance_m"] / o["distance_m"], 3)}


def main() -> None:
    os.environ["OPAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="opal_oracle_cache_")
    b = {} if "--scenes" in sys.argv else building()
    print(f"40x40x4 m building: {json.dumps(b)}", file=sys.stderr)
    rows = [] if "--quick" in sys.argv else [scene_row(s) for s in SCENES]
    for r in rows:
        print(f"  {json.dumps(r)}", file=sys.stderr)
    print(json.dumps({"observable_first_s": b.get("observable_first_s"),
                      "observable_cached_s": b.get("observable_cached_s"),
                      "oracle_plan_s": b.get("oracle_plan_s"), "scenes": rows}))


if __name__ == "__main__":
    main()
