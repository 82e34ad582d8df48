"""What a rerun recording costs: the mission's wall time with and without ``--rrd``.

    .venv/bin/python benchmarks/live.py [--scene office-small] [--method opal-nfp@10] [--runs 2]
                                        [--log-every 10] [--set sim.max_distance_m=30]

Prints one JSON line: median mission wall time (s) without and with the recording (the logger's
final flush included), their ratio (target <= 1.3), the .rrd size and the numbers of frames and
decisions, and the time spent in the logger itself (``logging_ratio`` = 1 + logging / plain:
the part that does not depend on how busy the machine is). The runs alternate (plain, recorded, plain, ...) so that a loaded machine hits both.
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
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()

    from opal_explore import compiled
    from opal_explore.config import make_config
    from opal_explore.sim.run import explore
    from opal_explore.viz.rerun_log import RerunLogger, open_stream
    from opal_explore.world import load_scene

    compiled.warm_up()
    cfg = make_config(sets=args.set)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    plain: list[float] = []
    recorded: list[float] = []
    logging: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "run.rrd"
        for _ in range(args.runs):
            m = explore(scene, args.method, cfg).metrics
            plain.append(m["wall_s"])
            observer = RerunLogger(open_stream(rrd=rrd), log_every=args.log_every)
            m = explore(scene, args.method, cfg, observer=observer).metrics
            c0 = time.perf_counter()
            observer.close()
            observer.rec.disconnect()
            # the mission's own wall time plus the logger's final state and flush
            recorded.append(m["wall_s"] + (time.perf_counter() - c0))
            logging.append(observer.wall_s + (time.perf_counter() - c0))
            size_mb = rrd.stat().st_size / 1e6
    p, r = statistics.median(plain), statistics.median(recorded)
    print(json.dumps({"scene": args.scene, "method": args.method, "runs": args.runs,
                      "log_every": args.log_every, "wall_plain_s": round(p, 2),
                      "wall_rrd_s": round(r, 2), "ratio": round(r / p, 3), "target": 1.3,
                      "logging_s": round(statistics.median(logging), 2),
                      "logging_ratio": round(1 + statistics.median(logging) / p, 3),
                      "rrd_mb": round(size_mb, 1), "frames": m["frames"], "decisions": m["decisions"],
                      "distance_m": m["distance_m"], "coverage_pct": m["coverage_pct"]}))


if __name__ == "__main__":
    main()
