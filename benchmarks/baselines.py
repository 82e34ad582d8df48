"""Baselines against OPAL-NFP10 on complex_office and octa_maze, all from one run (issue 9, "Speed").

Prints per method and scene: distance, AUC (common d_max per scene), T_compute, compute per
decision (the median over decision epochs of each epoch's compute, timed by the mission:
metrics.json ``compute_per_decision_median_ms``), compute per metre and its ratio to
OPAL-NFP10's in the same run (target: <= 3x), and distance / oracle distance where an
``oracle`` method exists. Prints, never asserts.

    python benchmarks/baselines.py [--workers 2] [--methods fuel,falcon,eden,opal-nfp@10] [--scenes ...]
    python benchmarks/baselines.py --from DIR   # tabulate run folders DIR/<scene>/<method> (acceptance.py --out)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from _common import run_mission, shared_scene

METHODS = ["opal-nfp@10", "fuel", "falcon", "eden"]
SCENES = [shared_scene("complex_office"), shared_scene("octa_maze")]
REFERENCE = "opal-nfp@10"


def _job(args):
    scene, method, out = args
    m = run_mission(scene, method, out=out)
    curve = Path(out) / "curve.csv"
    m["_curve"] = str(curve) if curve.is_file() else None
    m["_out"] = out
    return scene, method, m


def _decision_ms(m: dict, out: str) -> float:
    """Median compute per decision epoch (ms): the mission's per-epoch timer, else the median of
    decisions.jsonl's ``compute_ms`` (NaN when neither was recorded)."""
    if "compute_per_decision_median_ms" in m:
        return float(m["compute_per_decision_median_ms"])
    p = Path(out) / "decisions.jsonl"
    ms = [json.loads(line).get("compute_ms") for line in p.read_text().splitlines()] if p.is_file() else []
    ms = sorted(v for v in ms if v is not None)
    return float(ms[len(ms) // 2]) if ms else float("nan")


def _from_folder(root: str, scene: str, method: str):
    out = Path(root) / Path(scene).stem.removesuffix(".yaml") / method.replace("@", "_")
    p = out / "metrics.json"
    if not p.is_file():
        return None
    m = json.loads(p.read_text())
    curve = out / "curve.csv"
    m["_curve"] = str(curve) if curve.is_file() else None
    m["_out"] = str(out)
    return scene, method, m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--from", dest="from_dir", default=None, help="read run folders instead of flying")
    args = ap.parse_args()
    from opal_explore.evaluation.metrics import coverage_auc, read_curve

    methods = args.methods.split(",")
    if "oracle" not in methods:  # the yardstick of the distance / oracle column
        methods.append("oracle")
    if args.from_dir:
        tmp = args.from_dir
        results = [r for s in args.scenes.split(",") for m in methods if (r := _from_folder(tmp, s, m))]
        methods = [m for m in methods if any(r[1] == m for r in results)]
    else:
        tmp = tempfile.mkdtemp(prefix="opal-baselines-")
        jobs = [(s, m, f"{tmp}/{Path(s).stem}/{m.replace('@', '_')}") for s in args.scenes.split(",") for m in methods]
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            results = list(pool.map(_job, jobs))
    by = {(s, m): r for s, m, r in results}
    with_oracle = "oracle" in methods
    print("| scene | method | coverage % | distance m | AUC %m | T_compute s | compute/decision ms | "
          "compute/m s | vs opal-nfp@10 | redecisions |" + (" d / oracle |" if with_oracle else ""))
    print("|---" * (10 + with_oracle) + "|")
    for s in args.scenes.split(","):
        here = [m for m in methods if (s, m) in by]
        if not here:
            continue
        d_max = max(by[(s, m)]["distance_m"] for m in here)
        ref = by.get((s, REFERENCE))
        ref_cpm = ref["time_compute_s"] / max(ref["distance_m"], 1e-9) if ref else None
        oracle = by.get((s, "oracle"))
        for m in here:
            r = by[(s, m)]
            c = read_curve(r["_curve"]) if r["_curve"] else None
            auc = coverage_auc(c[:, 0], c[:, 2], d_max) if c is not None else float("nan")
            cpm = r["time_compute_s"] / max(r["distance_m"], 1e-9)
            per_dec = _decision_ms(r, r["_out"])
            rel = f"{cpm / ref_cpm:.2f}x" if ref_cpm else "-"
            row = (f"| {Path(s).stem} | {m} | {r['coverage_pct']:.1f} | {r['distance_m']:.1f} | {auc:.0f} | "
                   f"{r['time_compute_s']:.2f} | {per_dec:.1f} | {cpm:.4f} | {rel} | "
                   f"{r.get('redecisions_periodic', 0)} |")
            if with_oracle:
                row += f" {r['distance_m'] / oracle['distance_m']:.2f} |" if oracle else " - |"
            print(row)
    print(f"\nrun folders under {tmp}; compute per decision = median over decision epochs of the "
          "epoch's compute (mission timer)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
