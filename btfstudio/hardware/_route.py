"""2-opt route improvement kernel (numba; imported lazily by :mod:`btfstudio.hardware.plans`)."""
import numpy as np
from numba import njit


@njit(cache=True)
def _dist(route, a, b):
    m = 0.0
    for q in range(route.shape[1]):
        x = abs(route[a, q] - route[b, q])
        if x > m:
            m = x
    return m


@njit(cache=True)
def two_opt_pass(route, idx):
    """One 2-opt pass over ``route`` (N, K) of speed-scaled positions (row 0, the start, stays fixed).

    Distances are Chebyshev (the slowest axis). For each edge (i, i+1) the best reversal of
    route[i+1..j] is applied. Returns (improved, route, idx) with ``idx`` permuted alike.
    """
    n, k = route.shape
    improved = False
    for i in range(0, n - 2):
        dab = _dist(route, i, i + 1)
        best_d = -1e-12
        best_j = -1
        for j in range(i + 2, n):
            dcd = _dist(route, j, j + 1) if j + 1 < n else 0.0
            dac = _dist(route, i, j)
            dbd = _dist(route, i + 1, j + 1) if j + 1 < n else 0.0
            delta = dac + dbd - dab - dcd
            if delta < best_d:
                best_d = delta
                best_j = j
        if best_j > 0:
            a, b = i + 1, best_j
            while a < b:
                for q in range(k):
                    t = route[a, q]
                    route[a, q] = route[b, q]
                    route[b, q] = t
                t2 = idx[a]
                idx[a] = idx[b]
                idx[b] = t2
                a += 1
                b -= 1
            improved = True
    return improved, route, idx


@njit(cache=True)
def nearest_neighbour(Ps, start):
    """Greedy nearest-neighbour order of the rows of ``Ps`` (N, K) (speed-scaled) from ``start`` (K,),
    with the Chebyshev (slowest axis) distance."""
    n, k = Ps.shape
    left = np.ones(n, np.bool_)
    order = np.empty(n, np.int64)
    cur = start.copy()
    for i in range(n):
        best = np.inf
        bj = -1
        for j in range(n):
            if not left[j]:
                continue
            m = 0.0
            for q in range(k):
                x = abs(Ps[j, q] - cur[q])
                if x > m:
                    m = x
                    if m >= best:
                        break
            if m < best:
                best = m
                bj = j
        order[i] = bj
        left[bj] = False
        for q in range(k):
            cur[q] = Ps[bj, q]
    return order
