"""A point-to-point shortest path on a small boolean block grid (FALCON's connectivity-graph edge
lengths, strategies/falcon.py): the straight segment when it stays inside, else A* with the
straight-line heuristic (admissible and consistent
for 26-connected moves that cost their length), stops at the goal."""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _block_dijkstra(mask, si, sj, sk, gi, gj, gk, res):  # pragma: no cover - compiled
    nx, ny, nz = mask.shape
    dist = np.full(nx * ny * nz, np.inf)
    s = (si * ny + sj) * nz + sk
    g = (gi * ny + gj) * nz + gk
    dist[s] = 0.0
    done = np.zeros(nx * ny * nz, dtype=np.bool_)
    heap = [(0.0, s)]
    while heap:
        _, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        d = dist[u]
        if u == g:
            return d
        i = u // (ny * nz)
        j = (u // nz) % ny
        k = u % nz
        for di in range(-1, 2):
            a = i + di
            if a < 0 or a >= nx:
                continue
            for dj in range(-1, 2):
                b = j + dj
                if b < 0 or b >= ny:
                    continue
                for dk in range(-1, 2):
                    c = k + dk
                    if c < 0 or c >= nz or (di == 0 and dj == 0 and dk == 0):
                        continue
                    if not mask[a, b, c]:
                        continue
                    v = (a * ny + b) * nz + c
                    nd = d + res * math.sqrt(di * di + dj * dj + dk * dk)
                    if nd < dist[v]:
                        dist[v] = nd
                        h = res * math.sqrt((a - gi) ** 2 + (b - gj) ** 2 + (c - gk) ** 2)
                        heapq.heappush(heap, (nd + h * 1.000001, v))  # ties: the deeper node first
    return np.inf


def line_of_sight(mask: np.ndarray, a, b) -> bool:
    """Do the blocks along the segment between the centres of blocks ``a`` and ``b`` (sampled
    every half block) all lie in ``mask``?"""
    pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = int(math.ceil(2.0 * float(np.linalg.norm(pb - pa)))) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    idx = np.rint(pa + t * (pb - pa)).astype(np.int64)
    return bool(mask[idx[:, 0], idx[:, 1], idx[:, 2]].all())


def block_path_length(mask: np.ndarray, a, b, res: float) -> float:
    """Path length (m, ``res`` per block) from block ``a`` to block ``b`` through the True blocks
    of ``mask`` (3D bool): the straight segment when it stays in the mask, else the shortest
    26-connected path; inf when there is none."""
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    a = [int(v) for v in a]
    b = [int(v) for v in b]
    if not (m[a[0], a[1], a[2]] and m[b[0], b[1], b[2]]):
        return math.inf
    if line_of_sight(m, a, b):
        return float(np.linalg.norm(np.subtract(a, b))) * float(res)
    return float(_block_dijkstra(m, a[0], a[1], a[2], b[0], b[1], b[2], float(res)))
