"""Ground truth of a mission: scenes from built-in buildings, scene YAMLs, meshes and point clouds.

``load_scene(spec)`` is the one entry point; a strategy never reads a Scene.
"""

from __future__ import annotations

from pathlib import Path

from opal_explore.config import MapConfig, VehicleConfig
from opal_explore.errors import OpalInputError
from opal_explore.world.builtin import BUILTINS, builtin_names, describe_builtin, load_builtin
from opal_explore.world.loaders import (
    SUPPORTED_SUFFIXES,
    YAML_SUFFIXES,
    check_file,
    check_resolution,
    load_file_scene,
    load_yaml_scene,
)
from opal_explore.world.procedural import BuildingSpec, generate_building, write_scene
from opal_explore.world.registry import REGISTRY, fetched_yaml, not_fetched_message
from opal_explore.world.scene import Scene
from opal_explore.world.starts import (
    main_free_region,
    sample_starts,
    scene_starts,
    validate_start,
)

__all__ = [
    "BuildingSpec",
    "Scene",
    "builtin_names",
    "check_scene_spec",
    "describe_builtin",
    "generate_building",
    "load_scene",
    "main_free_region",
    "sample_starts",
    "scene_starts",
    "validate_start",
    "write_scene",
]

# A scene without listed starts samples its start this far from obstacles first, then at the
# planner's and then the body's clearance (small scenes). Part of what the scene is, so not a
# mission setting: a scene loads before, and without, a mission's Config.
SAMPLED_START_CLEARANCE_M = 0.5


def _registry_name(spec: str | Path) -> bool:
    """Does ``spec`` name a benchmark scene? A string in the registry, unless a file of that name
    lies in the working directory (a folder does not hide it: run folders are often named so)."""
    return isinstance(spec, str) and spec in REGISTRY and not Path(spec).is_file()


def check_scene_spec(spec: str | Path) -> None:
    """What :func:`load_scene` checks before it reads anything (OpalInputError, one line): an
    unknown built-in, a benchmark scene not fetched, a file that does not exist. Cheap, so the
    CLI calls it before compiling kernels."""
    text = str(spec)
    name = text[len("builtin:"):] if text.startswith("builtin:") else text
    if isinstance(spec, str) and name in BUILTINS:
        return
    if text.startswith("builtin:"):
        raise OpalInputError(f"unknown built-in scene {name!r} (built-in: {', '.join(builtin_names())})")
    if _registry_name(spec):
        if fetched_yaml(text) is None:
            raise OpalInputError(not_fetched_message(text))
        return
    path = Path(spec).expanduser()
    if path.exists():
        return
    if path.suffix.lower() in SUPPORTED_SUFFIXES:
        check_file(path, "scene YAML" if path.suffix.lower() in YAML_SUFFIXES else "scene file")
    raise OpalInputError(
        f"unknown scene {text!r}: neither a built-in ({', '.join(builtin_names())}), nor a "
        f"benchmark scene ({', '.join(REGISTRY)}: opal scenes fetch NAME), nor an existing "
        f"file ({' '.join(SUPPORTED_SUFFIXES)})")


def load_scene(spec: str | Path, resolution_m: float = MapConfig.resolution_m) -> Scene:
    """A Scene from a built-in name (``office-small``, ``builtin:office-small``), the name of a
    fetched benchmark scene (``complex_office``: ``opal scenes fetch``, world/registry.py), a
    scene YAML, or a mesh / point-cloud file (bounds = its extent, name = its stem).

    Listed starts must lie in the bounds, in the main free region and at least the vehicle's
    body radius (``vehicle.body_radius_m``) from obstacles: scene files may place them closer
    than the planning clearance (complex_office's (0, 0, 1) is 0.14 m from a wall). A scene
    without starts gets one sampled start (seed 0; 0.5 m clearance, less in a scene too small
    for it), so ``scene.starts`` is never empty.
    """
    res = check_resolution(resolution_m)
    check_scene_spec(spec)
    text = str(spec)
    name = text[len("builtin:"):] if text.startswith("builtin:") else text
    if isinstance(spec, str) and name in BUILTINS:
        scene = load_builtin(name, res)
    elif _registry_name(spec):
        yaml_path = fetched_yaml(text)
        assert yaml_path is not None  # check_scene_spec
        scene = load_yaml_scene(yaml_path, res)
    else:
        path = Path(spec).expanduser()
        if path.suffix.lower() in YAML_SUFFIXES:
            scene = load_yaml_scene(path, res)
        else:
            scene = load_file_scene(path, res)
    clearance = VehicleConfig().body_radius_m
    if len(scene.starts):
        for i, start in enumerate(scene.starts):
            try:
                validate_start(scene, start, clearance_m=clearance)
            except OpalInputError as exc:
                raise OpalInputError(f"scene {scene.name}, listed start {i + 1}: {exc}") from exc
    else:
        for i, need in enumerate((SAMPLED_START_CLEARANCE_M, MapConfig().clearance_m, clearance)):  # small scenes: relax
            try:
                scene.starts = sample_starts(scene, 1, seed=0, clearance_m=need)
                break
            except OpalInputError:
                if i == 2:
                    raise
    return scene
