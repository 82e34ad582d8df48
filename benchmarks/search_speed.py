"""Decision-time grid search on complex_office: median ms and ns per settled voxel.

Flies opal-nfp@10 on complex_office for ``--distance-m`` metres and keeps every ``--every``-th
decision search (map state, pose, budget, and the targets, groups and slacks that
``evaluate_frontiers`` passes). Each kept search is then timed (best of ``--reps``) two ways:

    targets   distance_field(targets=<unique viewpoint voxels>): the decision call before the
              group stop (stops at the budget or once every viewpoint is settled)
    groups    distance_field(targets, groups=<frontier>, target_slack_m=<yaw part>): the call
              now (stops once no frontier's best cost can drop)

and both must give the same best cost and viewpoint per frontier (``best_per_group``). One core,
numba compiled before anything is timed. ``--snapshots PATH`` keeps the recorded searches in an
.npz file (written on the first run, read on the next ones) to re-time without flying.

Run: ``.venv/bin/python benchmarks/search_speed.py [--distance-m 120] [--every 3]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from _common import run_mission, shared_scene  # noqa: E402
from opal_explore.config import make_config  # noqa: E402
from opal_explore.mapping.occupancy import OccupancyMap  # noqa: E402
from opal_explore.planning.search import GridPlanner, best_per_group  # noqa: E402
from opal_explore.world import load_scene  # noqa: E402

SCENE = "complex_office"
METHOD = "opal-nfp@10"
KEYS = ("state", "blocked", "start", "budget", "targets", "groups", "slack")


def record(distance_m: float, every: int) -> list[dict]:
    """Fly the mission and keep every ``every``-th bounded decision search with groups."""
    kept: list[dict] = []
    seen = [0]
    original = GridPlanner.distance_field

    def recording(self, omap, start_xyz, max_length_m=None, targets=None, *args, **kwargs):
        if max_length_m is not None and kwargs.get("groups") is not None:
            seen[0] += 1
            if seen[0] % every == 0:
                kept.append({"state": omap.state.copy(), "blocked": omap.blocked.copy(),
                             "start": np.asarray(start_xyz, dtype=float), "budget": float(max_length_m),
                             "targets": np.asarray(targets, dtype=np.int64),
                             "groups": np.asarray(kwargs["groups"], dtype=np.int64),
                             "slack": np.asarray(kwargs["target_slack_m"], dtype=float)})
        return original(self, omap, start_xyz, max_length_m, targets, *args, **kwargs)

    GridPlanner.distance_field = recording
    try:
        m = run_mission(shared_scene(SCENE), METHOD, sets=[f"sim.max_distance_m={distance_m}"])
    finally:
        GridPlanner.distance_field = original
    print(f"  flew {m['distance_m']:.1f} m, coverage {m['coverage_pct']:.1f}%, compute "
          f"{m['time_compute_s']:.2f} s ({m['time_compute_s'] / max(m['distance_m'], 1e-9):.4f} s/m), "
          f"{seen[0]} decision searches, kept {len(kept)}", file=sys.stderr)
    return kept


def save(path: Path, snaps: list[dict]) -> None:
    arrays = {f"{k}_{i}": np.asarray(s[k]) for i, s in enumerate(snaps) for k in KEYS}
    np.savez_compressed(path, n=len(snaps), **arrays)


def load(path: Path) -> list[dict]:
    with np.load(path) as d:
        return [{k: d[f"{k}_{i}"] for k in KEYS} for i in range(int(d["n"]))]


def time_search(planner: GridPlanner, omap, s: dict, reps: int, grouped: bool) -> tuple[float, int, tuple]:
    """Best-of-``reps`` seconds, settled voxels and the per-frontier (best, index) of one search."""
    kwargs = ({"targets": s["targets"], "groups": s["groups"], "target_slack_m": s["slack"]} if grouped
              else {"targets": np.unique(s["targets"])})
    best_s = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        field = planner.distance_field(omap, s["start"], max_length_m=float(s["budget"]), **kwargs)
        best_s = min(best_s, time.perf_counter() - t0)
    return best_s, field.n_settled, best_per_group(field, s["targets"], s["groups"], s["slack"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--distance-m", type=float, default=120.0, help="metres to fly (default 120)")
    ap.add_argument("--every", type=int, default=3, help="keep every n-th decision search (default 3)")
    ap.add_argument("--reps", type=int, default=3, help="timed runs per search, best kept (default 3)")
    ap.add_argument("--snapshots", type=Path, help=".npz of recorded searches: read if present, else written")
    a = ap.parse_args()
    if a.snapshots is not None and a.snapshots.exists():
        snaps = load(a.snapshots)
    else:
        snaps = record(a.distance_m, a.every)
        if a.snapshots is not None:
            save(a.snapshots, snaps)
    if not snaps:
        print("no decision search recorded", file=sys.stderr)
        return 1
    cfg = make_config()
    grid = load_scene(shared_scene(SCENE), resolution_m=cfg.map.resolution_m).grid
    planner = GridPlanner(grid)
    omap = OccupancyMap(grid, cfg.map)
    rows = {"targets": [], "groups": []}
    same = 0
    for s in snaps:
        omap.state[:] = s["state"]
        omap.blocked[:] = s["blocked"]
        plain = time_search(planner, omap, s, a.reps, grouped=False)
        grouped = time_search(planner, omap, s, a.reps, grouped=True)
        rows["targets"].append(plain[:2])
        rows["groups"].append(grouped[:2])
        same += all(np.array_equal(x, y) for x, y in zip(plain[2], grouped[2], strict=True))
    print(f"{len(snaps)} decision searches of {METHOD} on {SCENE} (best of {a.reps}); "
          f"per-frontier best identical in {same}/{len(snaps)}")
    for name, r in rows.items():
        t = np.array([x[0] for x in r])
        n = np.array([x[1] for x in r], dtype=float)
        print(f"  {name:8s} median {1e3 * np.median(t):6.2f} ms  {1e9 * np.median(t / np.maximum(n, 1)):5.1f} ns/voxel"
              f"  median settled {np.median(n):8.0f}  total {np.sum(t):6.3f} s")
    return 0 if same == len(snaps) else 1


if __name__ == "__main__":
    sys.exit(main())
