"""A pan sensed frame by frame against the panorama of its frames (``sim.pan_panorama``).

Default: wall time of one 360-degree pan both ways at a few starts of a scene, in one process
after a warm-up (kernels compiled or loaded, the panorama's sector cameras built), the two ways
interleaved; prints the medians, their ratio (panorama over frames), the rays each way and how
far the known/unknown map of the panorama is from the frames' (voxels that differ, % of the
frames' known voxels; the same pan's frames started 4.5 degrees later beside it: the frames'
own spread), and how far the log-odds move (median |difference| over the voxels both know, the
share of those free in one map and occupied in the other, the median log-odds of the free voxels
each way). The pans start on an empty map (the take-off sphere only), the hardest case.

``--flights``: opal-nfp@10 (``--method``) missions on ``--scenes`` x ``--starts``, frames and
panorama (weighted, and with ``sim.panorama_weighted=false``) with seed 0 and frames with seed 1
(the spread of two seeds of one method), one JSON line per mission (``--out`` appends them to a
file and skips the missions it holds; ``--variants`` picks some), then a table.

Run: ``.venv/bin/python benchmarks/pan.py [--scene office-small] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from _common import run_mission

FLIGHT_KEYS = ("distance_m", "pans", "coverage_pct", "decisions", "frames", "frames_unchanged",
               "rays_cast", "time_elapsed_s", "time_onboard_s", "wall_s", "collisions",
               "finished_reason")
VARIANTS = {"frames": (0, []), "panorama": (0, ["sim.pan_panorama=true"]),
            "panorama-unweighted": (0, ["sim.pan_panorama=true", "sim.panorama_weighted=false"]),
            "frames-seed1": (1, [])}


def pan_poses(cfg, xyz, yaw0: float):
    """The poses of the frames a pan from ``xyz`` takes (the mission's motion clock: a frame every
    1 / rate s from the start of the turn)."""
    from opal_explore.geometry import Pose
    from opal_explore.planning.trajectory import pan_trajectory

    traj = pan_trajectory(xyz, yaw0, cfg.vehicle, cfg.planner.traj_dt_s)
    dt = 1.0 / cfg.camera.rate_hz
    return [Pose.from_xyz(*traj.sample(t)) for t in np.arange(dt, traj.duration + 1e-9, dt)]


def timing(args: argparse.Namespace) -> None:
    from opal_explore.camera import CameraModel
    from opal_explore.config import make_config
    from opal_explore.geometry import Pose
    from opal_explore.mapping import OccupancyMap
    from opal_explore.sim.sensor import TurnSensor, render_into_map, turn_weight
    from opal_explore.warmup import warm_up
    from opal_explore.world import load_scene
    from opal_explore.world.starts import sample_starts

    warm_up(lambda _msg: None, parts=("sensor",))
    cfg = make_config(sets=args.set)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    cam = CameraModel(cfg.camera)
    starts = sample_starts(scene, args.positions, seed=1, clearance_m=cfg.map.clearance_m)
    s = cfg.sim

    def frames_way(omap, poses):
        for q in poses:
            render_into_map(scene, cam, q, omap)

    def panorama_way(omap, poses, sensor):
        sensor.reset()
        for q in poses:
            sensor.sense(scene, q, omap)

    weight = turn_weight(cam, cfg.vehicle.yaw_rate_max_dps, cfg.camera.rate_hz) if s.panorama_weighted else 1.0
    sensor = TurnSensor(cam, s.panorama_col_oversample, s.panorama_row_oversample, weight)
    bases, pans = [], []
    for p in starts:
        base = OccupancyMap(scene.grid, cfg.map)
        base.mark_free_sphere(p, cfg.map.start_free_radius_m)
        bases.append(base)
        pans.append(pan_poses(cfg, p, 0.3))
    for base, poses in zip(bases, pans, strict=True):  # warm-up: every sector camera built, caches filled
        frames_way(copy.deepcopy(base), poses)
        panorama_way(copy.deepcopy(base), poses, sensor)
    t_frames, t_pano, diffs, spread, dl, flips, free_sat = [], [], [], [], [], [], []
    rays0 = sensor.rays_cast
    for rep in range(args.repeats):
        for base, poses in zip(bases, pans, strict=True):
            a, b = copy.deepcopy(base), copy.deepcopy(base)
            order = (0, 1) if rep % 2 == 0 else (1, 0)
            for way in order:
                t0 = time.perf_counter()
                if way == 0:
                    frames_way(a, poses)
                    t_frames.append(time.perf_counter() - t0)
                else:
                    panorama_way(b, poses, sensor)
                    t_pano.append(time.perf_counter() - t0)
            if rep == 0:
                ka, kb = a.state != 0, b.state != 0
                diffs.append(100.0 * float((ka != kb).sum()) / float(ka.sum()))
                both = ka & kb
                dl.append(float(np.median(np.abs(a.logodds[both] - b.logodds[both]))))
                flips.append(100.0 * float((a.state[both] != b.state[both]).sum()) / float(both.sum()))
                free_sat.append((float(np.median(a.logodds[a.state == 1])), float(np.median(b.logodds[b.state == 1]))))
                c = copy.deepcopy(base)
                frames_way(c, [Pose(q.x, q.y, q.z, q.yaw + math.radians(4.5)) for q in poses])
                spread.append(100.0 * float((ka != (c.state != 0)).sum()) / float(ka.sum()))
    rays_pano = (sensor.rays_cast - rays0) // (args.repeats * len(pans))
    med_f, med_p = statistics.median(t_frames), statistics.median(t_pano)
    print(json.dumps({
        "scene": args.scene, "positions": len(pans), "repeats": args.repeats,
        "frames_per_pan": len(pans[0]),
        "oversample": [s.panorama_col_oversample, s.panorama_row_oversample],
        "weight": round(weight, 3),
        "pan_frames_ms": round(1e3 * med_f, 2), "pan_panorama_ms": round(1e3 * med_p, 2),
        "panorama_over_frames": round(med_p / med_f, 3),
        "rays_frames": len(pans[0]) * cam.n_rays, "rays_panorama": int(rays_pano),
        "known_differ_pct": [round(d, 3) for d in diffs],
        "frames_4p5deg_later_differ_pct": [round(d, 3) for d in spread],
        "logodds_abs_diff_median": [round(d, 3) for d in dl],
        "free_occupied_differ_pct": [round(d, 3) for d in flips],
        "free_logodds_median_frames_panorama": [[round(x, 3) for x in f] for f in free_sat],
    }))


def flights(args: argparse.Namespace) -> None:
    out = Path(args.out) if args.out else None
    done = {}
    if out is not None and out.exists():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done[(r["scene"], r["start"], r["variant"])] = r
    rows = list(done.values())
    for scene in args.scenes:  # built-in or fetched scene names
        for start in args.starts:
            for variant, (seed, extra) in VARIANTS.items():
                if (scene, start, variant) in done or variant not in args.variants:
                    continue
                sets = list(args.set) + extra
                m = run_mission(scene, args.method, start_index=start, seed=seed, sets=sets)
                r = {"scene": scene, "start": start, "variant": variant, "method": args.method,
                     **{k: m[k] for k in FLIGHT_KEYS}}
                print(json.dumps(r), flush=True)
                rows.append(r)
                if out is not None:
                    with out.open("a") as f:
                        f.write(json.dumps(r) + "\n")
    print("| scene | start | frames: m / pans / % / decisions | panorama | panorama, unweighted | frames, seed 1 |")
    print("|---|---|---|---|---|---|")
    by = {(r["scene"], r["start"], r["variant"]): r for r in rows}
    for scene in args.scenes:
        for start in args.starts:
            cells = []
            for v in VARIANTS:
                r = by.get((scene, start, v))
                cells.append("-" if r is None else
                             f"{r['distance_m']:.1f} / {r['pans']} / {r['coverage_pct']:.1f} / {r['decisions']}")
            print(f"| {scene} | {start} | " + " | ".join(cells) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="office-small")
    ap.add_argument("--positions", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--flights", action="store_true")
    ap.add_argument("--method", default="opal-nfp@10")
    ap.add_argument("--scenes", nargs="+", default=["office-small", "office-medium", "complex_office"])
    ap.add_argument("--starts", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--out", default=None)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args()
    if args.flights:
        flights(args)
    else:
        timing(args)


if __name__ == "__main__":
    sys.exit(main())
