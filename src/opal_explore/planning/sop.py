"""FALCON's local planner (em.cpp ``solveSOP``): the sequential ordering problem over the
current zone's frontiers and the coverage-path nodes after the first, in their fixed order
(every frontier free to go between any two of them; the frontiers before the first node are the
local tour, the others are left for later along the coverage path), and FALCON's refinement of
the local tour's viewpoints (``refineLocalTourHGrid``).

- :func:`solve_chain_sop`: the SOP; exact by a staged subset DP (planning/sop_kernel.py) up to
  ``falcon.sop_exact_max_frontiers`` frontiers, else nearest neighbour + or-opt on the SOP
  (FALCON: a branch and bound from nearest neighbour, stopped after 1 s).
- :func:`layered_path`: the refinement's shortest path through layers of viewpoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opal_explore.config import SOP_DP_MAX_FRONTIERS, SOP_DP_MAX_TABLE_BYTES, FalconConfig
from opal_explore.planning.sop_kernel import chain_dp, chain_greedy


@dataclass
class LocalPath:
    order: list[int]  # the local tour: frontiers before the first chain node, in order (0..m-1)
    cost: float  # the whole SOP path's cost, deferred frontiers and chain included
    solver: str  # "exact" | "greedy"
    deferred: list[int]  # frontiers left for later along the coverage path, in the path's order
    fallback: str | None = None  # why the greedy SOP stood in for the exact one within its limit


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


def solve_chain_sop(first: np.ndarray, pair: np.ndarray, f_chain: np.ndarray, seg: np.ndarray,
                    cfg: FalconConfig) -> LocalPath:
    """FALCON's SOP over the coverage-path chain C_1..C_L: a path from the drone through every
    frontier and the chain nodes in their order, open after C_L, at least one frontier before
    C_1. ``first`` (m,) drone -> frontier, ``pair`` (m, m), ``f_chain`` (m, L) frontier <-> chain
    node, ``seg`` (L - 1,) C_k -> C_k+1. Exact (the staged subset DP, planning/sop_kernel.py) up to
    ``falcon.sop_exact_max_frontiers`` frontiers when its tables fit
    :data:`SOP_DP_MAX_TABLE_BYTES`, else nearest neighbour + at most ``falcon.sop_greedy_passes``
    or-opt passes (runs of up to ``falcon.sop_greedy_segment`` frontiers). Returns the frontiers
    before C_1 in order (indices 0..m-1) and the others, deferred, in the order the path visits
    them."""
    first = np.ascontiguousarray(first, dtype=np.float64)
    m = len(first)
    pair = np.ascontiguousarray(pair, dtype=np.float64).reshape(m, m)
    f_chain = np.ascontiguousarray(np.asarray(f_chain, dtype=np.float64).reshape(m, -1))
    L = f_chain.shape[1]
    seg = np.ascontiguousarray(seg, dtype=np.float64).reshape(-1)
    if m == 0 or L == 0 or len(seg) != L - 1:
        raise ValueError(f"need a frontier, a chain node and L - 1 chain hops, got m={m}, L={L}, {len(seg)} hops")
    fallback = None
    if m <= min(cfg.sop_exact_max_frontiers, SOP_DP_MAX_FRONTIERS):
        if sop_table_bytes(m, L) <= SOP_DP_MAX_TABLE_BYTES:
            cost, visit, stage = chain_dp(first, pair, f_chain, seg)
            order = [int(v) for v, s in zip(visit, stage, strict=True) if s == 0]
            deferred = [int(v) for v, s in zip(visit, stage, strict=True) if s > 0]
            return LocalPath(order, float(cost), "exact", deferred)
        fallback = f"{m} frontiers x {L} chain nodes: tables over SOP_DP_MAX_TABLE_BYTES"
    cost, seq = chain_greedy(first, pair, f_chain, seg, int(cfg.sop_greedy_passes), int(cfg.sop_greedy_segment))
    order: list[int] = []
    for v in seq:
        if v >= m:
            break
        order.append(int(v))
    deferred = [int(v) for v in seq[len(order):] if v < m]
    return LocalPath(order, float(cost), "greedy", deferred, fallback=fallback)


def sop_table_bytes(m: int, L: int) -> int:
    """The exact SOP's parent tables: one int8 per state, (L + 1) stages of 2^m x (m + 1)."""
    return (L + 1) * (1 << m) * (m + 1)
