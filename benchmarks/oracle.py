"""The observable set's and the oracle's speed, and the oracle against the methods at equal
coverage and in total distance.

    observable_first_s   observable set of a generated 40 x 40 x 4 m building (seed 7, as
                         perf.py), first use: nothing cached (target <= 60 s)
    observable_cached_s  the same set loaded from the cache in a fresh scene object (target < 1 s)
    oracle_plan_s        the oracle's planning on that building: set cover, its local search,
                         path lengths, LKH tours (target <= 120 s on 2 cores)
    per scene and start  the oracle's distance and final coverage, and each method's distance
                         when it first reached that coverage (curve.csv; "n/r": never), over the
                         oracle's own distance to it (``distance_over_oracle``); issue 16 asks
                         that the oracle fly no farther than any method at equal coverage on
                         every scene and start; and, when opal-nfp@10 and nearest are among the
                         methods, whether the whole flights rank oracle < opal-nfp@10 < nearest
                         (the ranking the paper's figures show; printed here, never a test)

Rows: complex_office and office-small (starts 0-2), the leaky tunnel (starts 0, 1), a generated
20 x 16 m building (seed 31) and office-medium (start 0); a generated building is
``building-<seed>`` (one storey) or ``building-<seed>-2`` (two storeys). After the table, how many
rows hold each comparison and the smallest ratio. Usage: ``python benchmarks/oracle.py [--quick |
--scenes] [--workers N] [--out DIR] [--methods M,...] [--rerun oracle] [--rows S:K,...]
[--fly-only M,...] [--against RUNS]`` (``--quick``: the 40 x 40 m building only; ``--scenes``: the
per-scene rows only; ``--workers``: missions in parallel, 1 by default; ``--out``: keep the run
folders there and reuse a finished one, so that the baselines fly once; ``--methods``: the
methods of the rows, the oracle always among them (default oracle, opal-nfp@10, nearest; e.g.
add fuel,falcon,eden); ``--rerun``: methods flown again even when their folder holds a run;
``--rows complex_office:0,office-small:0``: some rows only; ``--fly-only``: fly those methods,
no table; ``--against RUNS``: fly the oracle only, start K with seed K, and print the distance
over the oracle's of every method run in RUNS, the folders of ``benchmarks/baselines.py --out
RUNS``). Every mission of the rows flies with seed 0 (``--against``: start K with seed K). The
observable-set cache is a fresh temporary folder for the building (so "first use" really is
first) and the usual one for the rows.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from _common import run_mission, shared_scene

METHODS = ["oracle", "opal-nfp@10", "nearest"]
# (scene, start index): a generated building is "building-<seed>" (20 x 16 m, one storey) or
# "building-<seed>-2" (two storeys joined by a stairwell, as ``opal scenes generate --storeys 2``)
ROWS = [("complex_office", 0), ("complex_office", 1), ("complex_office", 2), ("office-small", 0),
        ("office-small", 1), ("office-small", 2), ("leaky-tunnel", 0), ("leaky-tunnel", 1),
        ("building-31", 0), ("office-medium", 0)]


def scene_spec(name: str, out: Path) -> str:
    """A scene's spec for ``load_scene``: shared scenes by path, generated ones written once."""
    if name in ("complex_office", "octa_maze", "simple_room"):
        return shared_scene(name)
    if name.startswith("building-"):
        from opal_explore.world.procedural import generate_building, write_scene

        folder = out / "scenes" / name
        if not folder.is_dir():
            seed, _, storeys = name.removeprefix("building-").partition("-")
            spec = generate_building(seed=int(seed), storeys=int(storeys or 1), name=name)
            return str(write_scene(spec, folder))
        return str(next(folder.glob("*.yaml")))
    return name


def building() -> dict:
    from opal_explore.config import Config
    from opal_explore.observable import compute_observable
    from opal_explore.strategies.oracle import GroundTruthOracle
    from opal_explore.world import load_scene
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


def _mission(job: tuple[str, str, int, str, bool, int]) -> tuple[tuple[str, str, int], dict]:
    """One mission into OUT/<scene>/<method>/<start>, or the finished one found there."""
    name, method, start, out, rerun, seed = job
    folder = Path(out) / name / method / str(start)
    if rerun and folder.exists():
        shutil.rmtree(folder)
    if not (folder / "metrics.json").is_file():
        if folder.exists():
            shutil.rmtree(folder)
        run_mission(scene_spec(name, Path(out)), method, start_index=start, seed=seed, out=str(folder))
    return (name, method, start), json.loads((folder / "metrics.json").read_text())


def at_coverage(out: Path, key: tuple[str, str, int], coverage_pct: float) -> float:
    """A run's distance when its curve first reached ``coverage_pct`` (nan: never)."""
    from opal_explore.evaluation.metrics import distance_at_coverage, read_curve

    curve = read_curve(out / key[0] / key[1] / str(key[2]) / "curve.csv")
    return distance_at_coverage(curve[:, 0], curve[:, 2], coverage_pct)


def scene_row(out: Path, name: str, start: int, by: dict, methods: list[str]) -> dict:
    """The oracle's run from ``start`` and, per other method in ``methods``, its distance when it
    first reached the oracle's final coverage and that over the oracle's (None: never)."""
    from opal_explore.evaluation.metrics import read_curve

    o = by[(name, "oracle", start)]
    curve = read_curve(out / name / "oracle" / str(start) / "curve.csv")
    cov = float(curve[-1, 2])
    o_at = at_coverage(out, (name, "oracle", start), cov)
    row = {"scene": name, "start": start, "oracle_m": o["distance_m"], "oracle_cov": round(cov, 3),
           "oracle_at_m": round(o_at, 2), "viewpoints": o["strategy"]["viewpoints"],
           "oracle_plan_s": o["strategy"]["plan_s"], "methods": {}}
    beaten = True
    for m in (m for m in methods if m != "oracle"):
        d = at_coverage(out, (name, m, start), cov)
        r = by[(name, m, start)]
        row["methods"][m] = {"distance_m": r["distance_m"], "coverage_pct": r["coverage_pct"],
                             "collisions": r.get("collisions", 0),
                             "at_m": None if math.isnan(d) else round(d, 2),
                             "distance_over_oracle": None if math.isnan(d) else round(d / o_at, 3)}
        beaten = beaten and (math.isnan(d) or o_at <= d)
    row["oracle_not_longer"] = beaten
    if {"opal-nfp@10", "nearest"} <= set(row["methods"]):  # whole flights, whatever they covered
        row["ranked"] = o["distance_m"] < row["methods"]["opal-nfp@10"]["distance_m"] < row["methods"]["nearest"]["distance_m"]
    return row


def table(rows: list[dict], methods: list[str]) -> str:
    """Per row: the oracle's run and each method's distance over the oracle's at its final
    coverage ("n/r": never reached; the method's own final coverage and distance in brackets)."""
    others = [m for m in methods if m != "oracle"]
    head = ("| scene | start | oracle m | oracle cov % | oracle m at it | viewpoints | planning s | "
            + " | ".join(others) + " | oracle not longer |\n" + "|---" * (7 + len(others)) + "|")
    lines = []
    for r in rows:
        cells = []
        for m in others:
            c = r["methods"][m]
            ratio = "n/r" if c["distance_over_oracle"] is None else format(c["distance_over_oracle"], ".3f")
            flag = f", {c['collisions']} coll." if c["collisions"] else ""
            cells.append(f"{ratio} ({c['coverage_pct']:.2f} %, {c['distance_m']:.1f} m{flag})")
        lines.append(f"| {r['scene']} | {r['start']} | {r['oracle_m']:.1f} | {r['oracle_cov']:.2f} | "
                     f"{r['oracle_at_m']:.1f} | {r['viewpoints']} | {r['oracle_plan_s']:.0f} | " + " | ".join(cells)
                     + f" | {'yes' if r['oracle_not_longer'] else 'NO'} |")
    ratios = [(c["distance_over_oracle"], f"{m} {r['scene']} start {r['start']}")
              for r in rows for m, c in r["methods"].items() if c["distance_over_oracle"] is not None]
    held = f"oracle not longer at equal coverage on {sum(r['oracle_not_longer'] for r in rows)} of {len(rows)} rows"
    if ratios:
        held += f"; smallest ratio {min(ratios)[0]:.3f} ({min(ratios)[1]})"
    ranked = [r["ranked"] for r in rows if "ranked" in r]
    if ranked:
        held += f"; total distance oracle < opal-nfp@10 < nearest on {sum(ranked)} of {len(ranked)}"
    return "\n".join([head, *lines, "", held])


def against_table(out: Path, rows: list[tuple[str, int]], runs: Path) -> str:
    """Per row, every method run found in ``runs`` (``benchmarks/baselines.py`` folders,
    RUNS/<scene>/<method>/<start>): its distance when it first reached the oracle run's final
    coverage over the oracle's own (``distance_over_oracle``); the smallest ratio last."""
    from opal_explore.evaluation.metrics import distance_at_coverage, read_curve

    lines = ["| scene | start | oracle m | oracle cov % | viewpoints | method: distance over the oracle's |",
             "|---|---|---|---|---|---|"]
    worst = (math.inf, "")
    for name, start in rows:
        folder = out / name / "oracle" / str(start)
        curve = read_curve(folder / "curve.csv")
        cov = float(curve[-1, 2])
        o_at = distance_at_coverage(curve[:, 0], curve[:, 2], cov)
        m = json.loads((folder / "metrics.json").read_text())
        cells = []
        for method_dir in sorted((runs / name).glob("*")) if (runs / name).is_dir() else []:
            run = method_dir / str(start) / "curve.csv"
            if method_dir.name == "oracle" or not run.is_file():
                continue
            c = read_curve(run)
            d = distance_at_coverage(c[:, 0], c[:, 2], cov)
            ratio = d / o_at if d == d else math.inf
            worst = min(worst, (ratio, f"{method_dir.name} {name} start {start}"))
            cells.append(f"{method_dir.name} {'n/r' if d != d else format(ratio, '.3f')}")
        lines.append(f"| {name} | {start} | {o_at:.1f} | {cov:.2f} | {m['strategy']['viewpoints']} | {', '.join(cells)} |")
    return "\n".join([*lines, "", f"smallest: {worst[0]:.3f} ({worst[1]})"])


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    only = ap.add_mutually_exclusive_group()
    only.add_argument("--quick", action="store_true", help="the building's figures only")
    only.add_argument("--scenes", action="store_true", help="the per-scene rows only")
    ap.add_argument("--workers", type=int, default=1, help="missions in parallel (default 1)")
    ap.add_argument("--out", default="", help="keep the run folders here and reuse finished ones")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma-separated methods of the rows, the oracle always among them (default {','.join(METHODS)})")
    ap.add_argument("--fly-only", default="", help="comma-separated methods to fly, no table (e.g. the baselines first)")
    ap.add_argument("--rows", default="", help="comma-separated scene:start rows (default: all of ROWS)")
    ap.add_argument("--rerun", default="", help="comma-separated methods flown again (e.g. oracle)")
    ap.add_argument("--against", default="", help="baselines.py run folders: fly the oracle only and print every "
                    "method's distance over the oracle's at its final coverage")
    args = ap.parse_args()
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: need at least 1")
    workers = args.workers
    rerun = {m for m in args.rerun.split(",") if m}
    user_cache = os.environ.get("OPAL_CACHE_DIR")
    os.environ["OPAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="opal_oracle_cache_")
    b = {} if args.scenes else building()
    print(f"40x40x4 m building: {json.dumps(b)}", file=sys.stderr)
    rows = []
    if not args.quick:
        out = Path(args.out or tempfile.mkdtemp(prefix="opal_oracle_runs_")).resolve()
        out.mkdir(parents=True, exist_ok=True)
        if user_cache is None:  # the rows use the usual cache (compiled kernels, observable sets)
            os.environ.pop("OPAL_CACHE_DIR")
        else:
            os.environ["OPAL_CACHE_DIR"] = user_cache
        rows_asked = [(r.rsplit(":", 1)[0], int(r.rsplit(":", 1)[1])) for r in args.rows.split(",") if r] or ROWS
        for name in dict.fromkeys(n for n, _ in rows_asked):
            scene_spec(name, out)  # generated scenes written before the workers fork
        methods = list(dict.fromkeys(["oracle", *(m for m in args.methods.split(",") if m)]))
        fly = [m for m in args.fly_only.split(",") if m] or (["oracle"] if args.against else methods)
        # seed 0, or as baselines.py flies start K (seed K) when compared with its runs
        jobs = [(s, m, k, str(out), m in rerun, k if args.against else 0) for s, k in rows_asked for m in fly]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            by = dict(pool.map(_mission, jobs))
        if args.against:
            print(against_table(out, rows_asked, Path(args.against)), file=sys.stderr)
            return
        if args.fly_only:
            return
        rows = [scene_row(out, s, k, by, methods) for s, k in rows_asked]
        print(table(rows, methods), file=sys.stderr)
    print(json.dumps({"observable_first_s": b.get("observable_first_s"),
                      "observable_cached_s": b.get("observable_cached_s"),
                      "oracle_plan_s": b.get("oracle_plan_s"), "scenes": rows}))


if __name__ == "__main__":
    main()
