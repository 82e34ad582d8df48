"""The compiled pieces of FALCON's SOP (planning/sop.py): the staged subset DP over the local
frontiers along the coverage-path chain, exact, and the nearest-neighbour + or-opt path that
stands in for FALCON's time-limited branch and bound when the frontiers are too many for it.

The SOP's nodes: the drone (start), frontiers 0..m-1 (free to go anywhere) and the chain nodes
C_1..C_L (in their order); at least one frontier before C_1, the path open after its last node.
Costs: ``first`` (m,) drone -> frontier, ``pair`` (m, m) frontier -> frontier, ``f_chain`` (m, L)
frontier <-> C_k (either way), ``seg`` (L - 1,) C_k -> C_k+1.

The DP runs in stages, one per chain node: ``dp[mask, col]`` is the cheapest path with the
frontiers of ``mask`` visited that stands at frontier ``col`` (col < m) or at the stage's chain
node (col = m). A stage is a Held-Karp over masks in increasing order (every submask is final
before its supersets extend it); ties keep the first (lowest) column, and an update must beat
the kept cost by more than :data:`TIE`, so the result is the order the numpy version (before
2026-12-21) gave. Parent columns are kept per stage as int8 (m + 1 <= 17): the tables are
(L + 1) * 2^m * (m + 1) bytes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

TIE = 1e-12  # an update must be cheaper by more than this (float noise never reorders a tie)


@njit(cache=True, nogil=True)
def hk_stage(dp, pair, from_node, parent):  # pragma: no cover - compiled
    """One stage's Held-Karp, in place: ``dp`` (2^m, m + 1) holds the stage's starting states,
    ``from_node`` (m,) the hop from the stage's chain node (column m) to each frontier (inf: no
    chain node, the first stage); ``parent`` (2^m, m + 1) int8, all -1, gets each improved
    state's previous column."""
    size, width = dp.shape
    m = width - 1
    for mask in range(size - 1):  # the full mask has no frontier left to add
        at_node = dp[mask, m] < np.inf
        live = at_node
        for c in range(m):
            if dp[mask, c] < np.inf:
                live = True
                break
        if not live:
            continue
        for j in range(m):
            if (mask >> j) & 1:
                continue
            best = np.inf
            arg = 0
            for c in range(m):  # only visited frontiers hold finite costs
                if (mask >> c) & 1:
                    v = dp[mask, c] + pair[c, j]
                    if v < best:
                        best = v
                        arg = c
            if at_node:
                v = dp[mask, m] + from_node[j]
                if v < best:
                    best = v
                    arg = m
            new = mask | (1 << j)
            if best < dp[new, j] - TIE:
                dp[new, j] = best
                parent[new, j] = arg


@njit(cache=True, nogil=True)
def chain_dp(first, pair, f_chain, seg):  # pragma: no cover - compiled
    """The SOP, exact. Returns (cost, visit, stage): the frontiers in the order the path visits
    them and, for each, the number of chain nodes passed before it (0: the local tour)."""
    m = first.shape[0]
    L = f_chain.shape[1]
    size = 1 << m
    full = size - 1
    width = m + 1
    parents = np.full((L + 1, size, width), -1, dtype=np.int8)
    exits = np.zeros((L, size), dtype=np.int8)  # per stage: the column it left from towards C_s
    dp = np.full((size, width), np.inf)
    nxt = np.empty((size, width))
    for j in range(m):
        dp[1 << j, j] = first[j]
    hk_stage(dp, pair, np.full(m, np.inf), parents[0])
    for s in range(1, L + 1):
        step = seg[s - 2] if s >= 2 else np.inf  # C_{s-1} -> C_s; none from the drone
        nxt[:] = np.inf
        for mask in range(1 if s == 1 else 0, size):  # a frontier before C_1
            best = np.inf
            arg = 0
            for c in range(m):
                v = dp[mask, c] + f_chain[c, s - 1]
                if v < best:
                    best = v
                    arg = c
            v = dp[mask, m] + step
            if v < best:
                best = v
                arg = m
            exits[s - 1, mask] = arg
            nxt[mask, m] = best
        dp, nxt = nxt, dp
        hk_stage(dp, pair, f_chain[:, s - 1].copy(), parents[s])
    col = 0
    for c in range(1, width):
        if dp[full, c] < dp[full, col]:
            col = c
    total = dp[full, col]
    visit = np.full(m, -1, dtype=np.int64)
    stage = np.full(m, -1, dtype=np.int64)
    pos = m
    mask = full
    for s in range(L, -1, -1):
        while col != m and col != -1:
            pos -= 1
            visit[pos] = col
            stage[pos] = s
            prev = parents[s, mask, col]
            mask &= ~(1 << col)
            col = prev
        if s == 0:
            break
        col = exits[s - 1, mask]
    return total, visit, stage


@njit(cache=True, nogil=True, inline="always")
def _hop(a, b, first, pair, f_chain, seg, m):  # pragma: no cover - compiled
    """The cost a -> b of the greedy path's nodes: -1 the drone, 0..m-1 frontiers, m + k the
    chain node C_{k+1}; a chain node reaches only the next one, the drone only frontiers."""
    if a < 0:
        return first[b] if b < m else np.inf
    if a < m:
        return pair[a, b] if b < m else f_chain[a, b - m]
    if b < m:
        return f_chain[b, a - m]
    return seg[a - m] if b == a + 1 else np.inf


@njit(cache=True, nogil=True)
def _seq_cost(seq, first, pair, f_chain, seg, m):  # pragma: no cover - compiled
    c = 0.0
    prev = -1
    for x in seq:
        c += _hop(prev, x, first, pair, f_chain, seg, m)
        prev = x
    return c


@njit(cache=True, nogil=True)
def chain_greedy(first, pair, f_chain, seg, max_passes, max_segment):  # pragma: no cover - compiled
    """The SOP by nearest neighbour from the drone (the nearest of the frontiers left and the next
    chain node; a frontier first; ties: the lowest index, frontiers before the chain node), then
    at most ``max_passes`` or-opt passes: each frontier run of 1..``max_segment`` nodes, forwards
    or reversed, moves to the gap that shortens the path most (applied at once, the pass goes
    on). Returns (cost, seq): seq the node ids of :func:`_hop` along the path."""
    m = first.shape[0]
    L = f_chain.shape[1]
    n = m + L
    seq = np.empty(n, dtype=np.int64)
    left = np.ones(m, dtype=np.bool_)
    cur = -1
    k = 0  # the next chain node
    for t in range(n):
        best = np.inf
        arg = -1
        for j in range(m):
            if left[j]:
                v = _hop(cur, j, first, pair, f_chain, seg, m)
                if v < best or arg == -1:
                    best = v
                    arg = j
        if k < L and cur >= 0:
            v = _hop(cur, m + k, first, pair, f_chain, seg, m)
            if v < best or arg == -1:
                arg = m + k
        if arg < m:
            left[arg] = False
        else:
            k += 1
        seq[t] = arg
        cur = arg
    work = np.empty(n, dtype=np.int64)
    for _ in range(max_passes):
        improved = False
        for ln in range(1, max_segment + 1):
            i = 0
            while i + ln <= n:
                ok = True
                for q in range(i, i + ln):
                    if seq[q] >= m:
                        ok = False
                        break
                if not ok or (i == 0 and seq[ln] >= m):  # a frontier stays first (L >= 1: seq[ln] exists)
                    i += 1
                    continue
                a = seq[i - 1] if i > 0 else -1
                b = seq[i + ln] if i + ln < n else -2
                s0, s1 = seq[i], seq[i + ln - 1]
                inner_f, inner_r = 0.0, 0.0
                for q in range(i, i + ln - 1):
                    inner_f += pair[seq[q], seq[q + 1]]
                    inner_r += pair[seq[q + 1], seq[q]]
                removed = _hop(a, s0, first, pair, f_chain, seg, m) + inner_f
                if b != -2:
                    removed += _hop(s1, b, first, pair, f_chain, seg, m) - _hop(a, b, first, pair, f_chain, seg, m)
                best_gain = TIE
                best_at = -1
                best_rev = False
                for g in range(n - ln + 1):  # the rest without the run; gap g lies before rest[g]
                    ga = -1 if g == 0 else (seq[g - 1] if g - 1 < i else seq[g - 1 + ln])
                    gb = -2 if g == n - ln else (seq[g] if g < i else seq[g + ln])
                    for rev in (False, True):
                        if g == i and not rev:
                            continue  # its own place
                        h0, h1 = (s1, s0) if rev else (s0, s1)
                        add = _hop(ga, h0, first, pair, f_chain, seg, m) + (inner_r if rev else inner_f)
                        if gb != -2:
                            add += _hop(h1, gb, first, pair, f_chain, seg, m) - _hop(ga, gb, first, pair, f_chain, seg, m)
                        gain = removed - add
                        if gain > best_gain:
                            best_gain, best_at, best_rev = gain, g, rev
                if best_at >= 0:
                    w = 0
                    for g in range(n - ln + 1):
                        if g == best_at:
                            for q in range(ln):
                                work[w] = seq[i + ln - 1 - q] if best_rev else seq[i + q]
                                w += 1
                        if g < n - ln:
                            work[w] = seq[g] if g < i else seq[g + ln]
                            w += 1
                    seq[:] = work
                    improved = True
                i += 1
        if not improved:
            break
    return _seq_cost(seq, first, pair, f_chain, seg, m), seq
