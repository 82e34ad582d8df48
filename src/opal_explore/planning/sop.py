"""FALCON's local planner problem: a path from the drone through frontiers that ends at the next
coverage-path node (a fixed end), with FALCON's option of leaving frontiers for later along the
coverage path (its SOP puts the coverage-path nodes in a fixed order and lets every frontier go
anywhere between them; the frontiers before the first of those nodes are the local tour).

- :func:`solve_fixed_end_path`: the open path 0 -> every node -> ``end``. Exact Held-Karp over
  subsets (vectorised over the last node) up to ``max_exact`` inner nodes, else LKH (elkai) on
  the closed tour with the edge ``end -> 0`` forced (every other return to 0 costs a large
  constant, ``end -> 0`` costs nothing), else a greedy path with at most ``tsp.or_opt_passes``
  or-opt moves.
- :func:`solve_chain_sop`: FALCON's SOP, exact by a subset DP in stages: a path from the drone
  through every frontier and the next coverage-path nodes in their order (open after the last
  one given), at least one frontier first; the frontiers before the first node are the local
  tour, the others are left for later along the coverage path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opal_explore.config import SOP_DP_MAX_FRONTIERS, TspConfig
from opal_explore.planning.tsp import (
    FALLBACK_REASON_CHARS,
    lkh_integers,
    nearest_neighbour_order,
    no_path_cost,
)


@dataclass
class LocalPath:
    order: list[int]  # inner nodes visited before the end, in order (node indices of the matrix)
    cost: float  # 0 -> order -> end (+ the deferral costs of the nodes left out)
    solver: str  # "trivial" | "exact" | "lkh" | "greedy"
    deferred: list[int]  # inner nodes left for later along the coverage path
    fallback: str | None = None


def path_cost(cost: np.ndarray, order: list[int], end: int) -> float:
    """Cost of 0 -> order[0] -> ... -> order[-1] -> end."""
    seq = [0, *order, end]
    return float(sum(cost[a, b] for a, b in zip(seq[:-1], seq[1:], strict=True)))


def _held_karp(first: np.ndarray, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dp[mask, last]: cheapest path from the start through the inner nodes of ``mask`` ending at
    ``last`` (inner node indices 0..m-1); parent[mask, last] the node before (-1: the start).
    :func:`_hk_from` with the single-node paths as its starting states and no chain node."""
    m = len(first)
    init = np.full((1 << m, m + 1), np.inf)
    init[1 << np.arange(m), np.arange(m)] = first
    pair_ext = np.vstack([np.asarray(pair, dtype=float), np.full((1, m), np.inf)])
    dp, parent = _hk_from(init, pair_ext)
    return dp[:, :m], parent[:, :m]


def _trace(parent: np.ndarray, mask: int, last: int) -> list[int]:
    order = []
    while last != -1:
        order.append(int(last))
        prev = int(parent[mask, last])
        mask &= ~(1 << last)
        last = prev
    return order[::-1]


def _inner(cost: np.ndarray, end: int) -> list[int]:
    return [k for k in range(1, cost.shape[0]) if k != end]


def _greedy_fixed_end(cost: np.ndarray, end: int, max_passes: int) -> list[int]:
    """Nearest neighbour from 0, then at most ``max_passes`` (``tsp.or_opt_passes``) passes that
    each make the first or-opt move (one node elsewhere) that shortens the path."""
    order = nearest_neighbour_order(cost, _inner(cost, end))
    best = path_cost(cost, order, end)
    improved = True
    passes = 0
    while improved and passes < max_passes:
        improved, passes = False, passes + 1
        for i in range(len(order)):
            rest = order[:i] + order[i + 1:]
            for j in range(len(rest) + 1):
                cand = rest[:j] + [order[i]] + rest[j:]
                c = path_cost(cost, cand, end)
                if c < best - 1e-12:
                    best, order, improved = c, cand, True
                    break
            if improved:
                break
    return order


def _lkh_fixed_end(cost: np.ndarray, end: int, cfg: TspConfig) -> list[int]:
    import elkai  # optional at import time: a missing binding is a recorded fallback

    m = np.array(cost, dtype=np.float64)
    big = no_path_cost(np.abs(m))
    m[~np.isfinite(m)] = big
    m[:, 0] = big * m.shape[0]  # no way back to the start ...
    m[end, 0] = 0.0  # ... but from the end: the closed tour is 0 -> ... -> end
    ints = lkh_integers(m, cfg.cost_scale)
    tour = elkai.DistanceMatrix(ints.tolist()).solve_tsp(runs=int(cfg.lkh_runs))
    if tour and tour[-1] == 0:
        tour = tour[:-1]
    if not tour or tour[0] != 0 or sorted(tour) != list(range(cost.shape[0])) or tour[-1] != end:
        raise RuntimeError(f"LKH returned a malformed fixed-end tour {tour!r}")
    return [int(v) for v in tour[1:-1]]


def solve_fixed_end_path(cost: np.ndarray, end: int, cfg: TspConfig, *, max_exact: int) -> LocalPath:
    """The cheapest path 0 -> every other node -> ``end`` of the (n, n) cost matrix; exact up to
    ``max_exact`` inner nodes (the caller's setting: FALCON's local refinement passes 0)."""
    c = np.asarray(cost, dtype=np.float64)
    n = c.shape[0]
    if c.ndim != 2 or c.shape[1] != n or not 0 < end < n:
        raise ValueError(f"need a square matrix and 0 < end < n, got {c.shape} and end={end}")
    inner = _inner(c, end)
    if len(inner) <= 1:
        return LocalPath(inner, path_cost(c, inner, end), "trivial", [])
    if len(inner) <= max_exact:
        ii = np.array(inner)
        dp, parent = _held_karp(c[0, ii], c[np.ix_(ii, ii)])
        full = (1 << len(inner)) - 1
        tot = dp[full] + c[ii, end]
        last = int(np.argmin(tot))
        order = [inner[k] for k in _trace(parent, full, last)]
        return LocalPath(order, path_cost(c, order, end), "exact", [])
    reason = None
    if n <= cfg.lkh_max_nodes:
        try:
            order = _lkh_fixed_end(c, end, cfg)
            return LocalPath(order, path_cost(c, order, end), "lkh", [])
        except Exception as exc:  # noqa: BLE001 - any LKH failure is a recorded fallback
            reason = f"{type(exc).__name__}: {exc}"[:FALLBACK_REASON_CHARS]
    else:
        reason = f"{n} nodes > tsp.lkh_max_nodes"
    order = _greedy_fixed_end(c, end, cfg.or_opt_passes)
    return LocalPath(order, path_cost(c, order, end), "greedy", [], fallback=reason)


def layered_path(first: np.ndarray, hops: list[np.ndarray], last: np.ndarray) -> tuple[list[int], float]:
    """Shortest path through layers (FALCON's ``refineLocalTourHGrid``, a Dijkstra on a layered
    graph): ``first`` (k0,) from the drone to layer 0, ``hops[i]`` (k_i, k_{i+1}) between layers,
    ``last`` (k_L,) from the last layer to the end node. Returns the chosen index per layer."""
    acc = np.asarray(first, dtype=float)
    back: list[np.ndarray] = []
    for h in hops:
        tot = acc[:, None] + np.asarray(h, dtype=float)
        back.append(np.argmin(tot, axis=0))
        acc = tot.min(axis=0)
    acc = acc + np.asarray(last, dtype=float)
    choice = [int(np.argmin(acc))]
    total = float(acc[choice[0]])
    for b in reversed(back):
        choice.append(int(b[choice[-1]]))
    return choice[::-1], total


def _hk_from(init: np.ndarray, pair_ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Held-Karp over subsets of m frontiers from given starting states: ``init`` (2^m, m + 1)
    holds the cost of being at frontier j (columns 0..m-1) or at the stage's chain node (column
    m) with the frontiers of ``mask`` visited; ``pair_ext`` (m + 1, m) the hop costs from a
    frontier or the chain node (row m) to a frontier. Returns (dp, parent) with parent = the
    previous column (-1: an initial state)."""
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
        cand = row[:, None] + pair_ext  # (from, next)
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


def solve_chain_sop(first: np.ndarray, pair: np.ndarray, f_chain: np.ndarray, seg: np.ndarray) -> LocalPath:
    """FALCON's SOP, exact, over the coverage path truncated to its next L nodes: a path from the
    drone through every frontier and the chain nodes C_1..C_L in their order, open after C_L;
    at least one frontier before C_1. ``first`` (m,) drone -> frontier, ``pair`` (m, m),
    ``f_chain`` (m, L) frontier <-> chain node, ``seg`` (L - 1,) C_k -> C_k+1. Returns the
    frontiers before C_1 in order (indices 0..m-1) and the others as deferred."""
    first = np.asarray(first, dtype=float)
    pair = np.asarray(pair, dtype=float)
    f_chain = np.asarray(f_chain, dtype=float).reshape(len(first), -1)
    seg = np.asarray(seg, dtype=float).reshape(-1)
    m, L = f_chain.shape
    if m == 0 or L == 0:
        raise ValueError("need at least one frontier and one chain node")
    if m > SOP_DP_MAX_FRONTIERS:
        raise ValueError(f"{m} frontiers: too many for the subset DP")
    size = 1 << m
    full = size - 1
    bits = 1 << np.arange(m)
    inf_col = np.full((1, m), np.inf)
    # stage 0: from the drone
    init = np.full((size, m + 1), np.inf)
    init[bits, np.arange(m)] = first
    stages = [_hk_from(init, np.vstack([pair, inf_col]))]
    exits: list[np.ndarray] = []  # per stage: argmin column of the exit towards the next chain node
    for s in range(1, L + 1):
        dp, _ = stages[-1]
        to_next = f_chain[:, s - 1]  # frontier -> C_s
        via = dp[:, :m] + to_next[None, :]
        node_col = dp[:, m] + (seg[s - 2] if s >= 2 else np.inf)  # C_{s-1} -> C_s directly
        allv = np.concatenate([via, node_col[:, None]], axis=1)
        if s == 1:
            allv[0] = np.inf  # a frontier first
        arg = np.argmin(allv, axis=1)
        exits.append(arg)
        init = np.full((size, m + 1), np.inf)
        init[:, m] = allv[np.arange(size), arg]
        stages.append(_hk_from(init, np.vstack([pair, f_chain[:, s - 1][None, :]])))
    dp_last, _ = stages[-1]
    last = int(np.argmin(dp_last[full]))
    total = float(dp_last[full, last])
    # trace back through the stages
    mask = full
    seqs: list[list[int]] = []
    for s in range(L, -1, -1):
        _, parent = stages[s]
        seq: list[int] = []
        col = last
        while True:
            if col == m:  # at the chain node that opened this stage
                break
            seq.append(col)
            prev = int(parent[mask, col])
            mask_prev = mask & ~(1 << col)
            if prev == -1:
                mask = mask_prev
                col = -1
                break
            mask, col = mask_prev, prev
        seqs.append(seq[::-1])
        if s == 0:
            break
        last = int(exits[s - 1][mask])  # how stage s-1 left for C_s
        if last == m and s - 1 == 0:
            raise AssertionError("stage 0 cannot leave from a chain node")
    seqs = seqs[::-1]
    order = seqs[0]
    deferred = [j for sq in seqs[1:] for j in sq]
    return LocalPath(order, total, "exact", deferred)
