"""DGS compiled per pixel (numba): :func:`dgs_pixels`, the kernel behind :func:`extract.solvers.dgs.dgs`.

Each pixel runs CoSaMP's loop with the group prior to the end in compiled code (no batch bookkeeping),
with the normal-equation solves of :mod:`extract.solvers.kernels`. Selections are O(n) partitions, the
group scores sum in the numpy form's order, so a well-determined problem takes the numpy form's steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import group_energy, normal_solve, workspace


@njit(nogil=True, cache=True)
def _scores(e, w2, radius, rows, cols, z):
    """DGS's scores, as :func:`extract.solvers.dgs.group_scores` (same summation order): the groups laid out
    as planes of ``rows x cols`` (``rows = 1``: a line), neighbours along a row, then along a column."""
    n = len(e)
    for f in range(n):
        v = e[f]
        c = f % cols
        for t in range(1, radius + 1):
            if c - t >= 0:
                v += w2 * e[f - t]
            if c + t < cols:
                v += w2 * e[f + t]
        if rows > 1:
            r = (f // cols) % rows
            for t in range(1, radius + 1):
                if r - t >= 0:
                    v += w2 * e[f - t * cols]
                if r + t < rows:
                    v += w2 * e[f + t * cols]
        z[f] = v


@njit(nogil=True, cache=True)
def _select(z, k, sel):
    """Mark the ``k`` largest positive scores of ``z`` in ``sel`` (ties at the ``k``-th: the first ones)."""
    n = len(z)
    k = min(k, n)
    if k <= 0:
        return
    # the k-th largest by an O(n) partition, not an O(n log n) sort (two selections per iteration)
    kth = -np.partition(-z, k - 1)[k - 1]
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


@njit(nogil=True, cache=True)
def _columns(sel, g, cols):
    """The real columns of the selected groups into ``cols``; returns how many."""
    m = 0
    for f in range(len(sel)):
        if sel[f]:
            for t in range(g):
                cols[m] = g * f + t
                m += 1
    return m


@njit(nogil=True, cache=True)
def dgs_pixels(gram, rows, Aty, yy, X0, K, w2, radius, grid_rows, grid_cols, max_iter, tol, patience,
               allowed, prune_w2, g, ridge):
    """DGS (CoSaMP with the group prior) for every pixel to the end, in the real layout.

    The compiled form of :func:`extract.solvers.dgs.dgs` (groups on a line, or on planes of ``grid_rows x
    grid_cols`` blocks: the operator's ``grid``'s last two axes): same selection, pruning and
    stopping rules, each pixel iterating until it stops (no batch bookkeeping). ``X0`` ``(B, R)`` is the
    warm start (zeros: cold), ``allowed`` ``(B, K_band)`` or ``(0, 0)`` for every group, ``w2`` and
    ``prune_w2`` the squared neighbour weights of selection and pruning, ``tol`` per pixel.

    Returns
    -------
    best : ndarray, shape (B, R)
        The iterate with the smallest residual.
    res : ndarray, shape (B,)
    iters : ndarray of int64, shape (B,)
    """
    B, R = Aty.shape
    band = R // g
    best = np.zeros((B, R))
    res = np.zeros(B)
    iters = np.zeros(B, np.int64)
    start = 0
    for b in range(B):
        nz = 0
        for f in range(band):
            for t in range(g):
                if X0[b, g * f + t] != 0:
                    nz += 1
                    break
        start = max(start, nz)
    cap = (2 * K + max(K, start)) * g  # CoSaMP merges 2K candidates with the current support
    work = workspace(cap)
    cols = np.empty(cap, np.int64)
    c = np.empty(R)
    x = np.empty(R)
    e = np.empty(band)
    z = np.empty(band)
    sel = np.zeros(band, np.bool_)
    use_allowed = allowed.shape[0] > 0
    for b in range(B):
        res[b] = 1.0 if yy[b] > 0 else 0.0
        if not res[b] > tol[b]:
            continue
        G = gram[rows[b]]
        for j in range(R):
            x[j] = X0[b, j]
        stale = 0
        for _ in range(max_iter):
            # the proxy: A^T (y - A x) from A^T y and the Gram rows of x's non-zeros
            for j in range(R):
                c[j] = Aty[b, j]
            for i in range(R):
                if x[i] != 0:
                    xi = x[i]
                    for j in range(R):
                        c[j] -= xi * G[i, j]
            group_energy(c, g, e)
            _scores(e, w2, radius, grid_rows, grid_cols, z)
            if use_allowed:
                for f in range(band):
                    if not allowed[b, f]:
                        z[f] = 0.0
            # merge the 2K best candidates with the current support, least squares on the union
            sel[:] = False
            _select(z, 2 * K, sel)
            for f in range(band):
                for t in range(g):
                    if x[g * f + t] != 0:
                        sel[f] = True
            m = _columns(sel, g, cols)
            if m:
                normal_solve(G, Aty[b], cols, m, ridge, work)
            # prune to the K strongest, least squares on them
            e[:] = 0.0
            for i in range(0, m, g):
                v = 0.0
                for t in range(g):
                    v += work[2][i + t] ** 2
                e[cols[i] // g] = v
            _scores(e, prune_w2, radius, grid_rows, grid_cols, z)
            sel[:] = False
            _select(z, K, sel)
            m = _columns(sel, g, cols)
            fit = normal_solve(G, Aty[b], cols, m, ridge, work) if m else 0.0
            x[:] = 0.0
            for i in range(m):
                x[cols[i]] = work[2][i]
            rn = np.sqrt(max(yy[b] - fit, 0.0) / yy[b])
            iters[b] += 1
            if rn < res[b] * (1 - 1e-9):
                for j in range(R):
                    best[b, j] = x[j]
                res[b] = rn
                stale = 0
            else:
                stale += 1
            if res[b] <= tol[b] or stale >= patience:
                break
    return best, res, iters
