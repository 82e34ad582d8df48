"""Open asymmetric tours from a depot: LKH (elkai) with bounded runs, exact DP for tiny cases,
and a greedy nearest-neighbour tour (plus or-opt moves) as the fast approximation and the
recorded fallback.

The tour starts at node 0 (the drone) and need not return: the cost back to the depot is set
to zero (FUEL's ATSP trick), so the closed LKH tour is an open path from the drone.
elkai runs LKH inside the calling thread and holds the GIL, so a thread cannot preempt it: its
time is bounded by ``tsp.lkh_runs`` and ``tsp.lkh_max_nodes`` instead, and any failure (the
binding missing, an exception, a malformed tour) falls back to the greedy tour with the reason.
A one-off large solve (the oracle's tour) passes ``timeout_s``: LKH then runs in a forked
process that is stopped at the timeout (a fork costs milliseconds, too much for every decision).
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

import numpy as np

from opal_explore.config import TspConfig


@dataclass
class Tour:
    order: list[int]  # node indices after the depot, in visiting order (depot 0 left out)
    cost: float  # open-path cost from the depot
    solver: str  # "trivial" | "exact" | "lkh" | "greedy"
    fallback: str | None = None  # why LKH was not used when it should have been


def tour_cost(cost: np.ndarray, order: list[int]) -> float:
    """Cost of the open path 0 -> order[0] -> ... -> order[-1]."""
    if not order:
        return 0.0
    seq = [0, *order]
    return float(sum(cost[a, b] for a, b in zip(seq[:-1], seq[1:], strict=True)))


def greedy_tour(cost: np.ndarray, improve: bool = True) -> list[int]:
    """Nearest neighbour from the depot, then or-opt (move one node elsewhere) while it helps."""
    n = cost.shape[0]
    left = set(range(1, n))
    order: list[int] = []
    cur = 0
    while left:
        nxt = min(left, key=lambda j: (cost[cur, j], j))
        order.append(nxt)
        left.discard(nxt)
        cur = nxt
    if improve and len(order) > 2:
        order = _or_opt(cost, order)
    return order


def _or_opt(cost: np.ndarray, order: list[int], max_passes: int = 4) -> list[int]:
    best = tour_cost(cost, order)
    for _ in range(max_passes):
        improved = False
        for i in range(len(order)):
            node = order[i]
            rest = order[:i] + order[i + 1:]
            for j in range(len(rest) + 1):
                if j == i:
                    continue
                cand = rest[:j] + [node] + rest[j:]
                c = tour_cost(cost, cand)
                if c < best - 1e-12:
                    best, order, improved = c, cand, True
                    break
        if not improved:
            break
    return order


def _exact_tour(cost: np.ndarray) -> list[int]:
    """Held-Karp over the open path from the depot (n - 1 <= ~8 nodes)."""
    n = cost.shape[0]
    m = n - 1
    full = (1 << m) - 1
    dp = {(1 << k, k): (float(cost[0, k + 1]), -1) for k in range(m)}
    for mask in range(1, full + 1):
        for last in range(m):
            entry = dp.get((mask, last))
            if entry is None:
                continue
            c0 = entry[0]
            for nxt in range(m):
                if mask & (1 << nxt):
                    continue
                key = (mask | (1 << nxt), nxt)
                c = c0 + float(cost[last + 1, nxt + 1])
                if key not in dp or c < dp[key][0] - 1e-12:
                    dp[key] = (c, last)
    last = min(range(m), key=lambda k: (dp[(full, k)][0], k))
    order = []
    mask = full
    while last != -1:
        order.append(last + 1)
        prev = dp[(mask, last)][1]
        mask &= ~(1 << last)
        last = prev
    return order[::-1]


def _lkh_tour(cost: np.ndarray, cfg: TspConfig) -> list[int]:
    import elkai  # optional at import time: a missing binding is a recorded fallback

    m = np.array(cost, dtype=np.float64)
    m[:, 0] = 0.0  # free return to the depot: the closed tour is an open path
    finite = m[np.isfinite(m)]
    big = (float(finite.max()) if finite.size else 1.0) * 10.0 + 1.0
    m[~np.isfinite(m)] = big
    ints = np.rint(m * cfg.cost_scale).astype(np.int64)
    np.fill_diagonal(ints, 0)
    tour = elkai.DistanceMatrix(ints.tolist()).solve_tsp(runs=int(cfg.lkh_runs))
    if tour and tour[-1] == 0:
        tour = tour[:-1]
    if not tour or tour[0] != 0 or sorted(tour) != list(range(cost.shape[0])):
        raise RuntimeError(f"LKH returned a malformed tour {tour!r}")
    return [int(v) for v in tour[1:]]


def _lkh_child(cost: np.ndarray, cfg: TspConfig, queue) -> None:  # pragma: no cover - child
    try:
        queue.put(("ok", _lkh_tour(cost, cfg)))
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        queue.put(("error", f"{type(exc).__name__}: {exc}"))


def _lkh_tour_within(cost: np.ndarray, cfg: TspConfig, timeout_s: float) -> list[int]:
    """:func:`_lkh_tour` in a forked process, stopped after ``timeout_s`` (TimeoutError)."""
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    queue = ctx.Queue()
    proc = ctx.Process(target=_lkh_child, args=(cost, cfg, queue), daemon=True)
    proc.start()
    try:
        status, value = queue.get(timeout=timeout_s)
    except Exception as exc:  # noqa: BLE001 - queue.Empty: the timeout
        raise TimeoutError(f"timeout after {timeout_s:g} s") from exc
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(timeout=5)
    if status != "ok":
        raise RuntimeError(value)
    return value


def solve_open_tour(cost: np.ndarray, cfg: TspConfig, use_lkh: bool = True,
                    timeout_s: float | None = None) -> Tour:
    """The open tour from depot 0 through every other node of the (n, n) cost matrix (seconds
    or metres; inf = no path). ``use_lkh=False`` asks for the fast approximation (greedy +
    or-opt); ``timeout_s`` bounds LKH's wall time (in a forked process)."""
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 1:
        raise ValueError(f"cost matrix must be square and non-empty, got shape {c.shape}")
    n = c.shape[0]
    if n <= 2:
        order = list(range(1, n))
        return Tour(order, tour_cost(c, order), "trivial")
    if not use_lkh:
        order = greedy_tour(c)
        return Tour(order, tour_cost(c, order), "greedy")
    if n - 1 <= cfg.exact_max_nodes:
        order = _exact_tour(c)
        return Tour(order, tour_cost(c, order), "exact")
    reason = None
    if n > cfg.lkh_max_nodes:
        reason = f"{n} nodes > tsp.lkh_max_nodes"
    else:
        try:
            order = _lkh_tour(c, cfg) if timeout_s is None else _lkh_tour_within(c, cfg, timeout_s)
            return Tour(order, tour_cost(c, order), "lkh")
        except Exception as exc:  # noqa: BLE001 - any LKH failure is a recorded fallback
            reason = f"{type(exc).__name__}: {exc}"[:160]
    order = greedy_tour(c)
    return Tour(order, tour_cost(c, order), "greedy", fallback=reason)
