"""The scenes several test modules share: small hand-built ones (:func:`closet_room`), and the
public benchmark scenes, found in the user cache by name, as ``opal scenes fetch`` put them
there (world/registry.py); nothing outside the repository.

A test that needs one calls :func:`scene_yaml` or :func:`scene_file`, which skip the test with
the command that provides the scene when it has not been fetched. The cache is looked up once,
when the tests are collected: several test modules point ``OPAL_CACHE_DIR`` at a temporary
folder while they run, and the scenes must still come from the cache the CLI uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from opal_explore.grid import GridSpec
from opal_explore.world.registry import REGISTRY, fetched_yaml, scenes_dir
from opal_explore.world.scene import Scene

FETCHED: dict[str, Path | None] = {name: fetched_yaml(name) for name in REGISTRY}
SCENES_DIR = scenes_dir()


def skip_reason(name: str) -> str:
    return (f"benchmark scene {name} is not in the user cache {SCENES_DIR}: run "
            f"'opal scenes fetch {name}' (or 'opal scenes fetch --from DIR {name}')")


def scene_yaml(name: str) -> Path:
    """The fetched scene's YAML; skips the calling test when it has not been fetched."""
    path = FETCHED[name]
    if path is None:
        pytest.skip(skip_reason(name))
    return path


def scene_file(name: str) -> Path:
    """The fetched scene's mesh or point-cloud file; skips the test when it has not been fetched."""
    return scene_yaml(name).parent / REGISTRY[name].filename


def closet_room() -> Scene:
    """A 5 x 4 x 2.5 m room; a 1 m doorway into a closet sealed otherwise; in the closet's far
    wall a 0.2 m slot into a sealed space beyond (too narrow to fly through)."""
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (80, 40, 25))
    occ = np.zeros(grid.shape, dtype=bool)
    occ[:, :, 0] = occ[:, :, -1] = True  # floor, ceiling
    occ[0, :, :] = occ[-1, :, :] = occ[:, 0, :] = occ[:, -1, :] = True
    occ[50, :, :] = True  # wall room | closet, with a doorway
    occ[50, 15:25, 1:21] = False
    occ[65, :, :] = True  # wall closet | beyond, with a slot
    occ[65, 18:20, 8:14] = False
    return Scene("closet-room", grid, occ, starts=np.array([[2.0, 2.0, 1.2]]))
