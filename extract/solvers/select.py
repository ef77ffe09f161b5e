"""The ``k`` largest of a few hundred scores, compiled (numba): CoSaMP's two selections per iteration.

numba's ``np.partition`` costs 5-9 us on 512 scores whatever ``k`` and was half of every DGS iteration at
``K = 1`` (measured 2026-12-15 on paper-scale batches); these take 0.5-4 us and return the same selection
(``benchmarks/dgs_kernel.py``).
"""

from __future__ import annotations

from numba import njit

#: Above this many kept scores :func:`kth_largest` partitions instead of inserting (insertion costs ``O(n k)``
#: at worst; measured on 512 proxy energies, 2026-12-15: insertion 0.5 / 2.3 us at k = 1 / 18, the
#: partitions about 2-4 us at any k, numba's ``np.partition`` 6-9 us)
INSERT_MAX = 16


@njit(nogil=True, cache=True)
def kth_largest(z, n, k, buf):
    """The ``k``-th largest of ``z[:n]`` counting repeats (``1 <= k <= n``), ``buf`` a scratch of ``n`` or more.

    For small ``k`` the ``k`` largest so far are kept sorted in ``buf`` (a score enters only when it beats the
    smallest of them, so this is near ``O(n)``), otherwise a quickselect on a copy whose partitions swap
    unconditionally and advance by the comparison (no branch to mispredict on the scores' order): the same
    value either way.
    """
    if k > INSERT_MAX:
        return quickselect(z, n, k, buf)
    filled = 0
    for f in range(n):
        v = z[f]
        if filled < k:
            i = filled
            filled += 1
        elif v > buf[k - 1]:
            i = k - 1
        else:
            continue
        while i > 0 and buf[i - 1] < v:
            buf[i] = buf[i - 1]
            i -= 1
        buf[i] = v
    return buf[k - 1]


@njit(nogil=True, cache=True)
def quickselect(z, n, k, buf):
    """:func:`kth_largest` by a three-way quickselect (larger, equal, smaller than a median-of-three pivot)."""
    for i in range(n):
        buf[i] = z[i]
    lo, hi, t = 0, n, k - 1
    while hi - lo > 1:
        a, b, c = buf[lo], buf[(lo + hi) // 2], buf[hi - 1]
        p = max(min(a, b), min(max(a, b), c))
        j = lo
        for i in range(lo, hi):
            v = buf[i]
            buf[i] = buf[j]
            buf[j] = v
            j += v > p
        e = j
        for i in range(j, hi):
            v = buf[i]
            buf[i] = buf[e]
            buf[e] = v
            e += v == p
        if t < j:
            hi = j
        elif t < e:
            return p
        else:
            lo = e
    return buf[t]


@njit(nogil=True, cache=True)
def mark_largest(z, n, k, sel, buf):
    """Mark the ``k`` largest positive scores of ``z[:n]`` in ``sel`` (ties at the ``k``-th: the first ones)."""
    k = min(k, n)
    if k <= 0:
        return
    kth = kth_largest(z, n, k, buf)
    taken = 0
    for f in range(n):
        if z[f] > kth and z[f] > 0:
            sel[f] = True
            taken += 1
    for f in range(n):
        if taken >= k:
            break
        if z[f] == kth and z[f] > 0:
            sel[f] = True
            taken += 1
