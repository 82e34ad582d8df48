"""The ``opal`` command: explore a scene, list or generate scenes, run sweeps and report on them.

Bad input never ends in a traceback: one line naming the problem on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from opal_explore.errors import OpalInputError, OpalRunError

EXAMPLES = """examples:
  opal explore --scene office-small --method opal-nfp@10 --start 0 --seed 0 --out runs/demo
  opal scenes fetch complex_office
  opal explore --scene complex_office --method opal-nf@global --out runs/co
  opal scenes list
  opal scenes observable leaky-tunnel
  opal scenes generate --kind building --seed 3 --out scenes/b3
  opal bench --scenes office-small --methods opal-nfp@10,nearest --runs 4 --workers 2 --out results/q
  opal bench --experiment radius-sweep --skip-missing --out results/rs
  opal report results/q
  opal explore --scene office-small --method opal-nfp@10 --live        # watch it in rerun
  opal explore --scene office-small --method opal-nfp@10 --rrd run.rrd # save a recording
  opal replay runs/demo --rrd demo.rrd                                  # from a run folder
  opal warmup          # compile the kernels once (make does it at install)
  opal explore --scene office-small --method opal-v@3.5 --llm-provider gemini --llm-model gemini-2.0-flash
  opal explore --scene office-small --method opal-l@3.5 --llm-provider openai \\
               --llm-base-url http://localhost:11434/v1 --llm-model qwen2.5vl --llm-cache runs/llm-cache
  opal explore --scene office-small --method opal-nfp@10 --selector mypkg.mine:MySelector
"""

METHODS_TEXT = """methods:
  opal-nfp@R   OPAL: lowest planner cost in the reachable vicinity V after a 360-degree pan at
               branch points (|V| > 1); R = vicinity radius r_v in metres, or 'global'
  opal-nf@R    the same rule without the pan
  opal-v@R     after the pan a vision-language model chooses: map slab + pan frames + metadata
  opal-of@R    the same with the pan frames + metadata (no slab)
  opal-l@R     a language model chooses from the metadata only (coordinates, cost, alignment)
               (model methods: the --llm-* flags; an unusable answer falls back to NFP's choice)
  nearest      nearest frontier anywhere (= opal-nf@global)
  fuel         FUEL-style: LKH tour over every cluster's best viewpoint, local refinement,
               tour re-planned every fuel.replan_period_s of flight
  falcon       FALCON-style: coverage tour (LKH) over <= 5 m cells split into connected zones,
               frontiers ordered inside the first zone
  eden         EDEN-style: a topological graph routes between frontier regions; the local layer
               scores exp(-lambda t), t with a turn cost; re-decided every 1.25 s of flight
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="opal", description="OPAL aerial exploration in simulation: explore scenes with OPAL "
        "and baselines in one shared geometric stack.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    from opal_explore import __version__

    p.add_argument("--version", action="version", version=f"opal {__version__} (opal_explore)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    e = sub.add_parser(
        "explore", help="fly one exploration mission and write its run folder",
        description="Fly one mission: a simulated drone with a 5 m depth camera explores an unknown "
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
    e.add_argument("--profile", default="falcon-sim", help="settings profile: falcon-sim, falcon-real")
    e.add_argument("--config", default=None, help="YAML file with settings overrides")
    e.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting, e.g. --set vehicle.v_max_mps=1.5 (repeatable)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument("--selector", default=None, metavar="MODULE:CLASS",
                   help="your own local selector for opal-nf@R / opal-nfp@R: module:Class, or the name of "
                   "an entry point in the group opal_explore.selectors (docs/selectors.md)")
    add_llm_args(e)
    _watch_args(e)
    e.add_argument("--log-every", type=int, default=10, metavar="N",
                   help="log the map, frontiers, depth and RGB every N frames (default: %(default)s)")
    e.add_argument("--ground-truth", action="store_true", help="log the ground-truth scene too")
    e.add_argument("--no-rgb", action="store_true", help="do not render and log RGB frames")

    rp = sub.add_parser(
        "replay", help="a rerun recording or live view of a finished run folder",
        description="Rebuild a rerun recording from a run folder (trajectory, coverage, pans, "
        "decisions with their frontiers, candidates, choice and planned path, final map) without "
        "simulating again; depth and RGB frames are rendered again from the run's scene at the "
        "recorded poses. Needs the extra [viz].")
    rp.add_argument("folder", help="a run folder written by opal explore")
    _watch_args(rp)
    rp.add_argument("--log-every", type=int, default=10, metavar="N",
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

    s = sub.add_parser("scenes", help="list scenes, fetch the benchmark scenes, or generate a procedural building")
    ssub = s.add_subparsers(dest="scenes_command", metavar="SUBCOMMAND")
    ssub.required = True
    ssub.add_parser("list", help="the built-in scenes and the benchmark scenes (fetched or not)")
    fe = ssub.add_parser(
        "fetch", help="download benchmark scenes into the user cache (sha256-checked), or import copies",
        description="Download the public benchmark scenes (FALCON, FUEL, habitat-sim) from their "
        "authors' repositories at pinned commits into the user cache, check each file's sha256 and "
        "write its scene YAML; then 'opal explore --scene NAME' finds them. The files are not "
        "redistributed with opal_explore. OPAL_SCENE_MIRROR=URL replaces https://raw.githubusercontent.com "
        "(same OWNER/REPO/COMMIT/PATH layout).")
    fe.add_argument("names", nargs="+", metavar="NAME", help="benchmark scene names (see 'opal scenes list'), or all")
    fe.add_argument("--from", dest="from_dir", metavar="DIR", default=None,
                    help="import copies you already have from DIR (looked up by file name, sha256-checked) "
                    "instead of downloading; with 'all', the files DIR lacks are skipped")
    ob = ssub.add_parser("observable", help="the scene's observable set: size, how it was computed, "
                         "how long it took, and a top-down picture per storey beside its cache")
    ob.add_argument("scene", help="built-in scene name, scene YAML, or mesh/point-cloud file")
    ob.add_argument("--start", type=int, default=0, help="start index (default: %(default)s)")
    ob.add_argument("--profile", default="falcon-sim", help="settings profile (default: %(default)s)")
    ob.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    gen = ssub.add_parser("generate", help="write a seeded procedural building (mesh + scene YAML)")
    gen.add_argument("--kind", default="building", choices=["building"], help="generator (default: building)")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--size", default="20x16", help="footprint WxD in metres (default: %(default)s)")
    gen.add_argument("--storeys", type=int, default=1, choices=[1, 2])
    gen.add_argument("--connector", default="stairwell", choices=["stairwell", "atrium"],
                     help="how two storeys are joined (default: %(default)s)")
    gen.add_argument("--format", default="ply", choices=["ply", "glb"], help="mesh format (default: %(default)s)")
    gen.add_argument("--out", required=True, help="folder to write the mesh and scene YAML into")

    from opal_explore.evaluation import BENCH_EPILOG

    b = sub.add_parser(
        "bench", help="run a sweep (scenes x methods x runs) into a resumable result store",
        description="Run the paper's evaluation: every method on every scene, run r from the "
        "scene's start r mod 25 with seed r. Rerunning the same command resumes; adding scenes, "
        "methods or runs extends the sweep. Writes OUT/sweep.json, OUT/runs/<scene>/<method>/<run>/ "
        "and OUT/results.csv.",
        epilog=BENCH_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("--experiment", help="built-in experiment name or an experiment YAML file")
    b.add_argument("--scenes", help="comma-separated scenes (built-in names or files); overrides the experiment's")
    b.add_argument("--methods", help="comma-separated methods; overrides the experiment's")
    b.add_argument("--runs", type=int, help="runs per scene and method (default: the experiment's, else 1)")
    b.add_argument("--out", required=True, help="result folder (created, or resumed)")
    b.add_argument("--workers", type=int, default=None, help="parallel runs (default: the number of cores)")
    b.add_argument("--backend", default="process", choices=["process", "ray"],
                   help="local process pool or Ray (default: %(default)s)")
    b.add_argument("--address", default=None, help="Ray cluster address, e.g. 'auto' (default: a local instance)")
    b.add_argument("--skip-missing", action="store_true",
                   help="run the methods that exist and leave out those that do not (yet)")
    b.add_argument("--retry-failed", action="store_true", help="rerun the runs recorded as failed")
    b.add_argument("--time-limit-s", type=float, default=3600.0,
                   help="wall time one run may take before it is stopped and recorded as failed; 0: none "
                   "(default: %(default)g)")
    b.add_argument("--reference", default=None, help="reference method of the report (default: the experiment's)")
    b.add_argument("--profile", default=None, help="settings profile (default: the experiment's, else falcon-sim)")
    b.add_argument("--config", default=None, help="YAML file with settings overrides")
    b.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting for every run (repeatable)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_llm_args(b, bench=True)

    sub.add_parser(
        "warmup", help="compile every kernel now (done once per machine and version; make runs it)",
        description="Compile the numba kernels of every mission into the user cache folder, two "
        "processes at once. opal explore and opal bench do this themselves before their first "
        "mission; run it at install time so that the first mission starts at once.")

    r = sub.add_parser(
        "report", help="tables and figures of a sweep (paper Table I, Figs. 5-6)",
        description="Write the per-map table (markdown, CSV, LaTeX), a per-map summary and the "
        "figures (grouped bars relative to the reference, coverage-distance curves per map) of a "
        "sweep into OUT/report/. Can be run at any time, also while the sweep runs.")
    r.add_argument("folder", help="the sweep's result folder (opal bench --out)")
    r.add_argument("--reference", default=None, help="method the gains are against (default: the sweep's)")
    r.add_argument("--out", default=None, help="report folder (default: FOLDER/report)")
    r.add_argument("--no-figures", action="store_true", help="tables only")
    r.add_argument("--panels", action="store_true",
                   help="also write each bar panel of bars.png as its own figure, bars_<metric>.png")
    return p


LLM_FLAGS = {  # flag -> setting of config.LlmConfig
    "llm_provider": "provider", "llm_model": "model", "llm_base_url": "base_url",
    "llm_api_key_env": "api_key_env", "llm_timeout_s": "timeout_s", "llm_retries": "retries",
    "llm_temperature": "temperature", "llm_cache": "cache_dir", "llm_on_error": "on_error",
}


def add_llm_args(p: argparse.ArgumentParser, bench: bool = False) -> None:
    """The language-model selectors' flags (opal-v/of/l@R); each sets one llm.* setting."""
    g = p.add_argument_group("language-model selectors (opal-v@R, opal-of@R, opal-l@R; extra [llm])")
    g.add_argument("--llm-provider", choices=["gemini", "openai"], default=None,
                   help="gemini (google-genai) or openai (any OpenAI-compatible server) (default: gemini)")
    g.add_argument("--llm-model", default=None, help="model name (default: gemini-2.0-flash)")
    g.add_argument("--llm-base-url", default=None,
                   help="the server, e.g. http://localhost:11434/v1 for Ollama (default: the provider's)")
    g.add_argument("--llm-api-key-env", default=None, metavar="VAR",
                   help="environment variable holding the API key (default: GEMINI_API_KEY / OPENAI_API_KEY; "
                   "none needed for a --llm-base-url server when not given)")
    g.add_argument("--llm-timeout-s", type=float, default=None, help="one request's time limit (default: 30)")
    g.add_argument("--llm-retries", type=int, default=None, help="retries after HTTP 429/5xx (default: 3)")
    g.add_argument("--llm-temperature", type=float, default=None, help="sampling temperature (default: 0)")
    g.add_argument("--llm-cache", default=None, metavar="DIR",
                   help="answer cache: a rerun against it sends no request"
                   + (" (default: OUT/llm-cache, shared by every model method)" if bench else " (default: none)"))
    g.add_argument("--llm-on-error", choices=["fallback", "fail"], default=None,
                   help="an unusable answer falls back to the NFP choice (recorded), or fails the run "
                   "(default: fallback)")


def llm_sets(args: argparse.Namespace) -> list[str]:
    """The --llm-* flags given, as --set items (section llm)."""
    out = []
    for flag, key in LLM_FLAGS.items():
        value = getattr(args, flag, None)
        if value is None:
            continue
        if key == "cache_dir":
            value = str(Path(value).expanduser().resolve())  # workers may run elsewhere
        out.append(f"llm.{key}={value}")
    return out


def _watch_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", action="store_true", help="watch in rerun: open or join a viewer (extra [viz])")
    p.add_argument("--web", action="store_true",
                   help="with --live: serve rerun's web viewer (http://localhost:PORT) instead of a native one")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port (default: %(default)s)")
    p.add_argument("--grpc-port", type=int, default=9876,
                   help="port of the viewer (--live) or of the recording's server (--web) (default: %(default)s)")
    p.add_argument("--rrd", default=None, metavar="FILE", help="save a rerun recording (.rrd) (extra [viz])")


def _open_watch(args: argparse.Namespace, name: str):
    """The rerun stream the flags ask for, or None; fails at once when rerun is missing."""
    if not (args.live or args.web or args.rrd):
        return None
    from opal_explore.viz.rerun_log import open_stream, web_viewer_url

    if args.log_every < 1:
        raise OpalInputError(f"--log-every {args.log_every}: must be 1 or more")
    for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if not 0 < port < 65536:
            raise OpalInputError(f"{flag} {port}: not a port (1-65535)")
    if (args.live and not args.web and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        _say("no display for rerun's viewer here: --live --web serves the web viewer instead")
    rec = open_stream(rrd=args.rrd, live=args.live, web=args.web, web_port=args.web_port,
                      grpc_port=args.grpc_port, name=name)
    if args.web:
        _say(f"rerun web viewer: open {web_viewer_url(args.web_port, args.grpc_port)} (Ctrl-C to stop)")
    return rec


def _wait_web(args: argparse.Namespace, rec) -> None:
    """The web viewer is served from this process: keep it up until Ctrl-C, then leave at once.
    (rerun's shutdown at exit waits for the viewers connected to its gRPC server and would hang
    here; the run folder is written, an --rrd is flushed, the served recording lives in memory.)"""
    if args.web:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            rec.flush()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)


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
    rec = _open_watch(args, folder.name)
    counts = replay_run(folder, rec, log_every=args.log_every, scene=scene, rgb=not args.no_rgb,
                        resense=args.resense)
    print(f"replayed {folder}: {counts['frames']} frames, {counts['decisions']} decisions, "
          f"{counts['pans']} pans, {counts['depth_frames']} depth and {counts['rgb_frames']} RGB frames"
          + (f"; sensed {counts['resensed_frames']} frames again, final map differing from the "
             f"run's in {counts['resensed_voxels_differing']} voxel(s)" if args.resense else "")
          + (f" -> {args.rrd}" if args.rrd else ""))
    rec.disconnect() if not args.web else _wait_web(args, rec)
    return 0


def _replay_scene(folder: Path, spec: str | None):
    """The scene to render a replay's frames from: ``spec``, else the built-in the run names;
    None (with a note) when the run's scene is no built-in and none was given."""
    import json

    from opal_explore.compiled import warm_up
    from opal_explore.config import make_config
    from opal_explore.world import load_scene
    from opal_explore.world.builtin import BUILTINS
    from opal_explore.world.registry import fetched_yaml

    if spec is None:
        try:
            spec = str(json.loads((folder / "metrics.json").read_text()).get("scene", ""))
        except (OSError, ValueError) as exc:
            raise OpalInputError(f"{folder}/metrics.json: cannot read it ({exc})") from exc
        if spec not in BUILTINS and fetched_yaml(spec) is None:
            _say(f"scene {spec!r} is neither a built-in nor a fetched benchmark scene: no depth/RGB "
                 "frames (give --scene FILE)")
            return None
    cfg_path = folder / "config.yaml"
    cfg = make_config(yaml_path=cfg_path) if cfg_path.exists() else make_config()
    warm_up(say=_say)
    return load_scene(spec, resolution_m=cfg.map.resolution_m)


def _say(line: str) -> None:
    print(f"opal: {line}", file=sys.stderr, flush=True)


def _parse_xyz(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError as exc:
        raise OpalInputError(f"--start-xyz {text!r}: expected three numbers 'x,y,z'") from exc
    if len(vals) != 3:
        raise OpalInputError(f"--start-xyz {text!r}: expected three numbers 'x,y,z'")
    return vals


def cmd_explore(args: argparse.Namespace) -> int:
    import numpy as np

    from opal_explore.compiled import MISSION_PARTS, warm_up
    from opal_explore.config import make_config
    from opal_explore.io import check_writable
    from opal_explore.sim.run import explore
    from opal_explore.strategies.registry import canonical_method, is_model_method, make_strategy
    from opal_explore.world import load_scene

    cfg = make_config(args.profile, args.config, [*args.set, *llm_sets(args)])
    method = make_strategy(args.method, selector=args.selector).name  # a typo fails at once
    if is_model_method(args.method):  # key, server and extra: checked before anything else
        from opal_explore.llm import open_client

        open_client(cfg.llm)  # fails here; its notes come once, from the mission's own client
    if args.live or args.web or args.rrd:
        from opal_explore.viz.rerun_log import require_rerun

        require_rerun()  # a missing extra fails at once too
    warm_up(say=_say, parts=MISSION_PARTS)  # before the scene loads (the voxeliser is a kernel too)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    start_xyz = _parse_xyz(args.start_xyz) if args.start_xyz else None
    start_index = None if start_xyz is not None else args.start
    tag = f"s{start_index}" if start_index is not None else "sxyz"
    out = Path(args.out or f"runs/{scene.name}-{canonical_method(args.method).replace('@', '_')}-{tag}")
    check_writable(out)
    rec = _open_watch(args, f"{scene.name} {method} s{start_index}")
    observer = None
    if rec is not None:
        from opal_explore.viz.rerun_log import RerunLogger

        observer = RerunLogger(rec, log_every=args.log_every, rgb=not args.no_rgb,
                               ground_truth=args.ground_truth)

    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=100.0, desc=f"{scene.name} {method}", mininterval=0.5, leave=True,
                   bar_format="{desc}: {n:5.1f}% coverage |{bar}| {postfix} [{elapsed}]")

    def progress(cov: float, dist: float, t: float) -> None:
        if bar is not None:
            bar.n = round(cov, 1)
            bar.set_postfix_str(f"{dist:6.1f} m, {t:6.1f} s sim", refresh=False)
            bar.update(0)

    def say(line: str) -> None:  # above the bar, which stays at the bottom
        if bar is not None:
            bar.write(f"opal: {line}", file=sys.stderr)
        else:
            _say(line)

    result = explore(scene, args.method, cfg, start_index=start_index, start_xyz=start_xyz, seed=args.seed,
                     out=out, progress=progress, observer=observer, selector=args.selector, say=say)
    if observer is not None:
        observer.close()
    if bar is not None:
        bar.n = round(result.metrics["coverage_pct"], 1)
        bar.refresh()
        bar.close()
    m = result.metrics
    print(f"{m['scene']} · {m['method']} · start {start_index} {np.round(m['start_xyz'], 2).tolist()} · "
          f"seed {m['seed']}")
    print(f"  coverage   {m['coverage_pct']:.1f}% of {m['observable_voxels']} observable voxels")
    print(f"  distance   {m['distance_m']:.1f} m")
    print(f"  time       {m['time_elapsed_s']:.1f} s elapsed = {m['time_exec_s']:.1f} exec + "
          f"{m['time_pan_s']:.1f} pan + {m['time_compute_s']:.2f} compute (onboard {m['time_onboard_s']:.1f} s)")
    if "time_planning_s" in m:
        print(f"  flight     {m['mean_flight_speed_mps']:.2f} m/s mean, {m['stops']} stops "
              f"({m['stops_per_100m']:.1f} per 100 m); planning {m['time_planning_s']:.2f} s, "
              f"{100 * m['planning_in_flight_share']:.0f} % of it in flight ({m['decisions_in_flight']} decisions)")
    print(f"  decisions  {m['decisions']} · branch points {m['branch_points']} · pans {m['pans']} · "
          f"recoveries {m['recoveries']} · collisions {m['collisions']}")
    if "llm_model" in m:
        print(f"  model      {m['llm_provider']} {m['llm_model']} · {m['llm_queries']} queries "
              f"({m['llm_cache_hits']} from the cache) · {m['llm_fallbacks']} fallbacks · "
              f"{m['llm_latency_s']:.1f} s latency · tokens {m['llm_prompt_tokens']} in, "
              f"{m['llm_completion_tokens']} out")
    if m.get("llm_fallback_flag"):  # the run is partly OPAL-NFP: say so
        print(f"  warning    {100 * m['llm_fallback_share']:.0f}% of the model's answers fell back to the "
              f"NFP choice ({m['llm_fallbacks']} of {m['llm_queries']}, above "
              f"{100 * cfg.llm.fallback_flag_share:g}%): reasons in decisions.jsonl selector_info.fallback")
    if m.get("selector_answers_outside_v"):
        print(f"  warning    the selector answered outside V {m['selector_answers_outside_v']} times "
              "(the lowest cost was flown instead; decisions.jsonl selector_fallback)")
    print(f"  finished   {m['finished_reason']} · wall {m['wall_s']:.1f} s"
          + (f" (+ {m['compile_s']:.1f} s loading or compiling kernels)" if m.get("compile_s") else ""))
    print(f"  run folder {out}" + (f" · recording {args.rrd}" if args.rrd else ""))
    if rec is not None:
        rec.disconnect() if not args.web else _wait_web(args, rec)
    return 0


def cmd_scenes_list(args: argparse.Namespace) -> int:
    from opal_explore.world.builtin import describe_builtin
    from opal_explore.world.registry import REGISTRY, fetched_yaml, scenes_dir

    rows = describe_builtin()
    print(f"{'name':<22} {'size (m)':<16} {'storeys':<8} description")
    for r in rows:
        size = "x".join(f"{v:g}" for v in r["size_m"]) if not isinstance(r["size_m"], str) else r["size_m"]
        print(f"{r['name']:<22} {size:<16} {r['storeys']:<8} {r['description']}")
    print(f"\nbenchmark scenes (opal scenes fetch NAME|all; cache {scenes_dir()})")
    print(f"{'name':<22} {'size (m)':<16} {'status':<12} source")
    for e in REGISTRY.values():
        size = "x".join(f"{v:g}" for v in e.size_m())
        status = "fetched" if fetched_yaml(e.name) else "not fetched"
        how = "" if e.downloadable else " (import only: --from DIR)"
        print(f"{e.name:<22} {size:<16} {status:<12} {e.repo}: {e.filename}{how}")
    return 0


def cmd_scenes_fetch(args: argparse.Namespace) -> int:
    from opal_explore.world.registry import fetch_scenes

    fetch_scenes(args.names, from_dir=args.from_dir, say=lambda line: print(line, flush=True))
    return 0


def cmd_scenes_observable(args: argparse.Namespace) -> int:
    from opal_explore.config import make_config
    from opal_explore.sim.run import resolve_start
    from opal_explore.viz.topdown import observable_png
    from opal_explore.world import load_scene
    from opal_explore.world.observable import compute_observable, flood_observable_set

    cfg = make_config(args.profile, sets=args.set)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    start, _ = resolve_start(scene, cfg, args.start)
    t0 = time.perf_counter()
    obs = compute_observable(scene, cfg, start)
    took = time.perf_counter() - t0
    st = obs.settings
    print(f"{scene.name}: {obs.count} observable voxels ({obs.count * scene.grid.resolution ** 3:.1f} m3), "
          f"definition {obs.definition} v{obs.version}")
    print(f"  how       {len(obs.positions)} poses (one per {st['pose_spacing_m']:g} m cube of the "
          f"{int(obs.reachable.sum())} reachable positions with {st['clearance_m']:g} m clearance, "
          f"{st['connectivity']}-connected to start {args.start}), panoramas every {st['ray_step_deg']:g} deg "
          f"within +-{st['vfov_deg'] / 2:g} deg elevation, to {st['max_range_m']:g} m")
    if obs.from_cache:
        print(f"  time      {took:.2f} s (from the cache; computed in {obs.compute_s:.1f} s)")
    else:
        print(f"  time      {took:.1f} s (computed)")
    print(f"  old count {int(flood_observable_set(scene).sum())} (flood6: free space 6-connected to the starts)")
    if obs.path is not None:
        png = obs.path.with_suffix(".png")
        observable_png(png, scene.grid, scene.occupied, obs.mask, obs.reachable, obs.positions,
                       f"{scene.name}: observable set ({obs.definition} v{obs.version}), {obs.count} voxels")
        print(f"  cache     {obs.path}")
        print(f"  picture   {png}")
    else:
        print("  cache     not writable: no picture")
    return 0


def cmd_scenes_generate(args: argparse.Namespace) -> int:
    from opal_explore.world.procedural import generate_building, write_scene

    try:
        w, d = (float(v) for v in args.size.lower().split("x"))
    except ValueError as exc:
        raise OpalInputError(f"--size {args.size!r}: expected WxD in metres, e.g. 20x16") from exc
    if not (w >= 6 and d >= 6):
        raise OpalInputError(f"--size {args.size!r}: each side must be at least 6 m")
    t0 = time.perf_counter()
    spec = generate_building(seed=args.seed, size_m=(w, d), storeys=args.storeys, connector=args.connector)
    path = write_scene(spec, Path(args.out), fmt=args.format)
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "explore":
            return cmd_explore(args)
        if args.command == "scenes":
            return {"list": cmd_scenes_list, "generate": cmd_scenes_generate, "fetch": cmd_scenes_fetch,
                    "observable": cmd_scenes_observable}[args.scenes_command](args)
        if args.command == "bench":
            from opal_explore.evaluation.sweep import cmd_bench

            return cmd_bench(args)
        if args.command == "replay":
            return cmd_replay(args)
        if args.command == "warmup":
            from opal_explore.compiled import main as warmup_main

            return warmup_main()
        if args.command == "report":
            from opal_explore.evaluation.report import cmd_report

            return cmd_report(args)
    except OpalInputError as exc:
        print(f"opal: error: {exc}", file=sys.stderr)
        return 2
    except OpalRunError as exc:
        print(f"opal: run failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("opal: interrupted", file=sys.stderr)
        return 130
    parser.error("unknown command")
    return 2


if __name__ == "__main__":
    sys.exit(main())
