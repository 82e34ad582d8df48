"""What a rerun recording costs: the mission's wall time with and without ``--rrd``.

    .venv/bin/python benchmarks/live.py [--scene office-small] [--method opal-nfp@10] [--runs 2]
                                        [--log-every 10] [--set sim.max_distance_m=30]

Prints one JSON line: median mission wall time (s) without and with the recording (the logger's
final flush included), the median of the per-pair ratios recorded / plain (``ratio``, target
<= 1.3; each pair is a plain run followed by a recorded one, so that a loaded machine hits both
alike) and every pair's ratio, the .rrd size and the numbers of frames and decisions, and the
time the mission thread spent in the logger (``logging_s``: snapshots, plus waiting for the
logging thread to drain at the end; ``logging_ratio`` = 1 + median logging / median plain) and the
time the logging thread worked beside the mission (``worker_s``: it costs wall time only where it
competes for a core), and ``cpu_ratio``: the median per-pair ratio of the process's CPU time
(every thread, rerun's own included): what the recording costs in all, the wall ratio on a
machine without a free core.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="office-small")
    ap.add_argument("--method", default="opal-nfp@10")
    ap.add_argument("--runs", type=int, default=3, help="pairs of runs")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()

    from opal_explore import warmup
    from opal_explore.config import make_config
    from opal_explore.evaluation.run import explore
    from opal_explore.viz.rerun_log import RerunLogger, open_stream
    from opal_explore.world import load_scene

    warmup.warm_up()
    cfg = make_config(sets=args.set)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    plain: list[float] = []
    recorded: list[float] = []
    cpu_plain: list[float] = []
    cpu_recorded: list[float] = []
    logging: list[float] = []
    worker: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "run.rrd"
        for _ in range(args.runs):
            c = time.process_time()
            m = explore(scene, args.method, cfg).metrics.to_dict()
            cpu_plain.append(time.process_time() - c)
            plain.append(m["wall_s"])
            c = time.process_time()
            observer = RerunLogger(open_stream(rrd=rrd), log_every=args.log_every)
            m = explore(scene, args.method, cfg, observer=observer).metrics.to_dict()
            c0 = time.perf_counter()
            observer.close()
            observer.rec.disconnect()
            cpu_recorded.append(time.process_time() - c)
            # the mission's own wall time plus the logger's final state and flush
            recorded.append(m["wall_s"] + (time.perf_counter() - c0))
            logging.append(observer.wall_s + (time.perf_counter() - c0))
            worker.append(observer.worker_s)
            size_mb = rrd.stat().st_size / 1e6
    p, r = statistics.median(plain), statistics.median(recorded)
    ratios = [b / a for a, b in zip(plain, recorded, strict=True)]
    print(json.dumps({"scene": args.scene, "method": args.method, "runs": args.runs,
                      "log_every": args.log_every, "wall_plain_s": round(p, 2),
                      "wall_rrd_s": round(r, 2), "ratio": round(statistics.median(ratios), 3),
                      "pair_ratios": [round(x, 3) for x in ratios], "target": 1.3,
                      "cpu_ratio": round(statistics.median(
                          [b / a for a, b in zip(cpu_plain, cpu_recorded, strict=True)]), 3),
                      "logging_s": round(statistics.median(logging), 2),
                      "logging_ratio": round(1 + statistics.median(logging) / p, 3),
                      "worker_s": round(statistics.median(worker), 2),
                      "rrd_mb": round(size_mb, 1), "frames": m["frames"], "decisions": m["decisions"],
                      "distance_m": m["distance_m"], "coverage_pct": m["coverage_pct"]}))


if __name__ == "__main__":
    main()
