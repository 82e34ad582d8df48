"""Cache of voxelised scenes in the user cache folder, so that a scene is voxelised once.

The folder is ``$OPAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/opal_explore``, else
``~/.cache/opal_explore``; never beside the scene file, which may be read-only. An entry is keyed
by the sha256 of the source content, the transform, the bounds, the resolution and
:data:`CODE_VERSION`; it is written atomically (temporary file, then ``os.replace``) and a
corrupt or unreadable entry is treated as missing, so it is recomputed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from opal_explore.io import cache_savez
from opal_explore.paths import cache_dir

# Bump whenever voxelisation or rasterisation changes what a scene's voxels are.
CODE_VERSION = "world-voxels-1"


@dataclass
class VoxelEntry:
    """What a cache entry holds: the box, the ground-truth occupancy and optional colours."""

    bounds_min: np.ndarray  # (3,) world xyz, m
    bounds_max: np.ndarray  # (3,) world xyz, m
    resolution_m: float
    occupied: np.ndarray  # bool (nx, ny, nz)
    colors: np.ndarray | None  # uint8 (nx, ny, nz, 3) or None


def cache_key(content_sha256: str, transform: np.ndarray | None, bounds: np.ndarray | None,
              resolution_m: float, kind: str = "") -> str:
    """sha256 over everything the voxels depend on; ``bounds=None`` means "the source's extent"."""
    h = hashlib.sha256()
    h.update(CODE_VERSION.encode())
    h.update(kind.encode())
    h.update(content_sha256.encode())
    t = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
    h.update(np.ascontiguousarray(t, dtype="<f8").tobytes())
    if bounds is None:
        h.update(b"extent")
    else:
        h.update(np.ascontiguousarray(bounds, dtype="<f8").tobytes())
    h.update(np.float64(resolution_m).astype("<f8").tobytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _entry_path(key: str) -> Path:
    return cache_dir() / "voxels" / f"{key}.npz"


def load_entry(key: str) -> VoxelEntry | None:
    """The cached entry, or None when absent, unreadable or inconsistent (then it is recomputed)."""
    path = _entry_path(key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key or str(z["version"]) != CODE_VERSION:
                return None
            shape = tuple(int(v) for v in z["shape"])
            if len(shape) != 3 or min(shape) < 1:
                return None
            n = shape[0] * shape[1] * shape[2]
            occupied = np.unpackbits(z["occupied_bits"], count=n).astype(bool).reshape(shape)
            colors = None
            if bool(z["has_colors"]):
                colors = np.asarray(z["colors"], dtype=np.uint8)
                if colors.shape != (*shape, 3):
                    return None
            bmin = np.asarray(z["bounds_min"], dtype=np.float64)
            bmax = np.asarray(z["bounds_max"], dtype=np.float64)
            res = float(z["resolution_m"])
            if bmin.shape != (3,) or bmax.shape != (3,):
                return None
    except Exception:  # noqa: BLE001 - any damage to the file means "recompute"
        return None
    return VoxelEntry(bmin, bmax, res, occupied, colors)


def save_entry(key: str, entry: VoxelEntry) -> Path | None:
    """Write the entry atomically; returns its path, or None when the folder is not writable."""
    return cache_savez(
        _entry_path(key),
        key=np.str_(key),
        version=np.str_(CODE_VERSION),
        shape=np.asarray(entry.occupied.shape, dtype=np.int64),
        occupied_bits=np.packbits(entry.occupied.ravel()),
        has_colors=np.bool_(entry.colors is not None),
        colors=(entry.colors if entry.colors is not None else np.zeros((0,), np.uint8)),
        bounds_min=np.asarray(entry.bounds_min, dtype=np.float64),
        bounds_max=np.asarray(entry.bounds_max, dtype=np.float64),
        resolution_m=np.float64(entry.resolution_m),
    )
