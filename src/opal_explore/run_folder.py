"""Writes a mission's run folder atomically: nothing half-written is ever visible at ``out``.

Above the simulator (it draws the top-down picture with ``viz.topdown``): the mission returns a
``MissionResult`` and this writes it down.

    metrics.json     every number of the run (see Mission._result)
    curve.csv        distance_m,time_s,coverage_pct: one row per integrated frame
    trajectory.csv   t_s,x,y,z,yaw,state (0 execute, 1 pan, 2 recover): one row per frame
    decisions.jsonl  one JSON object per decision, with its evidence
    map.npz          the final occupancy map (compressed)
    topdown.png      top-down picture in the style of the paper's hardware figure
    config.yaml      the effective configuration
    evidence/        the language-model selectors' queries, one folder each (query-0000, ...):
                     prompt.txt, the images sent (slab.png, frame-frontier-<id>.png), answer.json
"""

from __future__ import annotations

import json
from pathlib import Path

from opal_explore.config import Config, dump_yaml
from opal_explore.io import (
    RunFolder,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    save_map,
    to_jsonable,
    write_csv,
)
from opal_explore.sim.mission import MissionResult
from opal_explore.viz.topdown import topdown_png
from opal_explore.world.scene import Scene


def write_run(out_dir: str | Path, result: MissionResult, scene: Scene, cfg: Config) -> Path:
    """Stage every file of the run, then move the folder into place in one rename."""
    out = Path(out_dir)
    with RunFolder(out) as stage:
        stage = Path(stage)
        atomic_write_json(stage / "metrics.json", result.metrics.to_dict())
        write_csv(stage / "curve.csv", ["distance_m", "time_s", "coverage_pct"],
                  [(f"{d:.4f}", f"{t:.4f}", f"{c:.4f}") for d, t, c in result.curve])
        write_csv(stage / "trajectory.csv", ["t_s", "x", "y", "z", "yaw", "state"],
                  [(f"{r[0]:.4f}", f"{r[1]:.4f}", f"{r[2]:.4f}", f"{r[3]:.4f}", f"{r[4]:.5f}", int(r[5]))
                   for r in result.trajectory])
        lines = "".join(json.dumps(to_jsonable(d), allow_nan=False) + "\n" for d in result.decisions)
        atomic_write_text(stage / "decisions.jsonl", lines)
        save_map(stage / "map.npz", result.omap.grid, result.omap.state, result.omap.logodds)
        traj = result.trajectory
        xyz = traj[:, 1:4]
        m = result.metrics
        topdown_png(
            stage / "topdown.png", result.omap.grid, result.omap.state, xyz, result.pan_positions,
            xyz[0] if len(xyz) else None, xyz[-1] if len(xyz) else None,
            scene.bounds_min, scene.bounds_max,
            title=f"{m.scene} · {m.method} · start {m.start_index} · "
                  f"{m.coverage_pct:.1f}% · {m.distance_m:.1f} m · {m.pans} pans",
        )
        atomic_write_text(stage / "config.yaml", dump_yaml(cfg))
        for folder, files in sorted(result.evidence.items()):
            (stage / "evidence" / folder).mkdir(parents=True, exist_ok=True)
            for name, data in sorted(files.items()):
                atomic_write_bytes(stage / "evidence" / folder / name, data)
    return out
