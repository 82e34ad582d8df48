"""Built-in scenes: procedural buildings and a leaky tunnel scan from fixed seeds (nothing is
shipped).

They go through the same voxelise-and-cache path as files: the cache key is the hash of the
generated mesh or cloud, so a change of the generator is a new entry.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from opal_explore.config import MapConfig
from opal_explore.errors import OpalInputError
from opal_explore.world.cache import cache_key, load_entry, save_entry
from opal_explore.world.loaders import Geometry, scene_from_entry, voxelize_entry
from opal_explore.world.pointcloud import RASTER_VERSION, rasterize_points
from opal_explore.world.procedural import BuildingSpec, generate_building
from opal_explore.world.scene import Scene
from opal_explore.world.tunnel import SPACING_M, leaky_tunnel_cloud


@dataclass(frozen=True)
class BuiltinScene:
    name: str
    description: str
    seed: int
    size_m: tuple[float, float]
    storeys: int = 1
    connector: str = "stairwell"
    storey_height_m: float = 3.0
    kind: str = "building"  # "building" (procedural mesh) or "tunnel-cloud" (world/tunnel.py)


BUILTINS: dict[str, BuiltinScene] = {
    b.name: b
    for b in (
        BuiltinScene("office-small", "a few rooms on both sides of one corridor, single storey",
                     seed=1, size_m=(12.0, 10.0)),
        BuiltinScene("office-medium", "two rows of rooms on each side of a corridor, single storey",
                     seed=2, size_m=(24.0, 18.0)),
        BuiltinScene("two-storey", "two storeys of offices joined by a double-height atrium",
                     seed=3, size_m=(20.0, 14.0), storeys=2, connector="atrium"),
        BuiltinScene("two-storey-stairwell", "two storeys of offices joined by a 3.5 m stairwell shaft",
                     seed=4, size_m=(20.0, 14.0), storeys=2, connector="stairwell"),
        BuiltinScene("leaky-tunnel", "point-cloud scan of a tunnel with branches; its walls have gaps "
                     "too narrow to fly and its box leaves space outside them", seed=0,
                     size_m=(27.0, 10.2), storey_height_m=2.4, kind="tunnel-cloud"),
    )
}


def builtin_names() -> list[str]:
    return list(BUILTINS)


def describe_builtin(name: str | None = None) -> list[dict]:
    """Rows for ``opal scenes list``: name, size (x, y, z) in m, storeys, one-line description."""
    names = builtin_names() if name is None else [_get(name).name]
    rows = []
    for n in names:
        b = BUILTINS[n]
        rows.append({"name": b.name,
                     "size_m": (b.size_m[0], b.size_m[1], b.storeys * b.storey_height_m),
                     "storeys": b.storeys, "description": b.description})
    return rows


def _get(name: str) -> BuiltinScene:
    if name not in BUILTINS:
        raise OpalInputError(f"unknown built-in scene {name!r} (built-in: {', '.join(BUILTINS)})")
    return BUILTINS[name]


def builtin_spec(name: str) -> BuildingSpec:
    """The generated building of a built-in scene."""
    b = _get(name)
    return generate_building(b.seed, size_m=b.size_m, storeys=b.storeys, connector=b.connector,
                             storey_height_m=b.storey_height_m, name=b.name)


def mesh_digest(spec: BuildingSpec) -> str:
    h = hashlib.sha256()
    for arr in (spec.mesh.vertices, spec.mesh.faces, spec.mesh.visual.face_colors):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def load_builtin(name: str, resolution_m: float = MapConfig.resolution_m) -> Scene:
    """Voxelised built-in scene (cached), with the building's corridor starts."""
    if _get(name).kind == "tunnel-cloud":
        return _load_tunnel(name, resolution_m)
    spec = builtin_spec(name)
    bounds = (spec.bounds_min, spec.bounds_max)
    key = cache_key(mesh_digest(spec), None, np.concatenate(bounds), resolution_m, kind="builtin")
    entry = load_entry(key)
    if entry is None:
        geom = Geometry(triangles=np.asarray(spec.mesh.triangles),
                        face_colors=np.asarray(spec.mesh.visual.face_colors)[:, :3])
        entry = voxelize_entry(geom, bounds, resolution_m, f"built-in scene {name}")
        save_entry(key, entry)
    return scene_from_entry(name, entry, f"builtin:{name}", spec.starts)


def _load_tunnel(name: str, resolution_m: float) -> Scene:
    """The leaky tunnel: its cloud rasterised like any point-cloud file (cached)."""
    from opal_explore.grid import GridSpec
    from opal_explore.world.cache import VoxelEntry

    cloud = leaky_tunnel_cloud(_get(name).seed)
    digest = hashlib.sha256(np.ascontiguousarray(cloud.points).tobytes()).hexdigest()
    bounds = np.concatenate([cloud.bounds_min, cloud.bounds_max])
    key = cache_key(digest, None, bounds, resolution_m, kind=f"builtin-cloud+{RASTER_VERSION}")
    entry = load_entry(key)
    if entry is None:
        grid = GridSpec.from_bounds(cloud.bounds_min, cloud.bounds_max, resolution_m)
        occupied, _ = rasterize_points(cloud.points, grid, None, spacing_m=SPACING_M)
        entry = VoxelEntry(cloud.bounds_min, cloud.bounds_max, resolution_m, occupied, None)
        save_entry(key, entry)
    return scene_from_entry(name, entry, f"builtin:{name}", cloud.starts)
