"""What the test modules share. No test module imports another: shared code lives in the helper
modules beside the tests, shared fixtures here.

    shared_scenes.py  small hand-built scenes (closet_room) and the benchmark scenes from the
                      user cache (scene_yaml, scene_file: skip the test when not fetched)
    fakes.py          a frontier finder over a fixed list, one-viewpoint frontiers, known maps
    llm_servers.py    loopback OpenAI and Gemini servers answering from a script
    fake_sweep.py     a fake mission runner for the sweep (sweep and Ray workers import it)

Comparisons between methods (which flies less, covers more) are not tests: they are printed by
the scripts in benchmarks/ over several starts (docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from opal_explore.world import load_scene
from opal_explore.world.scene import Scene


@pytest.fixture(scope="module")
def office_small() -> Scene:
    """The built-in office-small building, loaded once per test module."""
    return load_scene("office-small")


@pytest.fixture
def own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``OPAL_CACHE_DIR`` at a folder of this test's own: voxel and observable-set caches start
    empty and the user's cache is left alone."""
    path = tmp_path / "cache"
    monkeypatch.setenv("OPAL_CACHE_DIR", str(path))
    return path


@pytest.fixture(scope="module")
def module_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """``OPAL_CACHE_DIR`` at a folder the tests of one module share (what one computes, the next
    reuses); the variable is restored after the module."""
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OPAL_CACHE_DIR", str(path))
        yield path
