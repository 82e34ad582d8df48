"""Median time of one depth frame (render + map integration) over a 360° turn in place, as two
calls (render_depth, OccupancyMap.integrate) and fused (render_into_map, the mission's sensor).

The project target: 160x120 rays, 5 m range, 0.1 m voxels, one core, median <= 2 ms, at the
start of complex_office (fetched into the user cache: opal scenes fetch complex_office; a synthetic 30x30x2 m office if the scene
loader is not available). Run: ``.venv/bin/python benchmarks/frame_speed.py [--turns 3]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from opal_explore.camera import CameraModel
from opal_explore.config import Config
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping import OccupancyMap
from opal_explore.sensing import render_depth
from opal_explore.sim.sensor import render_into_map
from opal_explore.world.scene import Scene

SCENE = "complex_office"  # a fetched benchmark scene (load_scene resolves the name)


def synthetic_office(resolution_m: float) -> Scene:
    """30x30x2 m floor of 5 m rooms with 1 m doorways, desks, floor and ceiling."""
    grid = GridSpec.from_bounds([-15.0, -15.0, 0.0], [15.0, 15.0, 2.0], resolution_m)
    occ = np.zeros(grid.shape, dtype=bool)
    n = grid.shape
    cell = int(round(5.0 / resolution_m))
    door = int(round(1.0 / resolution_m))
    occ[:, :, 0] = occ[:, :, -1] = True
    for w in range(0, n[0] + 1, cell):
        w = min(w, n[0] - 1)
        occ[w, :, :] = True
        occ[:, w, :] = True
    for a in range(0, n[0], cell):
        for b in range(0, n[1], cell):
            occ[a + cell // 2: a + cell // 2 + door, b, 1:int(1.8 / resolution_m)] = False
            occ[a, b + cell // 3: b + cell // 3 + door, 1:int(1.8 / resolution_m)] = False
            occ[a + 10: a + 22, b + 8: b + 15, 7:8] = True  # desk top
    return Scene("synthetic_office", grid, occ, starts=np.array([[2.5, 2.5, 1.0]]))


def load(resolution_m: float) -> Scene:
    try:
        from opal_explore.world import load_scene  # the world package may not be ready yet
        return load_scene(str(SCENE), resolution_m=resolution_m)
    except (ImportError, AttributeError, OSError, ValueError) as exc:  # ValueError: not fetched
        print(f"complex_office not loadable ({exc.__class__.__name__}: {exc}); synthetic office")
        return synthetic_office(resolution_m)


def pick_start(scene: Scene, clearance_m: float) -> np.ndarray:
    """The scene's first start if it has the planning clearance, else a sampled one."""
    from opal_explore.errors import OpalInputError
    from opal_explore.world.starts import sample_starts, validate_start
    try:
        return validate_start(scene, scene.starts[0], clearance_m)
    except (OpalInputError, IndexError) as exc:
        start = sample_starts(scene, 1, seed=0, clearance_m=clearance_m)[0]
        print(f"listed start unusable ({exc}); sampled start {np.round(start, 2).tolist()}")
        return start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--turns", type=int, default=3)
    args = ap.parse_args()
    cfg = Config()
    scene = load(cfg.map.resolution_m)
    cam = CameraModel(cfg.camera)
    start = pick_start(scene, cfg.map.clearance_m)
    step = math.radians(cfg.vehicle.yaw_rate_max_dps) / cfg.camera.rate_hz
    yaws = np.arange(0.0, 2.0 * math.pi, step)
    # compile first
    warm = OccupancyMap(scene.grid, cfg.map)
    warm.integrate(cam, Pose.from_xyz(start), render_depth(scene, cam, Pose.from_xyz(start)))
    render_into_map(scene, cam, Pose.from_xyz(start), OccupancyMap(scene.grid, cfg.map))
    times = {1: ([], [], []), 2: ([], [], [])}  # turn -> (render, integrate, fused) s per frame
    for _ in range(args.turns):
        omap = OccupancyMap(scene.grid, cfg.map)
        fused = OccupancyMap(scene.grid, cfg.map)
        for m in (omap, fused):
            m.mark_free_sphere(start, cfg.map.start_free_radius_m)
        for turn in (1, 2):
            for yaw in yaws:
                pose = Pose.from_xyz(start, float(yaw))
                t0 = time.perf_counter()
                depth = render_depth(scene, cam, pose)
                t1 = time.perf_counter()
                omap.integrate(cam, pose, depth)
                t2 = time.perf_counter()
                render_into_map(scene, cam, pose, fused)
                t3 = time.perf_counter()
                times[turn][0].append(t1 - t0)
                times[turn][1].append(t2 - t1)
                times[turn][2].append(t3 - t2)
    print(f"scene {scene.name} grid {scene.grid.shape}, start {np.round(start, 2).tolist()}, "
          f"{cam.width_px}x{cam.height_px} rays, {cam.max_range_m} m, {len(yaws)} frames a turn, "
          f"{args.turns} runs")
    for turn, label in ((1, "first turn (fresh map)"), (2, "second turn (space seen before)")):
        r = np.asarray(times[turn][0]) * 1e3
        i = np.asarray(times[turn][1]) * 1e3
        print(label)
        print(f"  render    median {np.median(r):.3f} ms  (p90 {np.percentile(r, 90):.3f})")
        print(f"  integrate median {np.median(i):.3f} ms  (p90 {np.percentile(i, 90):.3f})")
        f = np.asarray(times[turn][2]) * 1e3
        print(f"  frame     median {np.median(r + i):.3f} ms  (p90 {np.percentile(r + i, 90):.3f})")
        print(f"  fused     median {np.median(f):.3f} ms  (p90 {np.percentile(f, 90):.3f}), "
              f"{np.median(f) / np.median(r + i):.2f} of the frame: render_into_map, the mission's sensor")

if __name__ == "__main__":
    main()
