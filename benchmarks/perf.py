"""Speed and memory figures of the core, printed as one JSON line.

    frame_ms          median depth render + integrate of one frame over a 360-degree turn at the
                      start of complex_office (160x120 rays, 5 m, 0.1 m voxels, one core), as
                      the mission senses: render_into_map, one fused sweep (the separate
                      render_depth + integrate calls are printed beside it)
    frame_over_embree that median over Embree's (embreex) casting the same rays at the scene's
                      source mesh, interleaved frame by frame: machines differ, the ratio less
    compute_s_per_m   T_compute / distance of opal-nfp@10 on complex_office
    realtime_factor   T_elapsed / wall_s of that run
    peak_rss_mb       peak resident memory of a whole opal-nfp@10 mission on a generated
                      40 x 40 x 4 m building at 0.1 m, in a fresh process whose kernels and
                      observable set are cached (a first process fills the caches), from the
                      scene loaded (Linux; elsewhere the process's whole peak);
                      peak_process_mb the whole process, the loading included

Targets: frame_ms <= 2, frame_over_embree <= 0.5 (must not grow), compute_s_per_m <= 0.03, realtime_factor >= 20, peak_rss_mb <= 1000 (issue 19).
Numba kernels are compiled (or loaded from cache) before anything is timed.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from _common import REPO, run_mission, shared_scene  # noqa: E402


def embree_scene(yaml_path: str):
    """Embree (embreex) holding the scene's source mesh in the world frame, or None if the
    benchmark extra is not installed (``pip install 'opal-explore[bench]'``)."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        print("  embreex not installed: no Embree reference (pip install 'opal-explore[bench]')",
              file=sys.stderr)
        return None
    from pathlib import Path

    from opal_explore.world.loaders import read_geometry, read_scene_yaml

    desc = read_scene_yaml(yaml_path)
    geom = read_geometry(Path(yaml_path).parent / desc.source, desc.world_from_source)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, geom.triangles.astype(np.float32))
    return scene


def frame_ms() -> dict[str, float]:
    """Median ms of one frame (render + integrate) over 360-degree turns at complex_office's
    start, 50 frames a turn: as the mission senses (``render_into_map``, one fused sweep) and
    as the two separate calls (``render_depth`` then ``OccupancyMap.integrate``), alternating
    turns; each fused frame followed by Embree casting the same 160x120 rays from the same
    pose at the scene's source mesh (first hit, distances), so that ``over_embree`` (median
    over median) compares two ways of doing the same work in the same seconds of the machine."""
    from opal_explore.camera import CameraModel
    from opal_explore.config import Config
    from opal_explore.geometry import Pose
    from opal_explore.mapping.occupancy import OccupancyMap
    from opal_explore.sensing.raycast import render_depth
    from opal_explore.sim.sensor import render_into_map
    from opal_explore.world import load_scene

    cfg = Config()
    path = shared_scene("complex_office")
    scene = load_scene(path)
    embree = embree_scene(path)
    cam = CameraModel(cfg.camera)
    start = scene.starts[0]
    body = cam.unit_dirs
    origins = np.broadcast_to(np.asarray(start, dtype=np.float32), body.shape).copy()
    times: dict[str, list[float]] = {"fused": [], "separate": [], "embree": []}
    for rep in range(10):  # the first two turns load the kernels
        fused = rep % 2 == 0
        omap = OccupancyMap(scene.grid, cfg.map)
        for k in range(50):  # a 360-degree pan at 90 deg/s and 10 Hz: 50 frames
            yaw = 2 * np.pi * k / 50
            pose = Pose(float(start[0]), float(start[1]), float(start[2]), yaw)
            t0 = time.perf_counter()
            if fused:
                render_into_map(scene, cam, pose, omap)
            else:
                omap.integrate(cam, pose, render_depth(scene, cam, pose))
            t1 = time.perf_counter()
            if rep >= 2:
                times["fused" if fused else "separate"].append(t1 - t0)
            if fused and embree is not None:
                c, s = math.cos(yaw), math.sin(yaw)
                d = np.column_stack([c * body[:, 0] - s * body[:, 1], s * body[:, 0] + c * body[:, 1],
                                     body[:, 2]]).astype(np.float32)
                t2 = time.perf_counter()
                embree.run(origins, d, output=1)
                if rep >= 2:
                    times["embree"].append(time.perf_counter() - t2)
    med = {k: 1000.0 * float(np.median(v)) if v else float("nan") for k, v in times.items()}
    med["over_embree"] = med["fused"] / med["embree"] if times["embree"] else float("nan")
    return med


PEAK_CHILD = """\
import json, resource, sys
sys.path.insert(0, sys.argv[1])
from opal_explore import warmup
from opal_explore.config import make_config
from opal_explore.evaluation.run import explore_metrics
from opal_explore.world.starts import resolve_start
from opal_explore.world import load_scene
from opal_explore.observable import compute_observable
from opal_explore.world.procedural import generate_building, write_scene

def peak_mb():  # the high-water mark of this process's resident memory (Linux), else None
    try:
        with open("/proc/self/status") as f:
            return next(int(l.split()[1]) for l in f if l.startswith("VmHWM")) / 1024.0
    except (OSError, StopIteration):
        return None

def main():
    cfg = make_config()
    spec = generate_building(seed=7, size_m=(40.0, 40.0), storeys=1, storey_height_m=4.0)
    scene = load_scene(write_scene(spec, sys.argv[2]), resolution_m=cfg.map.resolution_m)
    warm_up_s = warmup.warm_up(parts=warmup.MISSION_PARTS)  # kernels compiled or loaded
    obs = compute_observable(scene, cfg, resolve_start(scene, cfg.vehicle.body_radius_m, 0)[0])  # computed or loaded
    setup_mb = peak_mb() or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if sys.argv[3] == "prepare":  # the caches filled: the measured process only loads them
        print(json.dumps({"setup_mb": setup_mb, "warm_up_s": warm_up_s}))
        return
    try:  # reset the high-water mark: what follows is the mission alone
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        reset = True
    except OSError:
        reset = False
    m = explore_metrics(scene, "opal-nfp@10", cfg, start_index=0, seed=0)
    out = {k: m[k] for k in ("coverage_pct", "distance_m", "time_elapsed_s", "wall_s")}
    mission_mb = peak_mb() if reset else None
    whole_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # reset too
    out.update(setup_mb=setup_mb, mission_mb=mission_mb, warm_up_s=warm_up_s,
               observable_from_cache=bool(obs.from_cache),
               process_mb=max(setup_mb, mission_mb or 0.0, whole_mb))
    print(json.dumps(out))

if __name__ == "__main__":
    main()
"""


def peak_rss_mb() -> dict[str, float | None]:
    """Peak resident memory of a whole opal-nfp@10 mission on a generated 40 x 40 x 4 m
    building, in a fresh process whose kernels and observable set are cached (a first process
    fills the caches, computing what is not there): ``mission_mb`` the mission alone (reset
    after the scene, the kernels and the observable set are loaded), ``setup_mb`` the peak of
    that loading, ``process_mb`` the larger; ``prepare_mb`` the first process's peak.

    What made the old figure vary (602 against 890 MB on 2026-12-20) is the observable set,
    the coverage denominator: a process that computes it (the first run on a machine) peaks at
    ~930 MB doing so and keeps ~150 MB more resident while it flies (~800 MB against ~650 MB
    when the set is loaded from the user cache). Compiling the kernels (a cold cache: ~330 MB
    in each of the two compiling processes) stays below both."""
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for mode in ("prepare", "measure"):
            out = subprocess.run([sys.executable, "-c", PEAK_CHILD, str(REPO / "benchmarks"), tmp,
                                  mode], check=True, capture_output=True, text=True)
            runs[mode] = json.loads(out.stdout.strip().splitlines()[-1])
    res = runs["measure"]
    res["prepare_mb"] = runs["prepare"]["setup_mb"]
    cached = "" if res["observable_from_cache"] else " (observable set NOT cached: computed again)"
    print(f"  40x40x4 m building opal-nfp@10: {res['coverage_pct']:.1f}% {res['distance_m']:.1f} m, "
          f"wall {res['wall_s']:.1f} s; peak memory: mission {res['mission_mb'] or float('nan'):.0f} MB, "
          f"loading {res['setup_mb']:.0f} MB{cached}; the cache-filling process "
          f"{res['prepare_mb']:.0f} MB", file=sys.stderr)
    return res


def main() -> int:
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    f = frame_ms()
    f_ms = f["fused"]
    print(f"  frame: {f_ms:.3f} ms fused (the mission's sensor), {f['separate']:.3f} ms as "
          f"render_depth + integrate, ratio {f_ms / f['separate']:.2f}; Embree casting the same "
          f"rays {f['embree']:.3f} ms: fused over Embree {f['over_embree']:.2f}", file=sys.stderr)
    # a short mission first, so that no kernel compiles (stale cache) inside the timed one
    run_mission("office-small", "opal-nfp@10", sets=["sim.max_distance_m=5"])
    m = run_mission(shared_scene("complex_office"), "opal-nfp@10")
    print(f"  complex_office opal-nfp@10: {m['coverage_pct']:.1f}% {m['distance_m']:.1f} m, "
          f"compute {m['time_compute_s']:.2f} s, elapsed {m['time_elapsed_s']:.1f} s, wall {m['wall_s']:.1f} s",
          file=sys.stderr)
    peak = peak_rss_mb()
    rss = peak["mission_mb"] if peak["mission_mb"] is not None else peak["process_mb"]
    out = {
        "frame_ms": round(f_ms, 3),
        "frame_over_embree": round(f["over_embree"], 3),
        "compute_s_per_m": round(m["time_compute_s"] / max(m["distance_m"], 1e-9), 4),
        "realtime_factor": round(m["time_elapsed_s"] / max(m["wall_s"], 1e-9), 2),
        "peak_rss_mb": round(rss, 1),
        "peak_process_mb": round(peak["process_mb"], 1),
        "complex_office_coverage_pct": m["coverage_pct"],
        "complex_office_distance_m": m["distance_m"],
        "targets": {"frame_ms": 2.0, "frame_over_embree": 0.5, "compute_s_per_m": 0.03, "realtime_factor": 20.0, "peak_rss_mb": 1000.0},
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
