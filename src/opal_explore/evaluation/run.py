"""One run from names and numbers: the entry point of ``opal explore`` and of every sweep.

A scene name, a method and settings become a mission (the warm-up first, so that nothing
compiles inside its clock), its metrics get the warm-up's ``compile_s`` and the field's volume
figures (:mod:`evaluation.metrics`), and its run folder is written (``run_folder.write_run``).
It sits in evaluation, above the simulator, the warm-up and the run-folder writer it calls
(docs/architecture.md, "Floors")."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from opal_explore import warmup
from opal_explore.config import Config
from opal_explore.evaluation.metrics import explored_volume_m3, volume_rate_m3ps
from opal_explore.io import check_writable
from opal_explore.observable import compute_observable
from opal_explore.planning.tsp import require_solver
from opal_explore.run_folder import write_run
from opal_explore.sim.mission import Mission, MissionObserver, MissionResult
from opal_explore.strategies.registry import make_strategy
from opal_explore.world import load_scene
from opal_explore.world.scene import Scene
from opal_explore.world.starts import resolve_start


def explore(scene: Scene | str | Path, method: str, cfg: Config, *, start_index: int | None = None,
            start_xyz=None, seed: int = 0, out: str | Path | None = None,
            progress: Callable[[float, float, float], None] | None = None,
            observer: MissionObserver | None = None, selector: str | None = None,
            say: Callable[[str], None] | None = None) -> MissionResult:
    """Fly one mission; write its run folder when ``out`` is given. Bad input: OpalInputError.
    ``observer`` watches the mission (frames, pans, decisions), e.g. a viz.rerun_log logger.
    ``selector`` (``module:Class`` or an entry point) replaces OPAL-NF/NFP's local selector; a
    model method's client is opened and checked before the scene loads (``say`` gets notes)."""
    strategy = make_strategy(method, selector=selector)  # before the scene: a typo fails at once
    require_solver(cfg.tsp.solver)  # an optional tour solver's extra: one line before anything runs
    strategy.prepare(cfg, say=say)  # a model client: key, server and extra checked now
    warmup.warm_up(parts=warmup.MISSION_PARTS)  # nothing compiles inside the mission's clock
    if not isinstance(scene, Scene):
        scene = load_scene(scene, resolution_m=cfg.map.resolution_m)
    start, index = resolve_start(scene, cfg.vehicle.body_radius_m, start_index, start_xyz)
    if out is not None:
        check_writable(out)
    compute_observable(scene, cfg, start, say=say)  # the coverage denominator: said when computed
    if getattr(strategy, "reads_ground_truth", False):  # the oracle, by name: plans on the Scene
        strategy.read_ground_truth(scene, cfg, start, say=say)
    mission = Mission(scene=scene, cfg=cfg, strategy=strategy, start_xyz=start, seed=seed,
                      start_index=index, method=strategy.name, progress=progress,
                      observer=observer)
    result = mission.run()
    m = result.metrics
    result.metrics = replace(m, compile_s=round(warmup.take_compile_s(), 3),
                             **field_metrics(m.known_observable_voxels, m.time_elapsed_s, scene.grid.resolution, cfg))
    if out is not None:
        write_run(out, result, scene, cfg)
    return result


def field_metrics(known_observable_voxels: int, time_elapsed_s: float, voxel_size_m: float,
                  cfg: Config) -> dict[str, Any]:
    """What the field's papers report beside coverage (evaluation.metrics): the explored volume
    (known observable voxels × voxel³, m³) and its rate over T_elapsed (m³/s), and the tour
    solver the run was configured with (``tsp.solver``; the strategy summary counts its solves)."""
    volume = explored_volume_m3(known_observable_voxels, voxel_size_m)
    rate = volume_rate_m3ps(volume, float(time_elapsed_s))
    return {"voxel_size_m": voxel_size_m, "explored_volume_m3": round(volume, 4),
            "volume_rate_m3ps": round(rate, 5) if rate == rate else None, "tsp_solver": cfg.tsp.solver}


def explore_metrics(scene: Scene | str | Path, method: str, cfg: Config, **kwargs: Any) -> dict[str, Any]:
    """:func:`explore`, returning only the metrics as metrics.json's mapping (what a sweep stores)."""
    return explore(scene, method, cfg, **kwargs).metrics.to_dict()
