"""Distances between pixels' sparse marginals, compiled (numba): ``qian-coherent``'s neighbour test (step 3).

A marginal is a pixel's line indices and weights (``(L,)`` each, weight 0 for an unused slot). Two marginals'
1-D Wasserstein distance on the monitor's ``n`` lines is ``sum_p |C_a(p) - C_b(p)|`` over lines ``p``, ``C``
the cumulative weight up to line ``p``: between consecutive lines that either marginal uses, the difference
of the cumulative weights is constant, so it takes ``O(L log L)`` per pair rather than the ``O(n)`` of the
dense cumulative sums (at ``n = 1024``, the dense form was 14% of ``qian-coherent``'s time).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(nogil=True, cache=True)
def w1(ia, wa, ib, wb, n):
    """``sum_{p < n} |C_a(p) - C_b(p)|`` of marginals ``(ia, wa)`` and ``(ib, wb)`` (module docstring)."""
    m = len(ia) + len(ib)
    pos = np.empty(m, np.int64)
    dw = np.empty(m)
    k = 0
    for a in range(len(ia)):
        if wa[a] != 0.0:
            pos[k], dw[k] = max(ia[a], 0), wa[a]
            k += 1
    for b in range(len(ib)):
        if wb[b] != 0.0:
            pos[k], dw[k] = max(ib[b], 0), -wb[b]
            k += 1
    order = np.argsort(pos[:k], kind="mergesort")
    total, diff = 0.0, 0.0
    for e in range(k):
        q = order[e]
        diff += dw[q]
        end = pos[order[e + 1]] if e + 1 < k else n
        total += abs(diff) * (end - pos[q])
    return total


@njit(nogil=True, cache=True)
def neighbour_spread(px, rows, lookup, index, weight, n):
    """For each pixel ``px`` (flat image positions; ``rows``: their rows of ``index`` / ``weight``, the
    first pass's marginals of every pixel, ``lookup``: the image of those rows, -1 where none): the median
    distance (:func:`w1`) from its marginal to its 8 neighbours' (those with weight), the median distance
    between those neighbours, and how many there are. Pixels with fewer than 3 such neighbours get NaN."""
    h, w = lookup.shape
    P = len(px)
    own = np.full(P, np.nan)
    apart = np.full(P, np.nan)
    count = np.zeros(P, np.int64)
    near = np.empty(8, np.int64)
    d_own = np.empty(8)
    d_apart = np.empty(28)
    for i in range(P):
        y, x = px[i] // w, px[i] % w
        k = 0
        for yy in range(max(0, y - 1), min(h, y + 2)):
            for xx in range(max(0, x - 1), min(w, x + 2)):
                r = lookup[yy, xx]
                if r >= 0 and r != rows[i] and weight[r].sum() > 0:
                    near[k] = r
                    k += 1
        count[i] = k
        if k < 3:
            continue
        for a in range(k):
            d_own[a] = w1(index[near[a]], weight[near[a]], index[rows[i]], weight[rows[i]], n)
        q = 0
        for a in range(k):
            for b in range(a + 1, k):
                d_apart[q] = w1(index[near[a]], weight[near[a]], index[near[b]], weight[near[b]], n)
                q += 1
        own[i] = np.median(d_own[:k])
        apart[i] = np.median(d_apart[:q])
    return own, apart, count
