"""Open tours from a fixed start with LKH (elkai), and the nearest-neighbour tour it falls back to.

An open path from node 0 is a closed tour over one more node D with ``d(D, 0) = 0`` and
``d(D, i) = M`` for every other node: every tour pays M at least once, the optimal ones exactly
once, with D between node 0 and the path's last node; the matrix stays symmetric, so LKH
solves it as a TSP. LKH runs in a forked process so that ``timeout_s`` can stop it.
"""

from __future__ import annotations

import multiprocessing as mp

import numpy as np


def _lkh_worker(matrix: list[list[int]], runs: int, queue) -> None:  # pragma: no cover - child
    try:
        import elkai

        queue.put(("ok", elkai.DistanceMatrix(matrix).solve_tsp(runs=runs)))
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        queue.put(("error", f"{type(exc).__name__}: {exc}"))


def nearest_neighbour_tour(dist: np.ndarray) -> list[int]:
    """Greedy open tour from node 0: always the nearest unvisited node next."""
    n = len(dist)
    left = set(range(1, n))
    order = [0]
    while left:
        here = order[-1]
        nxt = min(left, key=lambda j: (dist[here, j], j))
        order.append(nxt)
        left.remove(nxt)
    return order


def tour_length(dist: np.ndarray, order: list[int]) -> float:
    return float(sum(dist[a, b] for a, b in zip(order[:-1], order[1:], strict=True)))


def open_tour(dist: np.ndarray, timeout_s: float = 30.0, runs: int = 4) -> tuple[list[int], str]:
    """Visiting order (starting with 0) of all nodes of the symmetric distance matrix ``dist``
    (metres), and the solver that produced it: ``"lkh"``, ``"trivial"``, or
    ``"nearest-neighbour (<why LKH did not answer>)"``."""
    d = np.asarray(dist, dtype=np.float64)
    n = len(d)
    if n <= 3:
        return nearest_neighbour_tour(d), "trivial"
    finite = np.isfinite(d)
    big_d = float(d[finite].max()) if finite.any() else 1.0
    cm = np.where(finite, np.rint(d * 100.0), np.rint(big_d * 100.0) * 10 + 1).astype(np.int64)
    cm = np.maximum(cm, cm.T)
    m = int(cm.max()) * (n + 1) + 1
    full = np.zeros((n + 1, n + 1), dtype=np.int64)
    full[:n, :n] = cm
    full[n, :n] = m
    full[:n, n] = m
    full[n, 0] = full[0, n] = 0
    matrix = full.tolist()
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    queue = ctx.Queue()
    proc = ctx.Process(target=_lkh_worker, args=(matrix, int(runs), queue), daemon=True)
    proc.start()
    why = ""
    try:
        status, value = queue.get(timeout=timeout_s)
        if status != "ok":
            why = value
    except Exception:  # noqa: BLE001 - queue.Empty: the timeout
        why = f"timeout after {timeout_s:g} s"
        value = None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(timeout=5)
    if not why:
        cycle = [int(v) for v in value][:-1]  # closed: the first node repeated at the end
        if sorted(cycle) != list(range(n + 1)):
            why = "LKH returned an invalid tour"
        else:
            k = cycle.index(n)
            cycle = cycle[k + 1:] + cycle[:k]  # D removed: a path between D's two neighbours
            if cycle[0] != 0:
                cycle = cycle[::-1]
            if cycle[0] == 0:
                return cycle, "lkh"
            why = "LKH's tour does not start at node 0"
    return nearest_neighbour_tour(d), f"nearest-neighbour ({why})"
