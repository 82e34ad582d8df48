"""The kernels' cache and warm-up (``opal_explore.kernel_cache``, ``opal_explore.warmup``): no mission compiles anything, the
cache folder follows the sources, and a cache that cannot be written costs no run."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest

import opal_explore
from opal_explore import kernel_cache
from opal_explore import warmup as compiled
from opal_explore.config import Config
from opal_explore.evaluation.run import explore
from opal_explore.world import load_scene

SRC = Path(opal_explore.__file__).resolve().parents[1]


def package_dispatchers() -> dict[str, numba.core.registry.CPUDispatcher]:
    """Every numba kernel defined in the package, by qualified name."""
    import importlib
    import pkgutil

    found = {}
    for info in pkgutil.walk_packages(opal_explore.__path__, "opal_explore."):
        mod = importlib.import_module(info.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.__module__ == info.name:
                found[f"{info.name}.{name}"] = obj
    return found


def test_after_the_warm_up_no_mission_compiles_a_kernel(monkeypatch):
    compiled.warm_up()
    compiled.take_compile_s()  # whatever this process spent warming up, reported: none is left
    kernels = package_dispatchers()
    assert len(kernels) > 40
    # the kernels Python calls are compiled or loaded (helpers they call come with them)
    for name in ("sensing.raycast.sweep_rays", "sensing.raycast.cast_rays",
                 "mapping.kernels.finish_swept_frame", "mapping.kernels.integrate_frame",
                 "mapping.kernels.miss_voxels", "frontiers.kernels.grow_components"):
        assert kernels[f"opal_explore.{name}"].signatures, name
    def compiled_here() -> dict[str, int]:  # compilations (cache misses), not loads from the cache
        return {n: sum(d.stats.cache_misses.values()) for n, d in kernels.items()}

    before = compiled_here()
    cfg = Config()
    cfg = replace(cfg, sim=replace(cfg.sim, max_decisions=12))
    m = explore(load_scene("office-small"), "opal-nfp@10", cfg, start_index=1, seed=3).metrics.to_dict()
    assert m["decision_epochs"] + m["decisions_in_flight"] >= 12 and m["pans"] > 0 and m["distance_m"] > 2.0
    assert m["compile_s"] == 0.0  # warm already: the mission waited for no kernel
    # a warm-up no mission has reported yet (this process's first) is the next mission's compile_s
    monkeypatch.setitem(compiled._state, "unreported_s", 1.25)
    reported = []
    for method in ("fuel", "eden"):  # the baselines call the planner's kernels from Python too
        b = explore(load_scene("office-small"), method, replace(cfg, sim=replace(cfg.sim, max_decisions=4)),
                    start_index=1, seed=3).metrics
        assert b.distance_m > 1.0
        reported.append(b.compile_s)
    assert reported == [1.25, 0.0]  # once, by the first mission after it
    after = compiled_here()
    grown = {n: after[n] - before[n] for n in kernels if after[n] != before[n]}
    assert grown == {}, f"compiled inside a mission: {grown}"


def test_a_mission_after_the_mission_warm_up_neither_compiles_nor_loads_a_kernel():
    """What ``opal explore`` warms up is all its mission calls: no kernel is compiled or even
    loaded from the cache inside the mission's clock (a fresh process)."""
    compiled.warm_up()  # the cache holds every part (this process), the child loads some
    code = """
    from dataclasses import replace
    import numba, opal_explore
    from opal_explore import warmup as compiled
    from opal_explore.config import Config
    from opal_explore.evaluation.run import explore
    from opal_explore.world import load_scene
    compiled.warm_up(parts=compiled.MISSION_PARTS)
    import importlib, pkgutil
    ds = {}
    for info in pkgutil.walk_packages(opal_explore.__path__, "opal_explore."):
        for name, obj in vars(importlib.import_module(info.name)).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher):
                ds[info.name + "." + name] = obj
    before = {n: len(d.overloads) for n, d in ds.items()}
    cfg = Config()
    cfg = replace(cfg, sim=replace(cfg.sim, max_decisions=8))
    m = explore(load_scene("office-small"), "opal-nfp@10", cfg, start_index=0, seed=0).metrics.to_dict()
    print("pans", m["pans"], "decisions", m["decision_epochs"] + m["decisions_in_flight"])
    print("new", sorted(n for n, d in ds.items() if len(d.overloads) != before[n]))
    """
    r = run_python(code, {})
    assert r.returncode == 0, r.stderr
    assert "new []" in r.stdout, r.stdout
    assert "decisions 8" in r.stdout and "pans 0" not in r.stdout


def test_the_cache_folder_changes_with_any_kernel_source(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("from numba import njit\n@njit\ndef f(x):\n    return x\n")
    (pkg / "sub" / "b.py").write_text("from numba import njit\n@njit\ndef helper():\n    return 1\n")
    (pkg / "c.py").write_text('"""Calls ``@njit`` kernels, defines none."""\nfrom numba import njit\nplain = 2\n')
    monkeypatch.setattr(kernel_cache, "PACKAGE", pkg)
    assert [p.name for p in kernel_cache.kernel_sources()] == ["a.py", "b.py"]
    key = kernel_cache.source_key()
    (pkg / "c.py").write_text("from numba import njit\nplain = 3\n")  # no kernel in it: same cache
    assert kernel_cache.source_key() == key
    (pkg / "sub" / "b.py").write_text("from numba import njit\n@njit\ndef helper():\n    return 2\n")  # an inlined helper edited
    assert kernel_cache.source_key() != key


def test_the_package_cache_is_a_folder_named_by_the_sources():
    folder = kernel_cache.cache_folder()
    assert folder.name == f"numba-{kernel_cache.source_key()}"
    assert numba.config.CACHE_DIR == str(folder)


def run_python(code: str, env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(SRC), **env_extra}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=300)


SMALL_KERNEL = """
    import numpy as np
    from opal_explore import kernel_cache
    from opal_explore.frontiers import kernels
    cells = np.array([0, 1, 5], dtype=np.int64)
    out = kernels.downsample_flat(cells, 4, 4, 4, 2)
    print("note:", kernel_cache.CACHE_NOTE)
    print("result:", sorted(int(v) for v in out))
"""


def test_an_unwritable_cache_folder_compiles_for_the_run_and_says_so(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    r = run_python(SMALL_KERNEL, {"NUMBA_CACHE_DIR": str(blocker / "cache")})
    assert r.returncode == 0, r.stderr
    note = [ln for ln in r.stdout.splitlines() if ln.startswith("note:")][0]
    assert "not writable" in note and "compiling for this run only" in note
    assert "result: [1]" in r.stdout  # the member nearest the block centroid
    assert "Traceback" not in r.stderr


def test_a_cache_write_that_fails_costs_no_run(tmp_path):
    code = """
    import errno
    from numba.core import caching
    def full(self, key, data):
        raise OSError(errno.ENOSPC, "No space left on device")
    caching.IndexDataCacheFile.save = full
    """ + SMALL_KERNEL
    r = run_python(code, {"NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert "No space left on device" in r.stdout and "compiled for this run only" in r.stdout
    assert "result: [1]" in r.stdout  # the member nearest the block centroid


def _fake_parts(monkeypatch, marker: dict, log: list) -> None:
    """warm_up() with its compile jobs and loads recorded instead of run."""
    monkeypatch.setitem(compiled._state, "loaded", set())
    monkeypatch.setitem(compiled._state, "unreported_s", 0.0)
    monkeypatch.setattr(compiled, "_marker", lambda: marker)
    monkeypatch.setattr(compiled, "_run_job", lambda parts: log.append(parts) or 0.0)
    monkeypatch.setattr(compiled, "_load_part", lambda name: log.append(f"load {name}"))


def test_a_cold_warm_up_says_so_before_it_compiles(monkeypatch):
    said: list[str] = []
    log: list = []
    _fake_parts(monkeypatch, {}, log)
    monkeypatch.setattr(kernel_cache, "CACHE_NOTE", "x")  # no warm.json written, one process
    took = compiled.warm_up(say=said.append)
    assert said[0] == "x" and said[1].startswith("compiling kernels (first run on this machine, ~")
    assert log == [("sensor", "extras"), ("mission",), "load sensor", "load mission", "load extras"]
    assert compiled.warm_up(say=said.append) == 0.0 and log[5:] == []  # once per process: nothing run again
    assert compiled.take_compile_s() == pytest.approx(took) and compiled.take_compile_s() == 0.0


def test_a_mission_warms_up_only_what_missions_use(monkeypatch):
    log: list = []
    _fake_parts(monkeypatch, {}, log)
    monkeypatch.setattr(kernel_cache, "CACHE_NOTE", "x")
    compiled.warm_up(parts=("mission",))  # its tiny mission flies the real sensor
    assert log == [("sensor",), ("mission",), "load sensor", "load mission"]
    log.clear()
    compiled.warm_up()  # later, everything: only the rest is compiled, nothing loaded twice
    assert log == [("extras",), "load extras"]


def test_a_warm_cache_warms_up_without_a_word(monkeypatch):
    said: list[str] = []
    log: list = []
    _fake_parts(monkeypatch, {"parts": list(compiled.PARTS)}, log)
    monkeypatch.setattr(kernel_cache, "CACHE_NOTE", None)
    compiled.warm_up(say=said.append)
    assert said == [] and log == ["load sensor", "load mission", "load extras"]


def test_the_marker_lists_the_compiled_parts(monkeypatch, tmp_path):
    (tmp_path / "numba-x").mkdir()
    monkeypatch.setitem(kernel_cache._state, "dir", tmp_path / "numba-x")
    monkeypatch.setitem(compiled._state, "loaded", set())
    monkeypatch.setattr(kernel_cache, "CACHE_NOTE", None)
    monkeypatch.setattr(compiled, "_compile", lambda cold, jobs, say: None)
    monkeypatch.setattr(compiled, "_load_part", lambda name: None)
    assert not compiled.is_warm(compiled.MISSION_PARTS)
    compiled.warm_up(parts=compiled.MISSION_PARTS)
    assert compiled.is_warm(compiled.MISSION_PARTS) and not compiled.is_warm()
    monkeypatch.setitem(compiled._state, "loaded", set())
    compiled.warm_up()
    assert compiled.is_warm()
    marker = compiled._marker()
    assert marker["parts"] == sorted(compiled.PARTS)
    assert set(marker["times"]) == {"sensor+mission", "extras"}
    assert compiled.expected_compile_s(["extras"]) == marker["times"]["extras"]


def test_the_tiny_warm_up_scene_has_a_doorway_and_a_free_start():
    scene = compiled._tiny_scene()
    occ = scene.occupied
    assert occ[16].sum() < occ[16].size  # the partition has an opening
    i, j, k = scene.grid.index_of(scene.starts)[0]
    assert not occ[i - 2:i + 3, j - 2:j + 3, k - 2:k + 3].any()
    assert np.isclose(scene.grid.resolution, 0.1)


def test_a_sweep_worker_compiles_in_its_own_process(monkeypatch, tmp_path):
    """A sweep's workers are daemonic and may not start the two compile processes."""
    import multiprocessing

    log: list = []
    _fake_parts(monkeypatch, {}, log)
    monkeypatch.setitem(kernel_cache._state, "dir", tmp_path)
    monkeypatch.setattr(kernel_cache, "CACHE_NOTE", None)
    monkeypatch.setattr(compiled, "_marker", lambda: {})
    monkeypatch.setattr(multiprocessing.current_process(), "daemon", True)
    compiled.warm_up()
    assert log[:2] == [("sensor", "extras"), ("mission",)]
    assert (tmp_path / compiled.WARM_FILE).is_file()  # the next process knows the cache is whole
