"""Where the tests find the public benchmark scenes: in the user cache, by name, as
``opal scenes fetch`` put them there (world/registry.py); nothing outside the repository.

A test that needs one calls :func:`scene_yaml` or :func:`scene_file`, which skip the test with
the command that provides the scene when it has not been fetched. The cache is looked up once,
when the tests are collected: several test modules point ``OPAL_CACHE_DIR`` at a temporary
folder while they run, and the scenes must still come from the cache the CLI uses.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from opal_explore.world.registry import REGISTRY, fetched_yaml, scenes_dir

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
