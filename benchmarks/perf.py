"""Speed and memory figures of the core, printed as one JSON line.

    frame_ms          median depth render + integrate of one frame over a 360-degree turn at the
                      start of complex_office (160x120 rays, 5 m, 0.1 m voxels, one core), as
                      the mission senses: render_into_map, one fused sweep (the separate
                      render_depth + integrate calls are printed beside it)
    compute_s_per_m   T_compute / distance of opal-nfp@10 on complex_office
    realtime_factor   T_elapsed / wall_s of that run
    peak_rss_mb       peak resident memory of a whole opal-nfp@10 mission on a generated
                      40 x 40 x 4 m building at 0.1 m (in a fresh process)

Targets: frame_ms <= 2, compute_s_per_m <= 0.03, realtime_factor >= 20, peak_rss_mb <= 1500.
Numba kernels are compiled (or loaded from cache) before anything is timed.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from _common import REPO, run_mission, shared_scene  # noqa: E402


def frame_ms() -> tuple[float, float]:
    """Median ms of one frame (render + integrate) over a 360-degree turn at complex_office's
    start, 50 frames: as the mission senses (``render_into_map``, one fused sweep) and as the
    two separate calls (``render_depth`` then ``OccupancyMap.integrate``), alternating turns."""
    import numpy as np

    from opal_explore.config import Config
    from opal_explore.geometry import Pose
    from opal_explore.mapping.occupancy import OccupancyMap
    from opal_explore.sensing.camera import CameraModel
    from opal_explore.sensing.raycast import render_depth
    from opal_explore.sim.sensor import render_into_map
    from opal_explore.world import load_scene

    cfg = Config()
    scene = load_scene(shared_scene("complex_office"))
    cam = CameraModel(cfg.camera)
    start = scene.starts[0]
    times: dict[bool, list[float]] = {True: [], False: []}
    for rep in range(8):  # the first two turns compile/load the kernels
        fused = rep % 2 == 0
        omap = OccupancyMap(scene.grid, cfg.map)
        for k in range(50):  # a 360-degree pan at 90 deg/s and 10 Hz: 50 frames
            pose = Pose(float(start[0]), float(start[1]), float(start[2]), 2 * np.pi * k / 50)
            t0 = time.perf_counter()
            if fused:
                render_into_map(scene, cam, pose, omap)
            else:
                omap.integrate(cam, pose, render_depth(scene, cam, pose))
            if rep >= 2:
                times[fused].append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times[True])), 1000.0 * float(np.median(times[False]))


def peak_rss_mb() -> float:
    """A whole mission on a generated 40 x 40 x 4 m building, in a child process."""
    with tempfile.TemporaryDirectory() as tmp:
        code = (
            "import sys, json; sys.path.insert(0, sys.argv[1])\n"
            "from opal_explore.world.procedural import generate_building, write_scene\n"
            "from _common import run_mission\n"
            "spec = generate_building(seed=7, size_m=(40.0, 40.0), storeys=1, storey_height_m=4.0)\n"
            "path = write_scene(spec, sys.argv[2])\n"
            "m = run_mission(str(path), 'opal-nfp@10')\n"
            "print(json.dumps({k: m[k] for k in ('coverage_pct', 'distance_m', 'time_elapsed_s', 'wall_s')}))\n"
        )
        out = subprocess.run([sys.executable, "-c", code, str(REPO / "benchmarks"), tmp], check=True,
                             capture_output=True, text=True)
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB on Linux
        print(f"  40x40x4 m building opal-nfp@10: {out.stdout.strip()}", file=sys.stderr)
        return rss / 1024.0


def main() -> int:
    f_ms, f_sep_ms = frame_ms()
    print(f"  frame: {f_ms:.3f} ms fused (the mission's sensor), {f_sep_ms:.3f} ms as "
          f"render_depth + integrate, ratio {f_ms / f_sep_ms:.2f}", file=sys.stderr)
    # a short mission first, so that no kernel compiles (stale cache) inside the timed one
    run_mission("office-small", "opal-nfp@10", sets=["sim.max_distance_m=5"])
    m = run_mission(shared_scene("complex_office"), "opal-nfp@10")
    print(f"  complex_office opal-nfp@10: {m['coverage_pct']:.1f}% {m['distance_m']:.1f} m, "
          f"compute {m['time_compute_s']:.2f} s, elapsed {m['time_elapsed_s']:.1f} s, wall {m['wall_s']:.1f} s",
          file=sys.stderr)
    rss = peak_rss_mb()
    out = {
        "frame_ms": round(f_ms, 3),
        "compute_s_per_m": round(m["time_compute_s"] / max(m["distance_m"], 1e-9), 4),
        "realtime_factor": round(m["time_elapsed_s"] / max(m["wall_s"], 1e-9), 2),
        "peak_rss_mb": round(rss, 1),
        "complex_office_coverage_pct": m["coverage_pct"],
        "complex_office_distance_m": m["distance_m"],
        "targets": {"frame_ms": 2.0, "compute_s_per_m": 0.03, "realtime_factor": 20.0, "peak_rss_mb": 1500.0},
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
