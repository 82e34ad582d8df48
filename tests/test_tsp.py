"""The tour solvers (planning/tsp.py): every solver's open tour from node 0 on asymmetric
matrices, against Held-Karp; the 2n transformation; a missing optional solver's error."""

from __future__ import annotations

import builtins
import importlib.util

import numpy as np
import pytest

from opal_explore.config import TspConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.planning import tsp
from opal_explore.planning.tsp import (
    _exact_tour,
    asymmetric_to_symmetric,
    require_solver,
    solve_open_tour,
    tour_cost,
)

HAVE = {"lkh": importlib.util.find_spec("elkai") is not None,
        "ortools": importlib.util.find_spec("ortools") is not None,
        "fast-tsp": importlib.util.find_spec("fast_tsp") is not None}
SOLVERS = [pytest.param(s, marks=pytest.mark.skipif(not HAVE[s], reason=f"{s} not installed"))
           for s in ("lkh", "ortools", "fast-tsp")]


def asymmetric(n: int, seed: int) -> np.ndarray:
    """Travel times between random points with a heading-like asymmetric surcharge."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 20, size=(n, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) / 2.0
    d += rng.uniform(0, 3, size=(n, n))  # c[i, j] != c[j, i]
    np.fill_diagonal(d, 0.0)
    return d


def test_exact_open_tour_matches_brute_force_on_an_asymmetric_case():
    from itertools import permutations

    c = asymmetric(7, seed=3)
    best = min(tour_cost(c, list(p)) for p in permutations(range(1, 7)))
    assert tour_cost(c, _exact_tour(c)) == pytest.approx(best)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_solver_finds_the_optimal_open_tour_of_eight_nodes(solver, seed):
    """8 nodes (7 besides the depot), asymmetric: the solver's open tour from 0 visits every
    node once and costs what Held-Karp's does (to the integer rounding of the costs)."""
    c = asymmetric(8, seed)
    # OR-Tools' guided local search needs about a second to be sure of 8 nodes (0.2 s missed the
    # optimum by 0.3 % on seed 2); fast-tsp solves 2 x 8 symmetric nodes exactly
    cfg = TspConfig(solver=solver, exact_max_nodes=2, time_limit_ms=1500.0 if solver == "ortools" else 50.0)
    solve_open_tour(asymmetric(9, 9), cfg)  # warm: the first OR-Tools solve of a process loads its library
    t = solve_open_tour(c, cfg)
    assert t.solver == solver and t.fallback is None
    assert sorted(t.order) == list(range(1, 8))
    assert t.cost == pytest.approx(tour_cost(c, t.order))
    opt = tour_cost(c, _exact_tour(c))
    assert t.cost == pytest.approx(opt, abs=8 * 0.5 / cfg.cost_scale)


@pytest.mark.parametrize("solver", SOLVERS)
def test_each_solver_gives_a_valid_tour_of_forty_nodes_with_unreachable_pairs(solver):
    c = asymmetric(40, seed=5)
    c[3, 7] = c[7, 3] = np.inf  # no path: the solvers must route around it
    t = solve_open_tour(c, TspConfig(solver=solver, time_limit_ms=50.0))
    assert t.solver == solver and sorted(t.order) == list(range(1, 40))
    assert np.isfinite(t.cost) and t.cost == pytest.approx(tour_cost(c, t.order))
    assert all(np.isfinite(c[a, b]) for a, b in zip([0, *t.order][:-1], t.order, strict=True))


def test_the_2n_transformation_keeps_the_directed_tour_cost():
    """A directed tour 0 -> 2 -> 1 -> 0 read in the symmetric matrix: pair edges 0, cross
    edges c + M, so the symmetric tour costs c(tour) + n M; in-in and out-out edges barred."""
    c = np.array([[0, 5, 1], [2, 0, 9], [7, 3, 0]], dtype=np.int64)
    m, barred = 100, 1000
    s = asymmetric_to_symmetric(c, m, barred)
    assert (s == s.T).all() and s.shape == (6, 6)
    walk = [0, 3, 2, 5, 1, 4, 0]  # in0 out0 in2 out2 in1 out1
    total = sum(int(s[a, b]) for a, b in zip(walk[:-1], walk[1:], strict=True))
    assert total == (1 + 3 + 2) + 3 * m
    assert s[0, 1] == barred and s[3, 4] == barred and s[0, 3] == 0 and s[3, 2] == 1 + m


def test_greedy_solver_setting_never_calls_a_solver(monkeypatch):
    monkeypatch.setattr(tsp, "_lkh_tour", lambda *a: pytest.fail("LKH called"))
    t = solve_open_tour(asymmetric(12, 0), TspConfig(solver="greedy"))
    assert t.solver == "greedy" and t.fallback is None and sorted(t.order) == list(range(1, 12))


@pytest.mark.parametrize("solver,module", [("ortools", "ortools"), ("fast-tsp", "fast_tsp")])
def test_a_missing_optional_solver_is_one_line_naming_the_extra(monkeypatch, solver, module):
    real_import = builtins.__import__

    def no_module(name, *args, **kwargs):
        if name == module or name.startswith(module + "."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_module)
    monkeypatch.setattr(importlib, "import_module", lambda name, package=None: no_module(name))
    with pytest.raises(OpalInputError) as err:
        require_solver(solver)
    msg = str(err.value)
    assert "\n" not in msg and f"tsp.solver = {solver}" in msg and "[tsp]" in msg
    with pytest.raises(OpalInputError, match=r"\[tsp\]"):
        solve_open_tour(asymmetric(10, 0), TspConfig(solver=solver, exact_max_nodes=2))
    # tiny instances never need the solver: exact DP
    assert solve_open_tour(asymmetric(5, 0), TspConfig(solver=solver)).solver == "exact"


def test_tsp_solver_setting_is_checked():
    assert make_config(sets=["tsp.solver=ortools"]).tsp.solver == "ortools"
    with pytest.raises(OpalInputError, match="tsp.solver must be one of lkh, ortools, fast-tsp, greedy"):
        make_config(sets=["tsp.solver=concorde"])
    with pytest.raises(OpalInputError, match="tsp.time_limit_ms"):
        make_config(sets=["tsp.time_limit_ms=0"])


def test_a_mission_with_a_missing_solver_stops_before_the_scene_loads(monkeypatch):
    from opal_explore.evaluation import run

    monkeypatch.setitem(tsp.OPTIONAL_SOLVERS, "ortools", ("opal_no_such_module", "ortools", "tsp"))
    monkeypatch.setattr(run, "load_scene", lambda *a, **k: pytest.fail("the scene was loaded"))
    with pytest.raises(OpalInputError, match=r"tsp.solver = ortools needs the package ortools.*\[tsp\]"):
        run.explore("office-small", "fuel", make_config(sets=["tsp.solver=ortools"]))


@pytest.mark.parametrize("solver", SOLVERS[1:])
def test_a_one_off_solve_with_a_timeout_gets_the_one_off_budget(solver, monkeypatch):
    """The oracle's tour (``timeout_s``): the optional solvers search for
    ``tsp.one_off_time_limit_ms``, capped by the timeout, not the per-decision budget."""
    seen = []
    name = "_ortools_tour" if solver == "ortools" else "_fast_tsp_tour"
    real = getattr(tsp, name)
    monkeypatch.setattr(tsp, name, lambda c, cfg, limit_s, **k: seen.append(limit_s) or real(c, cfg, limit_s, **k))
    cfg = TspConfig(solver=solver, time_limit_ms=5.0, one_off_time_limit_ms=300.0)
    t = solve_open_tour(asymmetric(30, 4), cfg, timeout_s=30.0)
    assert t.solver == solver and sorted(t.order) == list(range(1, 30))
    solve_open_tour(asymmetric(30, 4), cfg, timeout_s=0.1)
    solve_open_tour(asymmetric(30, 4), cfg)
    assert seen == pytest.approx([0.3, 0.1, 0.005])


LARGE_COSTS = """
import numpy as np
from opal_explore.config import TspConfig
from opal_explore.planning.tsp import solve_open_tour
rng = np.random.default_rng(3)
big = rng.uniform(1.0, 9.0, (40, 40))
big[:, 5] = 20000.0
big[7, 9] = np.inf
tour = solve_open_tour(big, TspConfig())
print(tour.solver, sorted(tour.order) == list(range(1, 40)))
"""


def test_lkh_takes_costs_whose_integers_would_overflow_inside_it():
    """LKH keeps costs times its precision in C ints and aborts the process on overflow (it did on
    a FALCON local tour with the 1000 m far cost): run it in a child process."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", LARGE_COSTS], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-400:]
    assert out.stdout.split() == ["lkh", "True"]
    ints = tsp.lkh_integers(np.array([[0.0, 1.0], [2.0e5, 0.0]]), 1000.0)
    assert ints.max() == tsp.LKH_MAX_COST and ints[0, 1] == 5  # scaled down as a whole
