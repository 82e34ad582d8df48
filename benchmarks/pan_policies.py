"""OPAL-NFP10's pan policies (issue 20, "Measured"): what a cheaper pan keeps and what it loses.

Flies every scene x method x start (start K with seed K): OPAL-NFP10 under each pan policy
(``opal-nfp@10+full``, ``+partial``, ``+gated``, ``+in-flight``; decision/pan_policy.py) and EDEN
for scale, and prints per scene the medians over the starts of: AUC (%·m, common ``d_max`` per
scene over every run of it), distance, elapsed time, T_pan, pans, branch points and the degrees
turned (in place and in flight), then each policy's AUC and elapsed time relative to ``full``
(medians of the per-start ratios, the same start's full run as reference) and the issue's goal:
AUC within 2 % of full's while elapsed is at most half of it. Prints, never asserts.

``--sensors camera,spinning,lidar`` flies each method with each sensor (``sensor.kind``, issue 20
item 2; rows ``METHOD~SENSOR``, the camera's rows keep their names): the spinning mount's pan is
one turn of the mount, the LiDAR's none. ``lidar:MODEL`` names a LiDAR of ``config.LIDAR_MODELS``
(``sensor.lidar_model``, e.g. ``lidar:os0-128``; plain ``lidar`` is the default OS0-32). Besides the
table: per sensor row, the pans the sensor made unnecessary (``sensor.pans_unneeded``).

    python benchmarks/pan_policies.py [--workers 2] [--starts 0,1,2,3,4] [--scenes office-small,office-medium]
    python benchmarks/pan_policies.py --methods opal-nfp@10+full --sensors camera,spinning,lidar,lidar:os0-128 --scenes office-small
    python benchmarks/pan_policies.py --from DIR   # tabulate run folders DIR/<scene>/<method>/<start>
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from _common import add_run_options, fly_jobs
from opal_explore.config import (
    LIDAR_MODELS,
    PAN_POLICIES,
    SENSOR_KINDS,
    check_lidar_model,
    check_sensor_kind,
)

REFERENCE = "opal-nfp@10+full"
METHODS = [f"opal-nfp@10+{p}" for p in PAN_POLICIES] + ["eden"]
GOAL_AUC_LOSS = 0.02  # the goal: AUC within 2 % of full's ...
GOAL_ELAPSED_RATIO = 0.5  # ... with elapsed time at most half of it
COLS = ["AUC %m", "distance m", "elapsed s", "T_pan s", "pans", "branch pts", "turned deg", "coverage %"]


def _folder(root: str, scene: str, method: str, start: int) -> Path:
    return Path(root) / scene / method.replace("@", "_") / str(start)


def _read(root: str, scene: str, method: str, start: int):
    p = _folder(root, scene, method, start) / "metrics.json"
    return (scene, method, start, json.loads(p.read_text())) if p.is_file() else None


def _med(values: list[float]) -> float:
    vals = [v for v in values if v == v]
    return statistics.median(vals) if vals else float("nan")


def _turned_deg(m: dict) -> float:
    s = m.get("strategy", {})
    return float(s.get("pan_swept_deg", 0.0)) + float(s.get("in_flight_swept_deg", 0.0))


def _arguments() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_options(ap, METHODS, "0,1,2,3,4", "office-small,office-medium", "comma-separated scene names")
    ap.add_argument("--sensors", default="camera",
                    help=f"comma-separated sensor kinds each method flies with ({', '.join(SENSOR_KINDS)}; "
                         f"lidar:MODEL for a LiDAR model, {', '.join(LIDAR_MODELS)}; default camera)")
    return ap.parse_args()


def _label(method: str, sensor: str) -> str:
    """A row: the method, with ``~SENSOR`` unless it flies the camera."""
    return method if sensor == "camera" else f"{method}~{sensor}"


def _sensor(spec: str) -> str:
    """``KIND`` or ``lidar:MODEL`` checked (one line and exit 2 when it names nothing)."""
    kind, _, model = spec.partition(":")
    check_sensor_kind(kind, "--sensors")
    if model:
        if kind != "lidar":
            check_lidar_model("", f"--sensors {spec} (a model belongs to lidar)")
        check_lidar_model(model, f"--sensors {spec}")
    return spec


def _sets(label: str, sets: list[str]) -> list[str]:
    """The run's settings: the script's, and the sensor of a ``METHOD~SENSOR`` row."""
    _, _, sensor = label.partition("~")
    if not sensor:
        return list(sets)
    kind, _, model = sensor.partition(":")
    return [*sets, f"sensor.kind={kind}", *([f"sensor.lidar_model={model}"] if model else [])]


def _results(args, root: str, scenes: list[str], methods: list[str], starts: list[int]) -> list:
    if args.from_dir:
        return [r for s in scenes for m in methods for k in starts if (r := _read(root, s, m, k))]
    jobs = [(s, m, k, str(_folder(root, s, m, k)), _sets(m, args.sets)) for s in scenes for m in methods for k in starts]
    jobs = [j for j in jobs if not (Path(j[3]) / "metrics.json").is_file()]  # resume a folder
    done = [r for s in scenes for m in methods for k in starts if (r := _read(root, s, m, k))]
    return done + fly_jobs(jobs, args.workers)


def main() -> None:
    args = _arguments()
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    sensors = [_sensor(x.strip()) for x in args.sensors.split(",") if x.strip()]
    methods = [_label(m.strip(), x) for m in args.methods.split(",") if m.strip() for x in sensors]
    starts = [int(k) for k in args.starts.split(",") if k.strip()]
    root = args.from_dir or args.out or tempfile.mkdtemp(prefix="pan-policies-")
    by = {(s, m, k): r for s, m, k, r in _results(args, root, scenes, methods, starts)}
    from opal_explore.evaluation.metrics import coverage_auc, read_curve

    curves = {key: read_curve(_folder(root, *key) / "curve.csv") for key in by}
    auc: dict[tuple[str, str, int], float] = {}
    for s in scenes:
        keys = [key for key in by if key[0] == s]
        if not keys:
            continue
        d_max = max(by[key]["distance_m"] for key in keys)
        for key in keys:
            c = curves[key]
            auc[key] = coverage_auc(c[:, 0], c[:, 2], d_max)
    print(f"medians over starts {args.starts}" + (f", with {' '.join(args.sets)}" if args.sets else "")
          + f" (run folders: {root})")
    print("| scene | method | " + " | ".join(COLS) + " | AUC / full | elapsed / full |")
    print("|---" * (4 + len(COLS)) + "|")
    verdicts = []
    for s in scenes:
        for m in methods:
            ks = [k for k in starts if (s, m, k) in by]
            if not ks:
                continue
            rs = [by[(s, m, k)] for k in ks]
            med = {"AUC %m": _med([auc[(s, m, k)] for k in ks]),
                   "distance m": _med([r["distance_m"] for r in rs]),
                   "elapsed s": _med([r["time_elapsed_s"] for r in rs]),
                   "T_pan s": _med([r["time_pan_s"] for r in rs]),
                   "pans": _med([r["pans"] for r in rs]),
                   "branch pts": _med([r.get("branch_points", 0) for r in rs]),
                   "turned deg": _med([_turned_deg(r) for r in rs]),
                   "coverage %": _med([r["coverage_pct"] for r in rs])}
            paired = [k for k in ks if (s, REFERENCE, k) in by]
            a_rel = _med([auc[(s, m, k)] / auc[(s, REFERENCE, k)] for k in paired])
            e_rel = _med([by[(s, m, k)]["time_elapsed_s"] / by[(s, REFERENCE, k)]["time_elapsed_s"] for k in paired])
            cells = [f"{med[c]:.0f}" if c in ("AUC %m", "pans", "branch pts", "turned deg") else f"{med[c]:.1f}"
                     for c in COLS]
            print(f"| {s} | {m} | " + " | ".join(cells) + f" | {a_rel:.3f} | {e_rel:.3f} |")
            if m.startswith("opal-") and m != REFERENCE and paired:
                ok = a_rel >= 1.0 - GOAL_AUC_LOSS and e_rel <= GOAL_ELAPSED_RATIO
                verdicts.append(f"  {s} {m}: AUC {100 * (a_rel - 1):+.1f} %, elapsed x{e_rel:.2f}: "
                                f"{'met' if ok else 'not met'}")
    print(f"\ngoal (issue 20): AUC within {100 * GOAL_AUC_LOSS:g} % of {REFERENCE}'s and elapsed at most "
          f"{GOAL_ELAPSED_RATIO:g}x of it (medians of the per-start ratios):")
    print("\n".join(verdicts) if verdicts else "  (no policy flown beside the full pan)")
    unneeded = [(s, m, _med([by[(s, m, k)]["sensor"].get("pans_unneeded", 0) for k in starts if (s, m, k) in by]))
                for s in scenes for m in methods if "~" in m and any((s, m, k) in by for k in starts)]
    if unneeded:
        print("\npans the sensor made unnecessary (sensor.pans_unneeded, median over the starts):")
        print("\n".join(f"  {s} {m}: {u:.0f}" for s, m, u in unneeded))


if __name__ == "__main__":
    main()
