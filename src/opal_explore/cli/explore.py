"""``opal explore`` (one mission into a run folder, optionally watched in rerun) and ``opal replay``
(a run folder into rerun)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from opal_explore.cli.common import add_llm_args, llm_sets, parse_xyz, say
from opal_explore.cli.watch import add_watch_args, open_watch, wait_web
from opal_explore.config import PROFILES, CameraConfig, Config, ViewConfig
from opal_explore.errors import OpalInputError

if TYPE_CHECKING:
    from opal_explore.sim.mission_metrics import MissionMetrics

METHODS_TEXT = """methods:
  opal-nfp@R   OPAL: lowest planner cost in the reachable vicinity V after a 360-degree pan at
               branch points (|V| > 1); R = vicinity radius r_v in metres, or 'global'
  opal-nf@R    the same rule without the pan
  opal-v@R     after the pan a vision-language model chooses: map slab + pan frames + metadata
  opal-of@R    the same with the pan frames + metadata (no slab)
  opal-l@R     a language model chooses from the metadata only (coordinates, cost, alignment)
               (model methods: the --llm-* flags; an unusable answer falls back to NFP's choice)
  ...+POLICY   after an OPAL name that pans: how it pans at branch points, one of full (the
               360-degree pan), partial, gated, in-flight, gated-partial (opal-nfp@10+partial; default:
               --set opal.pan_policy=..., full; docs/pan-study.md)
  nearest      nearest frontier anywhere (= opal-nf@global)
  fuel         FUEL-style: LKH tour over every cluster's best viewpoint, local refinement,
               tour re-planned every fuel.replan_period_s of flight
  falcon       FALCON-style: coverage tour (LKH) over <= 5 m cells split into connected zones,
               frontiers ordered inside the first zone
  eden         EDEN-style: a topological graph routes between frontier regions; the local layer
               scores exp(-lambda t), t with a turn cost; re-decided every 1.25 s of flight
"""



def add_parsers(sub) -> None:
    """``explore`` and ``replay``, in this order."""
    e = sub.add_parser(
        "explore", help="fly one exploration mission and write its run folder",
        description=f"Fly one mission: a simulated drone with a {CameraConfig.max_range_m:g} m depth camera explores an unknown "
        "scene with the chosen method. Writes OUT/metrics.json, curve.csv, trajectory.csv, "
        "decisions.jsonl, map.npz, topdown.png and config.yaml (atomically).",
        epilog=METHODS_TEXT, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("--scene", required=True,
                   help="built-in scene name (see 'opal scenes list'), a scene YAML, or a mesh/point-cloud file")
    e.add_argument("--method", default="opal-nfp@10", help="exploration method (default: %(default)s)")
    g = e.add_mutually_exclusive_group()
    g.add_argument("--start", type=int, default=0,
                   help="start index: the scene's listed starts first, then seeded samples (default: 0)")
    g.add_argument("--start-xyz", help="explicit start position 'x,y,z' in metres")
    e.add_argument("--seed", type=int, default=0, help="mission seed (initial heading) (default: 0)")
    e.add_argument("--out", default=None, help="run folder to write (default: runs/<scene>-<method>-s<start>)")
    e.add_argument("--profile", default=Config.profile,
                   help=f"settings profile: {', '.join(PROFILES)} (default: %(default)s)")
    e.add_argument("--config", default=None, help="YAML file with settings overrides")
    e.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting, e.g. --set vehicle.v_max_mps=1.5 (repeatable)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument("--selector", default=None, metavar="MODULE:CLASS",
                   help="your own local selector for opal-nf@R / opal-nfp@R: module:Class, or the name of "
                   "an entry point in the group opal_explore.selectors (docs/selectors.md)")
    add_llm_args(e)
    add_watch_args(e)
    e.add_argument("--log-every", type=int, default=ViewConfig.log_every, metavar="N",
                   help="log the map, frontiers, depth and RGB every N frames (default: %(default)s)")
    e.add_argument("--ground-truth", action="store_true", help="log the ground-truth scene too")
    e.add_argument("--no-rgb", action="store_true", help="do not render and log RGB frames")
    e.set_defaults(handler=cmd_explore)

    rp = sub.add_parser(
        "replay", help="a rerun recording or live view of a finished run folder",
        description="Rebuild a rerun recording from a run folder (trajectory, coverage, pans, "
        "decisions with their frontiers, candidates, choice and planned path, final map) without "
        "simulating again; depth and RGB frames are rendered again from the run's scene at the "
        "recorded poses. Needs the extra [viz].")
    rp.add_argument("folder", help="a run folder written by opal explore")
    add_watch_args(rp)
    rp.add_argument("--log-every", type=int, default=ViewConfig.log_every, metavar="N",
                    help="log the trace, depth and RGB every N frames (default: %(default)s)")
    rp.add_argument("--scene", default=None,
                    help="the run's scene, to render depth and RGB frames (default: the scene the "
                    "run folder names, when it is a built-in or a fetched benchmark scene)")
    rp.add_argument("--no-frames", action="store_true", help="no depth and RGB frames (no scene needed)")
    rp.add_argument("--no-rgb", action="store_true", help="depth frames only")
    rp.add_argument("--resense", action="store_true",
                    help="sense every recorded pose again into a fresh map, so that the map grows as "
                    "in flight and each decision shows its map slab (needs the scene; seconds per "
                    "thousand frames)")
    rp.set_defaults(handler=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from opal_explore.viz.rerun_log import replay_run, require_rerun

    require_rerun()
    folder = Path(args.folder)
    if not (folder / "metrics.json").exists():
        raise OpalInputError(f"{folder}: not a run folder (no metrics.json)")
    if not (args.live or args.web or args.rrd):
        raise OpalInputError("opal replay: say where to: --rrd FILE, --live or --live --web")
    if args.resense and args.no_frames:
        raise OpalInputError("opal replay: --resense senses the scene again: not with --no-frames")
    scene = None if args.no_frames else _replay_scene(folder, args.scene)
    if args.resense and scene is None:
        raise OpalInputError(f"opal replay --resense: give the run's scene (--scene FILE) for {folder}")
    rec = open_watch(args, folder.name)
    counts = replay_run(folder, rec, log_every=args.log_every, scene=scene, rgb=not args.no_rgb,
                        resense=args.resense)
    print(f"replayed {folder}: {counts['frames']} frames, {counts['decisions']} decisions, "
          f"{counts['pans']} pans, {counts['depth_frames']} depth and {counts['rgb_frames']} RGB frames"
          + (f"; sensed {counts['resensed_frames']} frames again, final map differing from the "
             f"run's in {counts['resensed_voxels_differing']} voxel(s)" if args.resense else "")
          + (f" -> {args.rrd}" if args.rrd else ""))
    rec.disconnect() if not args.web else wait_web(args, rec)
    return 0


def _replay_scene(folder: Path, spec: str | None):
    """The scene to render a replay's frames from: ``spec``, else the built-in the run names;
    None (with a note) when the run's scene is no built-in and none was given."""
    import json

    from opal_explore.config import make_config
    from opal_explore.warmup import warm_up
    from opal_explore.world import load_scene
    from opal_explore.world.builtin import BUILTINS
    from opal_explore.world.registry import fetched_yaml

    if spec is None:
        try:
            spec = str(json.loads((folder / "metrics.json").read_text()).get("scene", ""))
        except (OSError, ValueError) as exc:
            raise OpalInputError(f"{folder}/metrics.json: cannot read it ({exc})") from exc
        if spec not in BUILTINS and fetched_yaml(spec) is None:
            say(f"scene {spec!r} is neither a built-in nor a fetched benchmark scene: no depth/RGB "
                 "frames (give --scene FILE)")
            return None
    cfg_path = folder / "config.yaml"
    cfg = make_config(yaml_path=cfg_path) if cfg_path.exists() else make_config()
    warm_up(say=say)
    return load_scene(spec, resolution_m=cfg.map.resolution_m)



def cmd_explore(args: argparse.Namespace) -> int:
    from opal_explore.config import make_config, require_rgb_camera
    from opal_explore.evaluation.run import explore
    from opal_explore.io import check_writable
    from opal_explore.strategies.registry import canonical_method, is_model_method, make_strategy
    from opal_explore.warmup import MISSION_PARTS, warm_up
    from opal_explore.world import check_scene_spec, load_scene

    cfg = make_config(args.profile, args.config, [*args.set, *llm_sets(args)])
    strategy = make_strategy(args.method, selector=args.selector)  # a typo fails at once
    method = strategy.name
    if strategy.wants_rgb:  # a selector that reads RGB frames needs a camera on board (before its model)
        require_rgb_camera(cfg, f"{method}'s selector")
    if is_model_method(args.method):  # key, server and extra: checked before anything else
        from opal_explore.llm import open_client

        open_client(cfg.llm)  # fails here; its notes come once, from the mission's own client
    if args.live or args.web or args.rrd:
        from opal_explore.viz.rerun_log import require_rerun

        require_rerun()  # a missing extra fails at once too
    check_scene_spec(args.scene)  # a mistyped scene fails before any kernel compiles
    warm_up(say=say, parts=MISSION_PARTS)  # before the scene loads (the voxeliser is a kernel too)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    start_xyz = parse_xyz(args.start_xyz) if args.start_xyz else None
    start_index = None if start_xyz is not None else args.start
    tag = f"s{start_index}" if start_index is not None else "sxyz"
    out = Path(args.out or f"runs/{scene.name}-{canonical_method(args.method).replace('@', '_')}-{tag}")
    check_writable(out)
    rec = open_watch(args, f"{scene.name} {method} s{start_index}")
    observer = None
    if rec is not None:
        from opal_explore.viz.rerun_log import RerunLogger

        observer = RerunLogger(rec, log_every=args.log_every, rgb=not args.no_rgb,
                               ground_truth=args.ground_truth)
    bar = _ProgressBar(f"{scene.name} {method}", quiet=args.quiet)
    result = explore(scene, args.method, cfg, start_index=start_index, start_xyz=start_xyz, seed=args.seed,
                     out=out, progress=bar.progress, observer=observer, selector=args.selector, say=bar.say)
    if observer is not None:
        observer.close()
    bar.close(result.metrics.coverage_pct)
    _print_summary(result.metrics, cfg, start_index)
    print(f"  run folder {out}" + (f" · recording {args.rrd}" if args.rrd else ""))
    if rec is not None:
        rec.disconnect() if not args.web else wait_web(args, rec)
    return 0


class _ProgressBar:
    """The mission's coverage bar on stderr (none with ``quiet``), and notes written above it."""

    def __init__(self, desc: str, quiet: bool) -> None:
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=100.0, desc=desc, mininterval=0.5, leave=True,
                            bar_format="{desc}: {n:5.1f}% coverage |{bar}| {postfix} [{elapsed}]")

    def progress(self, cov: float, dist: float, t: float) -> None:
        if self.bar is not None:
            self.bar.n = round(cov, 1)
            self.bar.set_postfix_str(f"{dist:6.1f} m, {t:6.1f} s sim", refresh=False)
            self.bar.update(0)

    def say(self, line: str) -> None:
        """A note above the bar, which stays at the bottom."""
        if self.bar is not None:
            self.bar.write(f"opal: {line}", file=sys.stderr)
        else:
            say(line)

    def close(self, coverage_pct: float) -> None:
        if self.bar is not None:
            self.bar.n = round(coverage_pct, 1)
            self.bar.refresh()
            self.bar.close()


def _print_summary(m: MissionMetrics, cfg, start_index: int | None) -> None:
    """What a researcher reads after a mission: coverage, distance, time, decisions, warnings."""
    import numpy as np

    print(f"{m.scene} · {m.method} · start {start_index} {np.round(m.start_xyz, 2).tolist()} · "
          f"seed {m.seed}")
    print(f"  coverage   {m.coverage_pct:.1f}% of {m.observable_voxels} observable voxels")
    print(f"  distance   {m.distance_m:.1f} m")
    print(f"  time       {m.time_elapsed_s:.1f} s elapsed = {m.time_exec_s:.1f} exec + "
          f"{m.time_pan_s:.1f} pan + {m.time_compute_s:.2f} compute (onboard {m.time_onboard_s:.1f} s)")
    print(f"  flight     {m.mean_flight_speed_mps:.2f} m/s mean, {m.stops} stops "
          f"({m.stops_per_100m:.1f} per 100 m); planning {m.time_planning_s:.2f} s, "
          f"{100 * m.planning_in_flight_share:.0f} % of it in flight ({m.decisions_in_flight} decisions)")
    print(f"  decisions  {m.decisions} · branch points {m.branch_points} · pans {m.pans} · "
          f"recoveries {m.recoveries} · collisions {m.collisions}")
    if m.llm_model is not None:
        print(f"  model      {m.llm_provider} {m.llm_model} · {m.llm_queries} queries "
              f"({m.llm_cache_hits} from the cache) · {m.llm_fallbacks} fallbacks · "
              f"{m.llm_latency_s:.1f} s latency · tokens {m.llm_prompt_tokens} in, "
              f"{m.llm_completion_tokens} out")
    if m.llm_fallback_flag:  # the run is partly OPAL-NFP: say so
        print(f"  warning    {100 * m.llm_fallback_share:.0f}% of the model's answers fell back to the "
              f"NFP choice ({m.llm_fallbacks} of {m.llm_queries}, above "
              f"{100 * cfg.llm.fallback_flag_share:g}%): reasons in decisions.jsonl selector_info.fallback")
    if m.selector_answers_outside_v:
        print(f"  warning    the selector answered outside V {m.selector_answers_outside_v} times "
              "(the lowest cost was flown instead; decisions.jsonl selector_fallback)")
    print(f"  finished   {m.finished_reason} · wall {m.wall_s:.1f} s"
          + (f" (+ {m.compile_s:.1f} s loading or compiling kernels)" if m.compile_s else ""))
