"""``opal scenes``: list the scenes, fetch the benchmark scenes, a scene's observable set, a
procedural building."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from opal_explore.config import Config
from opal_explore.errors import OpalInputError


def add_parser(sub) -> None:
    s = sub.add_parser("scenes", help="list scenes, fetch the benchmark scenes, or generate a procedural building")
    ssub = s.add_subparsers(dest="scenes_command", metavar="SUBCOMMAND")
    ssub.required = True
    li = ssub.add_parser("list", help="the built-in scenes and the benchmark scenes (fetched or not)")
    li.set_defaults(handler=cmd_scenes_list)
    fe = ssub.add_parser(
        "fetch", help="download benchmark scenes into the user cache (sha256-checked), or import copies",
        description="Download the public benchmark scenes (FALCON, FUEL, habitat-sim) from their "
        "authors' repositories at pinned commits into the user cache, check each file's sha256 and "
        "write its scene YAML; then 'opal explore --scene NAME' finds them. The files are not "
        "redistributed with opal_explore. OPAL_SCENE_MIRROR=URL replaces https://raw.githubusercontent.com "
        "(same OWNER/REPO/COMMIT/PATH layout).")
    fe.set_defaults(handler=cmd_scenes_fetch)
    fe.add_argument("names", nargs="+", metavar="NAME", help="benchmark scene names (see 'opal scenes list'), or all")
    fe.add_argument("--from", dest="from_dir", metavar="DIR", default=None,
                    help="import copies you already have from DIR (looked up by file name, sha256-checked) "
                    "instead of downloading; with 'all', the files DIR lacks are skipped")
    ob = ssub.add_parser("observable", help="the scene's observable set: size, how it was computed, "
                         "how long it took, and a top-down picture per storey beside its cache")
    ob.set_defaults(handler=cmd_scenes_observable)
    ob.add_argument("scene", help="built-in scene name, scene YAML, or mesh/point-cloud file")
    ob.add_argument("--start", type=int, default=0, help="start index (default: %(default)s)")
    ob.add_argument("--profile", default=Config.profile, help="settings profile (default: %(default)s)")
    ob.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    gen = ssub.add_parser("generate", help="write a seeded procedural building (mesh + scene YAML)")
    gen.set_defaults(handler=cmd_scenes_generate)
    gen.add_argument("--kind", default="building", choices=["building"], help="generator (default: building)")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--size", default="20x16", help="footprint WxD in metres (default: %(default)s)")
    gen.add_argument("--storeys", type=int, default=1, choices=[1, 2])
    gen.add_argument("--connector", default="stairwell", choices=["stairwell", "atrium"],
                     help="how two storeys are joined (default: %(default)s)")
    gen.add_argument("--format", default="ply", choices=["ply", "glb"], help="mesh format (default: %(default)s)")
    gen.add_argument("--out", required=True, help="folder to write the mesh and scene YAML into")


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
    from opal_explore.observable import compute_observable, flood_observable_set
    from opal_explore.viz.topdown import observable_png
    from opal_explore.world import load_scene
    from opal_explore.world.starts import resolve_start

    cfg = make_config(args.profile, sets=args.set)
    scene = load_scene(args.scene, resolution_m=cfg.map.resolution_m)
    start, _ = resolve_start(scene, cfg.vehicle.body_radius_m, args.start)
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
    from opal_explore.world.procedural import MIN_SIDE_M, generate_building, write_scene

    try:
        w, d = (float(v) for v in args.size.lower().split("x"))
    except ValueError as exc:
        raise OpalInputError(f"--size {args.size!r}: expected WxD in metres, e.g. 20x16") from exc
    if not (w >= MIN_SIDE_M and d >= MIN_SIDE_M):
        raise OpalInputError(f"--size {args.size!r}: each side must be at least {MIN_SIDE_M:g} m")
    t0 = time.perf_counter()
    spec = generate_building(seed=args.seed, size_m=(w, d), storeys=args.storeys, connector=args.connector)
    path = write_scene(spec, Path(args.out), fmt=args.format)
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return 0
