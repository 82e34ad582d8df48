"""Open asymmetric tours from a depot: a choice of solver (``tsp.solver``) with bounded work,
exact DP for tiny cases, and a greedy nearest-neighbour tour (plus or-opt moves) as the fast
approximation and the recorded fallback.

The tour starts at node 0 (the drone) and need not return: the cost back to the depot is set
to zero (FUEL's ATSP trick), so the closed tour a solver returns is an open path from the drone.
The solvers (``benchmarks/tours.py`` compares them on the baselines' real tours):

* ``lkh``: LKH through elkai (a core dependency). LKH's authors give it for academic and
  non-commercial use only. elkai runs LKH inside the calling thread and holds the GIL, so a
  thread cannot preempt it: its time is bounded by ``tsp.lkh_runs`` and ``tsp.lkh_max_nodes``.
* ``ortools``: Google OR-Tools' routing solver (Apache-2.0, extra ``[tsp]``): one vehicle from
  the depot, the cheapest-arc first tour, guided local search for ``tsp.time_limit_ms``.
* ``fast-tsp``: fast-tsp's local search (MIT, extra ``[tsp]``) for ``tsp.time_limit_ms``; it
  solves symmetric tours only, so the asymmetric matrix goes through the usual 2n-node
  transformation (each node an in/out pair joined by a zero edge, every other pair barred).
* ``greedy``: the nearest-neighbour tour with or-opt moves, no solver at all.

A missing optional solver is bad input (one line naming the extra); any other solver failure
(an exception, a malformed tour) falls back to the greedy tour with the reason.
A one-off large solve (the oracle's tour) passes ``timeout_s``: LKH then runs in a forked
process that is stopped at the timeout (a fork costs milliseconds, too much for every decision);
the other solvers then search for ``min(tsp.one_off_time_limit_ms, timeout_s)`` instead of
``tsp.time_limit_ms``.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

import numpy as np

from opal_explore.config import TspConfig
from opal_explore.errors import OpalInputError

# Named numbers that are not settings (structural, not tuning):
NO_PATH_FACTOR = 10.0  # no path (inf) costs this times the largest finite cost, plus 1: a finite stand-in
#                        the integer solvers take, dearer than any real edge (a tour uses it only without another way)
FALLBACK_REASON_CHARS = 160  # a solver failure's reason is kept to this many characters in the record
MIN_LIMIT_S = 1e-3  # ortools and fast-tsp never get a budget below 1 ms (a floor against a zero limit)
CHILD_REAP_S = 5.0  # after a timed-out LKH child is killed, wait this long for the OS to reap it

# optional solvers: tsp.solver -> (module to import, PyPI package, extra of opal-explore)
OPTIONAL_SOLVERS = {"ortools": ("ortools.constraint_solver.pywrapcp", "ortools", "tsp"),
                    "fast-tsp": ("fast_tsp", "fast-tsp", "tsp")}


@dataclass
class Tour:
    order: list[int]  # node indices after the depot, in visiting order (depot 0 left out)
    cost: float  # open-path cost from the depot
    solver: str  # "trivial" | "exact" | "lkh" | "ortools" | "fast-tsp" | "greedy"
    fallback: str | None = None  # why the configured solver was not used when it should have been


def tour_cost(cost: np.ndarray, order: list[int]) -> float:
    """Cost of the open path 0 -> order[0] -> ... -> order[-1]."""
    if not order:
        return 0.0
    seq = [0, *order]
    return float(sum(cost[a, b] for a, b in zip(seq[:-1], seq[1:], strict=True)))


def nearest_neighbour_order(cost: np.ndarray, nodes) -> list[int]:
    """``nodes`` in nearest-neighbour order from node 0 (ties to the lower index)."""
    left = set(nodes)
    order: list[int] = []
    cur = 0
    while left:
        nxt = min(left, key=lambda j: (cost[cur, j], j))
        order.append(nxt)
        left.discard(nxt)
        cur = nxt
    return order


def greedy_tour(cost: np.ndarray, improve: bool = True, or_opt_passes: int = TspConfig.or_opt_passes) -> list[int]:
    """Nearest neighbour from the depot, then or-opt (move one node elsewhere) while it helps,
    at most ``or_opt_passes`` times over the tour (``tsp.or_opt_passes``)."""
    order = nearest_neighbour_order(cost, range(1, cost.shape[0]))
    if improve and len(order) > 2:
        order = _or_opt(cost, order, or_opt_passes)
    return order


def _or_opt(cost: np.ndarray, order: list[int], max_passes: int) -> list[int]:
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


def integer_costs(cost: np.ndarray, scale: float) -> np.ndarray:
    """The solvers' integer matrix: free return to the depot (column 0 = 0), no path (inf) as
    ten times the largest finite cost, everything times ``scale`` and rounded, zero diagonal."""
    m = np.array(cost, dtype=np.float64)
    m[:, 0] = 0.0  # free return to the depot: the closed tour is an open path
    m[~np.isfinite(m)] = no_path_cost(m)
    return lkh_integers(m, scale)


def no_path_cost(m: np.ndarray) -> float:
    """The finite cost that stands for "no path" (inf) in ``m``: ``NO_PATH_FACTOR`` times its
    largest finite entry, plus 1 (1 when none is finite)."""
    finite = m[np.isfinite(m)]
    return (float(finite.max()) if finite.size else 1.0) * NO_PATH_FACTOR + 1.0


LKH_MAX_COST = 1_000_000  # LKH holds each cost times its precision (100) in a C int, and adds more for an ATSP


def lkh_integers(m: np.ndarray, scale: float) -> np.ndarray:
    """A finite cost matrix as the solvers' integers: times ``scale``, rounded, zero diagonal;
    scaled down further when its largest entry would pass :data:`LKH_MAX_COST` (larger ones
    overflow inside LKH, which then aborts the whole process)."""
    top = float(np.abs(m).max()) if m.size else 0.0
    if top * scale > LKH_MAX_COST:
        scale = LKH_MAX_COST / top
    ints = np.rint(m * scale).astype(np.int64)
    np.fill_diagonal(ints, 0)
    return ints


def _open_order(cost: np.ndarray, tour: list[int], name: str) -> list[int]:
    """A closed tour from a solver as the open order after the depot; RuntimeError when it is
    not a permutation starting at the depot."""
    tour = [int(v) for v in tour]
    if tour and tour[-1] == 0 and len(tour) > 1:
        tour = tour[:-1]
    if tour and tour[0] != 0 and 0 in tour:  # a rotation of the closed tour
        k = tour.index(0)
        tour = tour[k:] + tour[:k]
    if not tour or tour[0] != 0 or sorted(tour) != list(range(cost.shape[0])):
        raise RuntimeError(f"{name} returned a malformed tour {tour!r}")
    return tour[1:]


def _lkh_tour(cost: np.ndarray, cfg: TspConfig) -> list[int]:
    import elkai  # optional at import time: a missing binding is a recorded fallback

    ints = integer_costs(cost, cfg.cost_scale)
    tour = elkai.DistanceMatrix(ints.tolist()).solve_tsp(runs=int(cfg.lkh_runs))
    if tour and tour[0] != 0:
        raise RuntimeError(f"LKH returned a malformed tour {tour!r}")
    return _open_order(cost, tour, "LKH")


def _ortools_tour(cost: np.ndarray, cfg: TspConfig, time_limit_s: float, guided: bool = True) -> list[int]:
    """OR-Tools routing: one vehicle from depot 0 back to it at zero cost, cheapest-arc first
    tour, then guided local search until ``time_limit_s`` (``guided=False``: plain local search
    to its first local optimum, deterministic, bounded by the same limit)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    ints = integer_costs(cost, cfg.cost_scale)
    n = ints.shape[0]
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(ints.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    if guided:
        params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMicroseconds(int(max(MIN_LIMIT_S, time_limit_s) * 1e6))
    solution = routing.SolveWithParameters(params)
    if solution is None and guided:  # the limit ran out before the first tour (a loaded machine)
        return _ortools_tour(cost, cfg, max(cfg.retry_time_limit_ms / 1000.0, time_limit_s), guided=False)
    if solution is None:
        raise RuntimeError("OR-Tools found no tour")
    index, tour = routing.Start(0), []
    while not routing.IsEnd(index):
        tour.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return _open_order(cost, tour, "OR-Tools")


FAST_TSP_MAX = 2**16 - 1  # fast-tsp takes uint16 distances
FAST_TSP_RANGE = 16000  # asymmetric costs are scaled into [M, M + this] (M = this) for fast-tsp


def asymmetric_to_symmetric(c: np.ndarray, m_pair: int, barred: int) -> np.ndarray:
    """The 2n-node symmetric matrix of an n-node asymmetric one (Jonker and Volgenant): node i
    becomes ``in_i = i`` and ``out_i = n + i`` joined by a zero edge; ``out_i``–``in_j`` costs
    ``c[i, j] + m_pair``; in–in and out–out edges cost ``barred``. A tour that pairs each in
    with its out reads as a directed tour of the same order and cost (plus ``n * m_pair``)."""
    n = c.shape[0]
    sym = np.full((2 * n, 2 * n), barred, dtype=np.int64)
    cross = c.astype(np.int64) + m_pair
    sym[n:, :n] = cross  # out_i -> in_j: c[i, j]
    sym[:n, n:] = cross.T  # the same edge read from in_j
    idx = np.arange(n)
    sym[idx, n + idx] = 0
    sym[n + idx, idx] = 0
    np.fill_diagonal(sym, 0)
    return sym


def _fast_tsp_tour(cost: np.ndarray, cfg: TspConfig, time_limit_s: float) -> list[int]:
    """fast-tsp on the 2n transformation of the asymmetric matrix, read back as a directed tour.

    fast-tsp takes 16-bit distances: the costs are scaled into ``[0, FAST_TSP_RANGE]`` (a
    missing path as twice the largest finite cost), ``M = FAST_TSP_RANGE`` and barred edges
    ``2^16 - 1`` (more than two cross edges). That ``M`` is below the sum the exact argument
    needs, so a tour that does not pair every node with its copy is possible in principle: it
    is a recorded fallback (RuntimeError)."""
    import fast_tsp

    n = cost.shape[0]
    m = np.array(cost, dtype=np.float64)
    m[:, 0] = 0.0
    finite = m[np.isfinite(m)]
    top = float(finite.max()) if finite.size else 1.0
    m[~np.isfinite(m)] = 2.0 * top
    ints = np.rint(m * (FAST_TSP_RANGE / max(2.0 * top if (~np.isfinite(cost)).any() else top, 1e-12)))
    ints = ints.astype(np.int64)
    np.fill_diagonal(ints, 0)
    sym = asymmetric_to_symmetric(ints, FAST_TSP_RANGE, FAST_TSP_MAX)
    tour2 = [int(v) for v in fast_tsp.find_tour(sym.astype(np.uint16),
                                                 duration_seconds=max(MIN_LIMIT_S, float(time_limit_s)))]
    k = tour2.index(0)
    tour2 = tour2[k:] + tour2[:k]
    if len(tour2) > 1 and tour2[1] != n:  # the tour walks 0 -> in_j: read it the other way round
        tour2 = [tour2[0], *tour2[:0:-1]]
    order = tour2[0::2]
    if len(tour2) != 2 * n or tour2[1::2] != [v + n for v in order]:
        raise RuntimeError(f"fast-tsp's tour does not pair every node with its copy: {tour2!r}"[:FALLBACK_REASON_CHARS])
    return _open_order(cost, order, "fast-tsp")


def require_solver(name: str) -> None:
    """OpalInputError (one line naming the extra) when the optional solver ``name`` is missing."""
    if name not in OPTIONAL_SOLVERS:
        return
    module, package, extra = OPTIONAL_SOLVERS[name]
    import importlib

    try:
        importlib.import_module(module)
    except ImportError as exc:
        raise OpalInputError(f"tsp.solver = {name} needs the package {package}: "
                             f"pip install 'opal-explore[{extra}]' (in a clone: pip install -e '.[{extra}]')") from exc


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
        proc.join(timeout=CHILD_REAP_S)
    if status != "ok":
        raise RuntimeError(value)
    return value


def solve_open_tour(cost: np.ndarray, cfg: TspConfig, use_lkh: bool = True,
                    timeout_s: float | None = None) -> Tour:
    """The open tour from depot 0 through every other node of the (n, n) cost matrix (seconds
    or metres; inf = no path), by ``cfg.solver``. ``use_lkh=False`` asks for the fast
    approximation (greedy + or-opt) whatever the solver; ``timeout_s`` bounds the solver's wall
    time (LKH in a forked process). A missing optional solver: OpalInputError naming the extra."""
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 1:
        raise ValueError(f"cost matrix must be square and non-empty, got shape {c.shape}")
    n = c.shape[0]
    if n <= 2:
        order = list(range(1, n))
        return Tour(order, tour_cost(c, order), "trivial")
    if not use_lkh or cfg.solver == "greedy":
        order = greedy_tour(c, or_opt_passes=cfg.or_opt_passes)
        return Tour(order, tour_cost(c, order), "greedy")
    if n - 1 <= cfg.exact_max_nodes:
        order = _exact_tour(c)
        return Tour(order, tour_cost(c, order), "exact")
    require_solver(cfg.solver)
    reason = None
    if n > cfg.lkh_max_nodes:
        reason = f"{n} nodes > tsp.lkh_max_nodes"
    else:
        limit_s = (cfg.time_limit_ms if timeout_s is None else min(cfg.one_off_time_limit_ms, 1000.0 * timeout_s)) / 1000.0
        try:
            if cfg.solver == "lkh":
                order = _lkh_tour(c, cfg) if timeout_s is None else _lkh_tour_within(c, cfg, timeout_s)
            elif cfg.solver == "ortools":
                order = _ortools_tour(c, cfg, limit_s)
            elif cfg.solver == "fast-tsp":
                order = _fast_tsp_tour(c, cfg, limit_s)
            else:
                raise OpalInputError(f"unknown tsp.solver {cfg.solver!r}")
            return Tour(order, tour_cost(c, order), cfg.solver)
        except OpalInputError:
            raise
        except Exception as exc:  # noqa: BLE001 - any solver failure is a recorded fallback
            reason = f"{type(exc).__name__}: {exc}"[:FALLBACK_REASON_CHARS]
    order = greedy_tour(c, or_opt_passes=cfg.or_opt_passes)
    return Tour(order, tour_cost(c, order), "greedy", fallback=reason)
