"""FALCON's SOP solvers (planning/sop.py, planning/sop_kernel.py): the compiled staged subset DP
equals the numpy DP it replaced (cost, local tour and deferred frontiers, ties included) on
random instances and brute force on small ones; the greedy SOP (nearest neighbour + or-opt)
gives valid paths, its reported cost, and never worse than nearest neighbour alone."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.config import FalconConfig
from opal_explore.planning.sop import solve_chain_sop
from opal_explore.planning.sop_kernel import chain_greedy

EXACT = FalconConfig(sop_exact_max_frontiers=16)
GREEDY = FalconConfig(sop_exact_max_frontiers=1)  # one frontier: the only instance the DP still takes


def _numpy_hk_from(init: np.ndarray, pair_ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy staged Held-Karp stage that the compiled kernel replaced (the reference)."""
    size, width = init.shape
    m = width - 1
    dp = init.copy()
    parent = np.full((size, width), -1, dtype=np.int64)
    bits = 1 << np.arange(m)
    idx = np.arange(m)
    for mask in range(size):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        free = (mask & bits) == 0
        if not free.any():
            continue
        cand = row[:, None] + pair_ext
        best_from = np.argmin(cand, axis=0)
        best = cand[best_from, idx]
        nxt = idx[free]
        new = mask | bits[nxt]
        better = best[nxt] < dp[new, nxt] - 1e-12
        if better.any():
            nb = nxt[better]
            dp[new[better], nb] = best[nb]
            parent[new[better], nb] = best_from[nb]
    return dp, parent


def _numpy_chain_sop(first, pair, f_chain, seg) -> tuple[float, list[int], list[int]]:
    """The numpy staged DP (planning/sop.py before 2026-12-21): (cost, local tour, deferred)."""
    m, L = f_chain.shape
    size = 1 << m
    full = size - 1
    bits = 1 << np.arange(m)
    inf_col = np.full((1, m), np.inf)
    init = np.full((size, m + 1), np.inf)
    init[bits, np.arange(m)] = first
    stages = [_numpy_hk_from(init, np.vstack([pair, inf_col]))]
    exits = []
    for s in range(1, L + 1):
        dp, _ = stages[-1]
        via = dp[:, :m] + f_chain[:, s - 1][None, :]
        node_col = dp[:, m] + (seg[s - 2] if s >= 2 else np.inf)
        allv = np.concatenate([via, node_col[:, None]], axis=1)
        if s == 1:
            allv[0] = np.inf
        arg = np.argmin(allv, axis=1)
        exits.append(arg)
        init = np.full((size, m + 1), np.inf)
        init[:, m] = allv[np.arange(size), arg]
        stages.append(_numpy_hk_from(init, np.vstack([pair, f_chain[:, s - 1][None, :]])))
    dp_last, _ = stages[-1]
    last = int(np.argmin(dp_last[full]))
    total = float(dp_last[full, last])
    mask, seqs = full, []
    for s in range(L, -1, -1):
        _, parent = stages[s]
        seq, col = [], last
        while col != m:
            seq.append(col)
            prev = int(parent[mask, col])
            mask &= ~(1 << col)
            if prev == -1:
                break
            col = prev
        seqs.append(seq[::-1])
        if s == 0:
            break
        last = int(exits[s - 1][mask])
    seqs = seqs[::-1]
    return total, seqs[0], [j for sq in seqs[1:] for j in sq]


def _instance(rng, m: int, L: int, grid: bool = False):
    """Points in a 10 m square (on a 1 m lattice with ``grid``: many equal costs, ties), the
    drone first, then m frontiers, then L chain nodes."""
    P = rng.uniform(0, 10, size=(m + L + 1, 2))
    if grid:
        P = np.round(P)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    first, pair, fc = D[0, 1:m + 1], D[1:m + 1, 1:m + 1], D[1:m + 1, m + 1:]
    seg = np.array([D[m + 1 + k, m + 2 + k] for k in range(L - 1)])
    return first, pair, fc, seg


def _brute_chain(first, pair, fc, seg):
    """Every frontier order and every placement of the chain nodes (in order) among them."""
    m, L = fc.shape
    best, arg = math.inf, None
    for perm in itertools.permutations(range(m)):
        for cuts in itertools.combinations_with_replacement(range(1, m + 1), L):
            seq, ci = [], 0
            for at in range(m + 1):
                while ci < L and cuts[ci] == at:
                    seq.append(("c", ci))
                    ci += 1
                if at < m:
                    seq.append(("f", perm[at]))
            c, prev = 0.0, ("d", 0)
            for nd in seq:
                if prev[0] == "d":
                    c += first[nd[1]]
                elif prev[0] == "f":
                    c += pair[prev[1], nd[1]] if nd[0] == "f" else fc[prev[1], nd[1]]
                else:
                    c += fc[nd[1], prev[1]] if nd[0] == "f" else seg[prev[1]]
                prev = nd
            if c < best:
                best, arg = c, seq
    before = []
    for nd in arg:
        if nd[0] == "c":
            break
        before.append(nd[1])
    after = [nd[1] for nd in arg if nd[0] == "f"][len(before):]
    return best, before, after


def _path_cost(first, pair, fc, seg, order, deferred_seq):
    """Cost of a greedy path given as the kernel's node ids (frontiers < m, chain nodes m + k)."""
    m = len(first)
    c, prev = 0.0, None
    for v in deferred_seq:
        if prev is None:
            c += first[v]
        elif prev < m:
            c += pair[prev, v] if v < m else fc[prev, v - m]
        else:
            c += fc[v, prev - m] if v < m else seg[prev - m]
        prev = v
    return c


@pytest.mark.parametrize("seed", range(8))
def test_chain_sop_equals_brute_force(seed):
    """Small random instances: the DP's cost, local tour and deferred frontiers are brute force's."""
    rng = np.random.default_rng(seed)
    m, L = 2 + seed % 3, 1 + seed % 4
    first, pair, fc, seg = _instance(rng, m, L)
    sol = solve_chain_sop(first, pair, fc, seg, EXACT)
    best, before, after = _brute_chain(first, pair, fc, seg)
    assert sol.solver == "exact"
    assert sol.cost == pytest.approx(best)
    assert sol.order == before and sol.deferred == after


@pytest.mark.parametrize("seed", range(12))
def test_chain_sop_equals_the_numpy_dp(seed):
    """Random instances up to 9 frontiers and 12 chain nodes, half on a lattice (equal costs):
    the compiled DP gives the numpy DP's cost, local tour and deferred frontiers, in order."""
    rng = np.random.default_rng(100 + seed)
    m, L = int(rng.integers(1, 10)), int(rng.integers(1, 13))
    first, pair, fc, seg = _instance(rng, m, L, grid=seed % 2 == 1)
    sol = solve_chain_sop(first, pair, fc, seg, EXACT)
    cost, order, deferred = _numpy_chain_sop(first, pair, fc, seg)
    assert sol.cost == cost and sol.order == order and sol.deferred == deferred
    assert sorted(sol.order + sol.deferred) == list(range(m)) and sol.order


def test_chain_sop_leaves_a_frontier_by_the_later_coverage_path_for_later():
    """Frontiers 0, 1 lie by the drone, frontier 2 beside the second chain node: the local tour
    is 0, 1 and ends at the first chain node; 2 waits. The greedy SOP finds it too."""
    xy = {"d": (0, 0), 0: (1, 0), 1: (2, 0), 2: (8, 7), "c1": (3, 0), "c2": (8, 8)}
    d = {(a, b): math.dist(xy[a], xy[b]) for a in xy for b in xy}
    first = np.array([d["d", k] for k in range(3)])
    pair = np.array([[d[a, b] for b in range(3)] for a in range(3)])
    fc = np.array([[d[k, "c1"], d[k, "c2"]] for k in range(3)])
    for cfg, solver in ((EXACT, "exact"), (GREEDY, "greedy")):
        sol = solve_chain_sop(first, pair, fc, np.array([d["c1", "c2"]]), cfg)
        assert (sol.solver, sol.order, sol.deferred) == (solver, [0, 1], [2])
        assert sol.cost == pytest.approx(d["d", 0] + 1 + 1 + d["c1", 2] + d[2, "c2"])


def test_chain_sop_puts_a_frontier_before_the_first_chain_node():
    """Every frontier lies by the second chain node, the first by the drone: the path still
    visits one frontier before C_1 (the local tour is never empty)."""
    first = np.array([10.0, 10.5])
    pair = np.array([[0.0, 0.5], [0.5, 0.0]])
    fc = np.array([[9.0, 0.2], [9.2, 0.3]])
    for cfg in (EXACT, GREEDY):
        sol = solve_chain_sop(first, pair, fc, np.array([9.0]), cfg)
        assert len(sol.order) >= 1 and sorted(sol.order + sol.deferred) == [0, 1]
    assert solve_chain_sop(first, pair, fc, np.array([9.0]), EXACT).cost == pytest.approx(
        min(first[0] + fc[0, 0] + 9.0 + fc[1, 1], first[0] + 0.5 + fc[1, 0] + 9.0,
            first[1] + fc[1, 0] + 9.0 + fc[0, 1], first[1] + 0.5 + fc[0, 0] + 9.0))


@pytest.mark.parametrize("seed", range(10))
def test_greedy_sop_is_a_valid_path_no_worse_than_nearest_neighbour(seed):
    """Random instances of 6-20 frontiers and 3-30 chain nodes: the greedy SOP's sequence holds
    every frontier once and the chain in order, a frontier first; its cost is the sequence's;
    it is no worse than nearest neighbour alone (no pass) and no better than the DP (m <= 12)."""
    rng = np.random.default_rng(200 + seed)
    m, L = int(rng.integers(6, 21)), int(rng.integers(3, 31))
    first, pair, fc, seg = _instance(rng, m, L)
    cfg = FalconConfig()
    cost, seq = chain_greedy(first, pair, fc, seg, cfg.sop_greedy_passes, cfg.sop_greedy_segment)
    nn_cost, _ = chain_greedy(first, pair, fc, seg, 0, cfg.sop_greedy_segment)
    seq = [int(v) for v in seq]
    assert sorted(v for v in seq if v < m) == list(range(m))
    assert [v for v in seq if v >= m] == list(range(m, m + L)) and seq[0] < m
    assert cost == pytest.approx(_path_cost(first, pair, fc, seg, None, seq))
    assert cost <= nn_cost + 1e-9
    sol = solve_chain_sop(first, pair, fc, seg, replace(cfg, sop_exact_max_frontiers=1))
    assert sol.solver == "greedy" and sol.cost == pytest.approx(cost)
    assert sol.order + sol.deferred == [v for v in seq if v < m]
    if m <= 12:
        assert solve_chain_sop(first, pair, fc, seg, replace(cfg, sop_exact_max_frontiers=12)).cost <= cost + 1e-9


def test_chain_sop_beyond_its_tables_is_greedy_with_the_reason():
    """16 frontiers along 60 chain nodes would need 61 x 2^16 x 17 bytes of parent tables, over
    SOP_DP_MAX_TABLE_BYTES: the greedy SOP stands in and says why."""
    from opal_explore.config import SOP_DP_MAX_TABLE_BYTES
    from opal_explore.planning.sop import sop_table_bytes

    assert sop_table_bytes(16, 60) > SOP_DP_MAX_TABLE_BYTES >= sop_table_bytes(12, 100)
    first, pair, fc, seg = _instance(np.random.default_rng(7), 16, 60)
    sol = solve_chain_sop(first, pair, fc, seg, EXACT)
    assert sol.solver == "greedy" and sol.fallback == "16 frontiers x 60 chain nodes: tables over SOP_DP_MAX_TABLE_BYTES"
    assert sorted(sol.order + sol.deferred) == list(range(16)) and sol.order


def test_sop_settings_are_checked():
    """The whole chain is 0; the greedy SOP's runs hold at least one frontier."""
    from opal_explore.config import make_config
    from opal_explore.errors import OpalInputError

    assert make_config(sets=["falcon.sop_chain_max_nodes=0"]).falcon.sop_chain_max_nodes == 0
    with pytest.raises(OpalInputError, match="falcon.sop_greedy_segment must be at least 1"):
        make_config(sets=["falcon.sop_greedy_segment=0"])
    with pytest.raises(OpalInputError, match="falcon.sop_chain_max_nodes must be a non-negative number"):
        make_config(sets=["falcon.sop_chain_max_nodes=-1"])
