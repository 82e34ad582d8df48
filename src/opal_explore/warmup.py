"""The warm-up: every kernel a mission uses is compiled before any mission clock starts.

Compilation is never the robot's compute. :func:`warm_up` compiles or loads the kernels in parts
(:data:`PARTS`): the cameras' ("sensor": the fused depth sweep into the map, RGB), the mission's
("mission": scene loaders, frontiers, planner, trajectories, observable set and every method's
decisions, through tiny missions with a stand-in sensor) and "extras" (the separate depth and
hit renderers and the map integration of outside depth frames). On a cold cache the first two
compile in two processes at once; then in this process a tiny mission loads them, so that no
mission compiles or loads anything. ``opal warmup`` (run by ``make``) does all parts at install
time; ``opal explore`` and ``opal bench`` do what their missions need before the first one, and
a mission's ``compile_s`` in metrics.json says what it cost there, outside ``T_elapsed``.

It flies tiny missions, so it sits on the top floor beside the CLI; where the kernels are cached
is the bottom floor's (``kernel_cache``, configured when the package is imported).
"""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable

from opal_explore import kernel_cache

DEFAULT_COMPILE_S = 30.0  # the first-run estimate when no warm-up was timed here (20-75 s seen on 2 cores)
WARM_FILE = "warm.json"  # written into a cache folder once every kernel in it is compiled

_state: dict[str, object] = {"loaded": set(), "unreported_s": 0.0}


def expected_compile_s(cold: list[str]) -> float:
    """How long compiling these parts took the last time on this machine (any source version)."""
    key = "+".join(cold)
    latest = (-1.0, DEFAULT_COMPILE_S)
    for p in kernel_cache.cache_folder().parent.glob(f"numba-*/{WARM_FILE}"):
        try:
            latest = max(latest, (p.stat().st_mtime, float(json.loads(p.read_text())["times"][key])))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return latest[1]


# -- the warm-up ---------------------------------------------------------------------------------

def _tiny_scene():
    """A 3.2 x 2.4 x 1.6 m room split by a wall with a doorway, a pillar in one half: small
    enough to explore in a second, with frontiers, a branch point, a pan and a relay."""
    import numpy as np

    from opal_explore.grid import GridSpec
    from opal_explore.world.scene import Scene

    grid = GridSpec.from_bounds([0.0, 0.0, 0.0], [3.2, 2.4, 1.6], 0.1)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[0, :, :] = occ[-1, :, :] = occ[:, 0, :] = occ[:, -1, :] = True
    occ[:, :, 0] = occ[:, :, -1] = True
    occ[16, :, :] = True
    occ[16, 9:15, 1:12] = False  # the doorway
    occ[24:27, 5:8, :] = True  # a pillar
    colors = np.zeros(grid.shape + (3,), dtype=np.uint8)
    colors[occ] = (180, 120, 60)
    return Scene(name="warm-up", grid=grid, occupied=occ, colors=colors,
                 starts=np.array([[0.8, 1.2, 0.8]]), source="builtin:warm-up")


# What the warm-up compiles, in three parts, each run on the tiny scene: "sensor" (the fused depth
# sweep into the map, the RGB camera), "mission" (scene loaders, frontiers, planner, trajectories,
# observable set, every method's decisions) and "extras" (the separate depth and hit renderers and
# the map integration of outside depth frames: tests, benchmarks). A mission needs the first two.
PARTS = ("sensor", "mission", "extras")
MISSION_PARTS = ("sensor", "mission")
# a cold cache's two jobs: the first in a child process, the second in this one, at once
JOBS = (("sensor", "extras"), ("mission",))


def _warm_sensor() -> None:
    """The fused sensor (depth rendered and integrated in one sweep) and the RGB camera (the
    language-model selectors' pan frames, recordings)."""
    from opal_explore.camera import CameraModel
    from opal_explore.config import Config
    from opal_explore.geometry import Pose
    from opal_explore.mapping.occupancy import OccupancyMap
    from opal_explore.sensing import render_rgb
    from opal_explore.sim.sensor import render_into_map

    cfg = Config()
    scene = _tiny_scene()
    cam = CameraModel(cfg.camera)
    omap = OccupancyMap(scene.grid, cfg.map)
    pose = Pose(0.8, 1.2, 0.8, 0.3)
    render_into_map(scene, cam, pose, omap)
    render_rgb(scene, cam, pose)


def _warm_clouds() -> None:
    """The point-cloud loader's kernels (scans, the leaky tunnel)."""
    import numpy as np

    from opal_explore.world import pointcloud

    scene = _tiny_scene()
    pts = np.random.default_rng(0).uniform([0.2, 0.2, 0.2], [3.0, 2.2, 1.4], (200, 3))
    pointcloud.rasterize_points(pts, scene.grid, np.full((200, 3), 90, dtype=np.uint8), spacing_m=0.08)
    pointcloud.rasterize_points(pts, scene.grid, spacing_m=0.08)
    pointcloud._lzf_decompress(np.frombuffer(b"\x02abc", dtype=np.uint8), np.zeros(3, dtype=np.uint8))


def _warm_integration() -> None:
    """The depth and hit renderers and the map integration of a depth frame from elsewhere
    (``OccupancyMap.integrate``)."""
    from opal_explore.camera import CameraModel
    from opal_explore.config import Config
    from opal_explore.geometry import Pose
    from opal_explore.mapping.occupancy import OccupancyMap
    from opal_explore.sensing import render_depth, render_hits

    cfg = Config()
    scene = _tiny_scene()
    cam = CameraModel(cfg.camera)
    omap = OccupancyMap(scene.grid, cfg.map)
    pose = Pose(0.8, 1.2, 0.8, 1.9)
    omap.integrate(cam, pose, render_depth(scene, cam, pose))
    render_hits(scene, cam, pose)


def _warm_mission() -> None:
    """The mesh voxeliser, frontiers, planner, trajectories and every method's decisions: a tiny
    mission per method whose sensor is replaced by a plain copy of the ground truth near the
    drone (this process compiles nothing of the renderer; the next loads it from the cache)."""
    import numpy as np

    from opal_explore.world import voxelize

    scene = _tiny_scene()
    tris = np.array([[[0.2, 0.2, 0.2], [1.0, 0.3, 0.4], [0.5, 1.1, 0.9]]])
    voxelize.voxelize_triangles(tris, scene.grid, np.array([[200, 10, 10, 255]], dtype=np.uint8))
    voxelize.voxelize_triangles(tris, scene.grid)
    _tiny_mission(scene, fake_sensor=True)


def _tiny_mission(scene=None, fake_sensor: bool = False) -> None:
    """Explore the tiny scene with OPAL-NFP (pans, branch points, recovery) and nearest, and,
    with the stand-in sensor (the cold warm-up), with every baseline and the oracle too."""
    import numpy as np

    from opal_explore.config import Config
    from opal_explore.frontiers.kernels import unknown_in_view
    from opal_explore.planning.block_search import block_path_length
    from opal_explore.planning.sight import segment_free
    from opal_explore.sim import mission as mission_mod
    from opal_explore.strategies.registry import BASELINES, make_strategy

    scene = _tiny_scene() if scene is None else scene
    cfg = Config()
    real = mission_mod.render_into_map
    if fake_sensor:
        occ = scene.occupied.reshape(-1)
        centres = scene.grid.center_of(scene.grid.unflat(np.arange(scene.grid.size)))

        def sensor(scene_, camera, pose, omap):
            near = np.flatnonzero(np.linalg.norm(centres - pose.xyz, axis=1) < 1.2)
            return None, omap.set_states(near, np.where(occ[near], 2, 1).astype(np.uint8))

        mission_mod.render_into_map = sensor
    try:
        methods = ("opal-nfp@10", "nearest") + ((*BASELINES, "oracle") if fake_sensor else ())
        for method in methods:
            strategy = make_strategy(method)
            if getattr(strategy, "reads_ground_truth", False):  # the oracle plans on the scene
                strategy.read_ground_truth(scene, cfg, scene.starts[0])
            m = mission_mod.Mission(scene=scene, cfg=cfg, strategy=strategy,
                                    start_xyz=scene.starts[0], seed=0, method=method)
            m.run()
        # the periodic re-plan's line-of-sight test and FALCON's zone-to-zone search round a
        # wall (a tiny mission rarely gets to either)
        segment_free(m.omap, scene.starts[0], scene.starts[0] + 0.2)
        wall = np.ones((3, 3, 1), dtype=bool)
        wall[1, :2, 0] = False
        block_path_length(wall, (0, 0, 0), (2, 0, 0), 1.0)
        # FALCON's z-score cut of its viewpoints (a tiny mission's clusters rarely have two)
        g = scene.grid
        unknown_in_view((m.omap.state, *g.shape, g.origin_array, g.resolution), scene.starts[0][None, :].astype(float),
                        np.zeros(1), np.array([[1.0, 0.0, 0.0]]))
        _warm_sop(cfg)
    finally:
        mission_mod.render_into_map = real


def _warm_sop(cfg) -> None:
    """FALCON's SOP, exact and greedy: a tiny mission's coverage path is too short to need it."""
    from dataclasses import replace

    import numpy as np

    from opal_explore.planning.sop import solve_chain_sop

    first, pair = np.array([1.0, 2.0]), np.array([[0.0, 1.0], [1.0, 0.0]])
    f_chain, seg = np.array([[2.0, 3.0], [1.0, 2.0]]), np.array([1.0])
    for exact in (2, 1):
        solve_chain_sop(first, pair, f_chain, seg, replace(cfg.falcon, sop_exact_max_frontiers=exact))


def _compile_part(name: str) -> None:
    {"sensor": lambda: (_warm_sensor(), _warm_clouds()),  # the point-cloud loader: for balance
     "mission": _warm_mission,
     "extras": _warm_integration}[name]()


def _load_part(name: str) -> None:
    """Bring a compiled part into this process (from the cache), so that no mission loads it."""
    {"sensor": _warm_sensor, "mission": _tiny_mission, "extras": _warm_integration}[name]()


def _run_job(parts: tuple[str, ...]) -> float:
    t0 = time.perf_counter()
    for name in parts:
        _compile_part(name)
    return time.perf_counter() - t0


def _marker() -> dict:
    try:
        data = json.loads((kernel_cache.cache_folder() / WARM_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) and isinstance(data.get("parts"), list) else {}


def is_warm(parts: tuple[str, ...] = PARTS) -> bool:
    """Whether every kernel of ``parts`` is in the cache already (an earlier warm-up did them)."""
    return set(parts) <= set(_marker().get("parts", []))


def warm_up(say: Callable[[str], None] | None = None, jobs: int | None = None,
            parts: tuple[str, ...] = PARTS) -> float:
    """Compile (or load from the cache) every kernel of ``parts`` (default: all; a mission needs
    :data:`MISSION_PARTS`); returns the seconds it took in this process (0.0 when already done
    here). On a cold cache, ``say`` gets one line first ("compiling kernels ...") and the parts
    compile in two processes at once (:data:`JOBS`) when ``jobs`` (default: the CPUs this
    process may use, ``config.usable_cpus``) allows."""
    if "mission" in parts:  # its tiny mission flies the real sensor
        parts = ("sensor", *parts)
    wanted = [p for p in PARTS if p in parts and p not in _state["loaded"]]  # type: ignore[operator]
    if not wanted:
        return 0.0
    t0 = time.perf_counter()
    done = set(_marker().get("parts", []))
    cold = [p for p in wanted if p not in done]
    if say is not None and kernel_cache.CACHE_NOTE is not None:
        say(kernel_cache.CACHE_NOTE)
    if cold:
        if say is not None:
            say(f"compiling kernels (first run on this machine, ~{expected_compile_s(cold):.0f} s; "
                f"cached in {kernel_cache.cache_folder().parent})")
        from opal_explore.config import usable_cpus

        _compile(cold, usable_cpus() if jobs is None else int(jobs), say)
    for name in wanted:
        _load_part(name)
    # what compiling or loading left behind is garbage or here to stay: collect it now, and keep
    # the survivors out of the collector's scans, so that a mission's collections are those of a
    # warm process whether this one compiled or only loaded (the same T_compute either way)
    gc.collect()
    gc.freeze()
    took = time.perf_counter() - t0
    _state["loaded"] = set(_state["loaded"]) | set(wanted)  # type: ignore[arg-type]
    _state["unreported_s"] = float(_state["unreported_s"]) + took  # type: ignore[arg-type]
    if cold and kernel_cache.CACHE_NOTE is None:
        _write_marker(sorted(done | set(cold)), "+".join(cold), took)
        kernel_cache.prune_other_folders()  # a new folder was filled: the oldest others go
    return took


def _write_marker(parts: list[str], key: str, took: float) -> None:
    """warm.json: the parts compiled in this cache folder and what each warm-up took (the next
    first-run message's estimate)."""
    from opal_explore.errors import OpalInputError
    from opal_explore.io import atomic_write_json

    times = dict(_marker().get("times", {}))
    times[key] = round(took, 2)
    try:
        atomic_write_json(kernel_cache.cache_folder() / WARM_FILE, {"parts": parts, "times": times})
    except (OSError, OpalInputError):  # a marker that cannot be kept: the next run warms up again
        pass


def _compile(cold: list[str], jobs: int, say: Callable[[str], None] | None) -> None:
    """Compile the cold parts: the first job in a child process while this one compiles the
    second (when both have work and a child may start: a sweep's workers are daemonic), else
    one after the other here. A child that fails leaves its job to this process."""
    import multiprocessing as mp

    work = [tuple(p for p in job if p in cold) for job in JOBS]
    work = [w for w in work if w]
    if len(work) > 1 and jobs > 1 and kernel_cache.CACHE_NOTE is None and not mp.current_process().daemon:
        from concurrent.futures import ProcessPoolExecutor

        child, mine = work
        pool, future = None, None
        try:
            pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
            future = pool.submit(_run_job, child)
        except Exception as exc:  # noqa: BLE001 - no process could start: compile it all here
            if say is not None:
                say(f"compiling in a second process failed ({type(exc).__name__}): compiling here")
        try:
            _run_job(mine)
            if future is not None:
                try:
                    future.result()
                    return
                except Exception as exc:  # noqa: BLE001 - e.g. no importable __main__ (stdin, REPL)
                    if say is not None:
                        say(f"compiling in a second process failed ({type(exc).__name__}): "
                            f"compiling here")
        finally:
            if pool is not None:
                pool.shutdown()
        _run_job(child)
        return
    for w in work:
        _run_job(w)


def take_compile_s() -> float:
    """The seconds this process spent in :func:`warm_up` that no mission has reported yet (a
    run's ``compile_s``: the first mission of a process carries its warm-up)."""
    took = float(_state["unreported_s"])  # type: ignore[arg-type]
    _state["unreported_s"] = 0.0
    return took
