"""Readers for scene YAMLs, meshes (.stl .obj .ply .glb) and point clouds (.pcd, .ply without faces).

Every reader checks its input and raises :class:`OpalInputError` with one line naming the file
and the problem. Voxelised results go through the user cache (:mod:`opal_explore.world.cache`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from opal_explore.config import MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.world.cache import VoxelEntry, cache_key, file_sha256, load_entry, save_entry
from opal_explore.world.pointcloud import RASTER_VERSION, rasterize_points, read_pcd
from opal_explore.world.scene import Scene
from opal_explore.world.voxelize import voxelize_triangles

if TYPE_CHECKING:
    import trimesh  # imported where a mesh is read: it takes half a second to import

YAML_SUFFIXES = (".yaml", ".yml")
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb")
POINT_SUFFIXES = (".pcd", ".ply")
SUPPORTED_SUFFIXES = (".yaml", ".yml", ".stl", ".obj", ".ply", ".glb", ".pcd")
DEFAULT_GRAY = (180, 180, 180)  # colour of uncoloured parts of an otherwise coloured mesh


@dataclass
class SceneDescription:
    """The content of a scene YAML (format: docs/scenes.md), checked."""

    name: str
    source: Path  # absolute
    world_from_source: np.ndarray  # (4, 4)
    bounds_min: np.ndarray  # (3,)
    bounds_max: np.ndarray  # (3,)
    starts: np.ndarray | None  # (K, 3) or None when the YAML lists none


@dataclass
class Geometry:
    """Triangles (T, 3, 3) or points (N, 3) in the world frame, with optional colours."""

    triangles: np.ndarray | None = None
    face_colors: np.ndarray | None = None  # uint8 (T, 3)
    points: np.ndarray | None = None
    point_colors: np.ndarray | None = None  # uint8 (N, 3)

    @property
    def vertices(self) -> np.ndarray:
        return self.points if self.points is not None else self.triangles.reshape(-1, 3)


# ----------------------------------------------------------------------------- YAML

def check_file(path: Path, what: str = "scene file") -> None:
    """Raise when the file is missing, not a file, unreadable or of an unsupported format."""
    if not path.exists():
        raise OpalInputError(f"{what} {path} does not exist")
    if not path.is_file():
        raise OpalInputError(f"{what} {path} is not a file")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise OpalInputError(f"{what} {path}: unsupported format {suffix or '(no suffix)'!r} "
                             f"(supported: {' '.join(SUPPORTED_SUFFIXES)})")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as exc:
        raise OpalInputError(f"{what} {path} cannot be read: {exc.strerror or exc}") from exc


def _numbers(value: Any, n: int, key: str, where: str) -> np.ndarray:
    ok = isinstance(value, (list, tuple)) and len(value) == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok:
        raise OpalInputError(f"{where}: key {key!r} must be a list of {n} numbers, got {value!r}")
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise OpalInputError(f"{where}: key {key!r} must hold finite numbers, got {value!r}")
    return arr


def read_scene_yaml(path: str | Path) -> SceneDescription:
    """Parse and check a scene YAML: name, source, world_from_source, bounds, optional starts."""
    path = Path(path)
    check_file(path, "scene YAML")
    where = f"scene YAML {path}"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise OpalInputError(f"{where} cannot be read: {exc.strerror or exc}") from exc
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise OpalInputError(f"{where}: not valid YAML ({first})") from exc
    if not isinstance(data, dict):
        raise OpalInputError(f"{where}: expected a mapping with keys name, source, world_from_source, bounds")
    for key in ("name", "source", "world_from_source", "bounds"):
        if key not in data:
            raise OpalInputError(f"{where}: missing key {key!r}")
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise OpalInputError(f"{where}: key 'name' must be a non-empty string, got {name!r}")
    src = data["source"]
    if not isinstance(src, str) or not src.strip():
        raise OpalInputError(f"{where}: key 'source' must be a file name, got {src!r}")
    source = (path.parent / src).resolve()
    tf = data["world_from_source"]
    if not (isinstance(tf, (list, tuple)) and len(tf) == 4):
        raise OpalInputError(f"{where}: key 'world_from_source' must be a 4x4 matrix (4 rows of 4 numbers)")
    world_from_source = np.stack([_numbers(r, 4, "world_from_source", where) for r in tf])
    if not np.allclose(world_from_source[3], [0, 0, 0, 1]):
        raise OpalInputError(f"{where}: key 'world_from_source' must have last row [0, 0, 0, 1]")
    if abs(np.linalg.det(world_from_source[:3, :3])) < 1e-12:
        raise OpalInputError(f"{where}: key 'world_from_source' is singular")
    bounds = data["bounds"]
    if not isinstance(bounds, dict):
        raise OpalInputError(f"{where}: key 'bounds' must be a mapping with 'min' and 'max'")
    for key in ("min", "max"):
        if key not in bounds:
            raise OpalInputError(f"{where}: missing key 'bounds.{key}'")
    bmin = _numbers(bounds["min"], 3, "bounds.min", where)
    bmax = _numbers(bounds["max"], 3, "bounds.max", where)
    check_bounds(bmin, bmax, where)
    starts = None
    if data.get("starts") is not None:
        raw = data["starts"]
        if not isinstance(raw, (list, tuple)):
            raise OpalInputError(f"{where}: key 'starts' must be a list of [x, y, z], got {raw!r}")
        starts = np.stack([_numbers(s, 3, "starts", where) for s in raw]) if raw else None
    return SceneDescription(name.strip(), source, world_from_source, bmin, bmax, starts)


def check_bounds(bmin: np.ndarray, bmax: np.ndarray, where: str) -> None:
    if np.any(bmin >= bmax):
        raise OpalInputError(f"{where}: bounds min {bmin.tolist()} must be below max {bmax.tolist()} "
                             "on every axis")


# ----------------------------------------------------------------------------- geometry

def _face_colors(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """Per-face uint8 RGB from face, vertex or texture/material colours, None without any."""
    vis = mesh.visual
    n = len(mesh.faces)
    try:
        if vis.kind == "face":
            return np.asarray(vis.face_colors, dtype=np.uint8)[:, :3]
        if vis.kind == "vertex":
            vc = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3]
            return np.rint(vc[mesh.faces].mean(axis=1)).astype(np.uint8)
        if vis.kind == "texture":
            vc = np.asarray(vis.to_color().vertex_colors, dtype=np.float64)
            if vc.ndim == 1:  # one material colour for the whole mesh
                return np.tile(vc[:3].astype(np.uint8), (n, 1))
            return np.rint(vc[:, :3][mesh.faces].mean(axis=1)).astype(np.uint8)
    except Exception:  # noqa: BLE001 - colours are optional: a broken texture is no colour
        return None
    return None


def _mesh_parts(loaded: Any) -> tuple[list[tuple[trimesh.Trimesh, np.ndarray]], list[Any]]:
    """(mesh, node transform) pairs and point clouds of whatever trimesh returned."""
    import trimesh

    if isinstance(loaded, trimesh.Trimesh):
        return [(loaded, np.eye(4))], []
    if isinstance(loaded, trimesh.PointCloud):
        return [], [(loaded, np.eye(4))]
    meshes, clouds = [], []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry.get(geom_name)
            if isinstance(geom, trimesh.Trimesh):
                meshes.append((geom, np.asarray(transform, dtype=np.float64)))
            elif isinstance(geom, trimesh.PointCloud):
                clouds.append((geom, np.asarray(transform, dtype=np.float64)))
    return meshes, clouds


def _apply(transform: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ transform[:3, :3].T + transform[:3, 3]


def read_geometry(path: Path, world_from_source: np.ndarray) -> Geometry:
    """Triangles or points of a mesh / point-cloud file, in the world frame."""
    suffix = path.suffix.lower()
    where = f"scene file {path}"
    if suffix == ".pcd":
        pts, cols = read_pcd(path)
        return _checked_points(_apply(world_from_source, pts), cols, f"point cloud {path}")
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type=suffix[1:], process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for damaged files
        raise OpalInputError(f"{where} cannot be read as {suffix}: {exc}") from exc
    meshes, clouds = _mesh_parts(loaded)
    meshes = [(m, t) for m, t in meshes if len(m.faces) > 0]
    if not meshes:
        if suffix == ".ply":
            if clouds:
                pts = np.concatenate([_apply(t, np.asarray(c.vertices, float)) for c, t in clouds])
                cols = [c.colors if len(c.colors) == len(c.vertices) else None for c, _ in clouds]
                colors = (np.concatenate([np.asarray(c)[:, :3] for c in cols]).astype(np.uint8)
                          if all(c is not None for c in cols) else None)
            elif isinstance(loaded, trimesh.Trimesh):
                pts = np.asarray(loaded.vertices, float)
                colors = None
            else:
                pts, colors = np.zeros((0, 3)), None
            return _checked_points(_apply(world_from_source, pts), colors, f"point cloud {path}")
        raise OpalInputError(f"mesh {path} has no triangles")
    tris, colors = [], []
    any_color = False
    for mesh, transform in meshes:
        v = _apply(world_from_source @ transform, np.asarray(mesh.vertices, dtype=np.float64))
        tris.append(v[np.asarray(mesh.faces)])
        fc = _face_colors(mesh)
        any_color |= fc is not None
        colors.append(fc if fc is not None else np.tile(np.array(DEFAULT_GRAY, np.uint8),
                                                        (len(mesh.faces), 1)))
    triangles = np.concatenate(tris)
    if not np.all(np.isfinite(triangles)):
        raise OpalInputError(f"mesh {path} has NaN or infinite vertex coordinates")
    return Geometry(triangles=triangles, face_colors=np.concatenate(colors) if any_color else None)


def _checked_points(points: np.ndarray, colors: np.ndarray | None, where: str) -> Geometry:
    if len(points) == 0:
        raise OpalInputError(f"{where} has no points")
    bad = ~np.all(np.isfinite(points), axis=1)
    if bad.any():
        raise OpalInputError(f"{where}: {int(bad.sum())} of {len(points)} points have NaN or "
                             "infinite coordinates (remove them first)")
    if colors is not None and len(colors) != len(points):
        colors = None
    return Geometry(points=points, point_colors=colors)


def voxelize_geometry(geom: Geometry, grid: GridSpec, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Occupancy and colours of a geometry on the grid; raises when nothing lies inside it."""
    if geom.triangles is not None:
        occupied, colors = voxelize_triangles(geom.triangles, grid, geom.face_colors)
        if not occupied.any():
            raise OpalInputError(f"{where}: no triangle lies inside the bounds "
                                 f"{grid.origin_array.tolist()} - {grid.upper.tolist()}")
    else:
        occupied, colors = rasterize_points(geom.points, grid, geom.point_colors)
        if not occupied.any():
            raise OpalInputError(f"{where}: no point lies inside the bounds "
                                 f"{grid.origin_array.tolist()} - {grid.upper.tolist()}")
    return occupied, colors


def _check_free(occupied: np.ndarray, where: str) -> None:
    if occupied.all():
        raise OpalInputError(f"{where}: the bounds hold no free space (every voxel is occupied)")


def check_resolution(resolution_m: float) -> float:
    if not (isinstance(resolution_m, (int, float)) and math.isfinite(resolution_m) and resolution_m > 0):
        raise OpalInputError(f"resolution must be a positive number of metres, got {resolution_m!r}")
    return float(resolution_m)


def load_voxels(path: Path, resolution_m: float, world_from_source: np.ndarray | None = None,
                bounds: tuple[np.ndarray, np.ndarray] | None = None,
                where: str | None = None) -> VoxelEntry:
    """Voxelised mesh or point-cloud file (cached); ``bounds=None`` uses the geometry's extent."""
    check_file(path)
    if path.suffix.lower() in YAML_SUFFIXES:
        raise OpalInputError(f"scene file {path}: a scene YAML cannot be the source of another")
    where = where or f"scene file {path}"
    tf = np.eye(4) if world_from_source is None else np.asarray(world_from_source, np.float64)
    try:
        digest = file_sha256(path)
    except OSError as exc:
        raise OpalInputError(f"scene file {path} cannot be read: {exc.strerror or exc}") from exc
    b = None if bounds is None else np.concatenate([bounds[0], bounds[1]])
    cloud = path.suffix.lower() in (".pcd", ".ply")  # may hold points: their rasteriser's version too
    key = cache_key(digest, tf, b, resolution_m, kind=f"file+{RASTER_VERSION}" if cloud else "file")
    entry = load_entry(key)
    if entry is None:
        geom = read_geometry(path, tf)
        entry = voxelize_entry(geom, bounds, resolution_m, where)
        save_entry(key, entry)
    _check_free(entry.occupied, where)
    return entry


def voxelize_entry(geom: Geometry, bounds: tuple[np.ndarray, np.ndarray] | None,
                   resolution_m: float, where: str) -> VoxelEntry:
    """Voxelise a geometry in the given bounds (or its extent) into a cache entry."""
    if bounds is None:
        v = geom.vertices
        bmin, bmax = v.min(axis=0), v.max(axis=0)
        if np.any(bmax - bmin <= 0):
            raise OpalInputError(f"{where}: the geometry is flat (extent {(bmax - bmin).tolist()} m); "
                                 "give bounds in a scene YAML")
    else:
        bmin, bmax = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    grid = GridSpec.from_bounds(bmin, bmax, resolution_m)
    occupied, colors = voxelize_geometry(geom, grid, where)
    return VoxelEntry(np.asarray(bmin, float), np.asarray(bmax, float), resolution_m, occupied, colors)


def scene_from_entry(name: str, entry: VoxelEntry, source: str,
                     starts: np.ndarray | None = None) -> Scene:
    grid = GridSpec.from_bounds(entry.bounds_min, entry.bounds_max, entry.resolution_m)
    st = np.zeros((0, 3)) if starts is None else np.asarray(starts, dtype=np.float64).reshape(-1, 3)
    return Scene(name=name, grid=grid, occupied=entry.occupied, colors=entry.colors, starts=st,
                 source=source)


def load_yaml_scene(path: str | Path, resolution_m: float = MapConfig.resolution_m) -> Scene:
    """Scene of a scene YAML; its starts are those listed (possibly none: see load_scene)."""
    desc = read_scene_yaml(path)
    if not desc.source.exists():
        raise OpalInputError(f"scene YAML {path}: source file {desc.source} does not exist")
    entry = load_voxels(desc.source, resolution_m, desc.world_from_source,
                        (desc.bounds_min, desc.bounds_max), where=f"scene {desc.name} ({path})")
    return scene_from_entry(desc.name, entry, str(Path(path).resolve()), desc.starts)


def load_file_scene(path: str | Path, resolution_m: float = MapConfig.resolution_m) -> Scene:
    """Scene of a mesh or point-cloud file: bounds = its extent, name = its stem, no starts."""
    path = Path(path)
    entry = load_voxels(path, resolution_m)
    return scene_from_entry(path.stem, entry, str(path.resolve()))
