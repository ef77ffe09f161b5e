"""Compiled per-pixel kernels for the batched solvers (numba): what numpy cannot do without large temporaries.

:func:`support_normal_solve` is the inner step of :func:`extract.solvers.common.lstsq_support`: for every
pixel, gather its support's block of the Gram matrix, add the ridge and solve the normal equations by
Cholesky (LAPACK ``dposv`` from SciPy's ``cython_lapack``, so the same LAPACK numpy uses). numpy's batched
``linalg.solve`` needs the gathered ``(B, s, s)`` blocks in memory first and factorises them by LU (twice the
flops of Cholesky, measured 67% of the paper-scale solve); here each pixel's block lives only in a small
workspace. The kernels release the GIL, so the extraction's threads run them on every core.
"""

from __future__ import annotations

import llvmlite.binding as llvm
import numpy as np
from numba import njit, types
from numba.extending import get_cython_function_address

# LAPACK by symbol name, not by a pointer baked into the code: numba can then cache the compiled kernels
# (the symbols are registered again on every import, before a cached kernel is loaded)
for _name in ("dposv", "dgesv"):
    llvm.add_symbol(f"envmatte_{_name}", get_cython_function_address("scipy.linalg.cython_lapack", _name))
_ptr = types.voidptr
_dposv = types.ExternalFunction("envmatte_dposv", types.void(*(_ptr,) * 8))
_dgesv = types.ExternalFunction("envmatte_dgesv", types.void(*(_ptr,) * 8))


@njit(nogil=True, cache=True)
def _gather(G, cols, m, ridge, A, rhs, Aty_b):
    for i in range(m):
        ci = cols[i]
        rhs[i] = Aty_b[ci]
        for j in range(m):
            A[i * m + j] = G[ci, cols[j]]
        A[i * m + i] += ridge


@njit(nogil=True, cache=True)
def _workspace(size):
    return (np.empty(size * size), np.empty(size * size), np.empty(size), np.empty(size), np.empty(size, np.int32),
            np.array([ord("L")], np.uint8), np.empty(1, np.int32), np.ones(1, np.int32), np.zeros(1, np.int32))


@njit(nogil=True, cache=True)
def _normal(G, Aty_b, cols, m, ridge, work):
    """Solve ``(G[cols, cols] + ridge I) c = Aty_b[cols]`` (Cholesky, LU if that fails); ``c`` is left in
    ``work[2][:m]``. Returns ``c^T Aty_b[cols]``."""
    A, A2, rhs, rhs2, ipiv, uplo, n_, one, info = work
    _gather(G, cols, m, ridge, A, rhs, Aty_b)
    for i in range(m):
        rhs2[i] = rhs[i]
    n_[0] = m
    _dposv(uplo.ctypes.data, n_.ctypes.data, one.ctypes.data, A.ctypes.data, n_.ctypes.data, rhs.ctypes.data,
           n_.ctypes.data, info.ctypes.data)
    if info[0] != 0:
        # not numerically positive definite (a padded or collinear support): LU, as numpy would
        _gather(G, cols, m, ridge, A2, rhs, Aty_b)
        _dgesv(n_.ctypes.data, one.ctypes.data, A2.ctypes.data, n_.ctypes.data, ipiv.ctypes.data, rhs.ctypes.data,
               n_.ctypes.data, info.ctypes.data)
    f = 0.0
    for i in range(m):
        f += rhs[i] * rhs2[i]
    return f


@njit(nogil=True, cache=True)
def support_normal_solve(gram, rows, Aty, S, valid, g, ridge):
    """Least squares of every pixel on its support from the normal equations.

    Parameters
    ----------
    gram : ndarray, shape (P, R, R)
        Gram matrices ``A^T A`` in the real layout (``P = 1``: one shared by every pixel).
    rows : ndarray of int64, shape (B,)
        Which Gram matrix each pixel uses.
    Aty : ndarray, shape (B, R)
    S, valid : ndarray, shape (B, s)
        Each pixel's groups, and which of them are real (the rest is padding).
    g : int
        Reals per group (2 for a complex frequency).
    ridge : float
        Added to the diagonal (as :data:`extract.solvers.common.RIDGE` scaled by ``M``).

    Returns
    -------
    coef : ndarray, shape (B, s * g)
        The solution at each group's reals, 0 at padding.
    fit : ndarray, shape (B,)
        ``c^T A^T y`` at the solution (``||y||^2 - fit`` is the squared residual).
    """
    B, s = S.shape
    size = s * g
    coef = np.zeros((B, size))
    fit = np.zeros(B)
    work = _workspace(size)
    cols = np.empty(size, np.int64)
    where = np.empty(size, np.int64)
    for b in range(B):
        m = 0
        for j in range(s):
            if valid[b, j]:
                for t in range(g):
                    cols[m] = g * S[b, j] + t
                    where[m] = j * g + t
                    m += 1
        if m == 0:
            continue
        fit[b] = _normal(gram[rows[b]], Aty[b], cols, m, ridge, work)
        for i in range(m):
            coef[b, where[i]] = work[2][i]
    return coef, fit


@njit(nogil=True, cache=True)
def residual_energy(gram, rows, Aty, X, g):
    """Energy of every group of ``A^T (y - A X)``, from ``A^T y`` and the Gram rows of each pixel's non-zeros.

    Parameters
    ----------
    gram, rows : ndarray
        As for :func:`support_normal_solve`.
    Aty : ndarray, shape (B, g K)
    X : ndarray, shape (B, K)
        Complex (``g = 2``, interleaved real and imaginary parts in the real layout) or real (``g = 1``);
        sparse in the greedy solvers, so a pixel costs ``nnz x g K``, not a dense forward and adjoint product.

    Returns
    -------
    ndarray, shape (B, K)
        ``sum`` over each group's reals of the correlation squared (``|c_f|^2`` for a complex frequency).
    """
    B, K = X.shape
    R = Aty.shape[1]
    E = np.empty((B, K))
    c = np.empty(R)
    for b in range(B):
        G = gram[rows[b]]
        for j in range(R):
            c[j] = Aty[b, j]
        for f in range(K):
            x = X[b, f]
            if x != 0:
                if g == 2:
                    xr, xi = x.real, x.imag
                    for j in range(R):
                        c[j] -= xr * G[2 * f, j] + xi * G[2 * f + 1, j]
                else:
                    xr = x.real
                    for j in range(R):
                        c[j] -= xr * G[f, j]
        for f in range(K):
            e = 0.0
            for t in range(g):
                e += c[g * f + t] ** 2
            E[b, f] = e
    return E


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
def dgs_pixels(gram, rows, Aty, yy, X0, K, new, w2, radius, grid_rows, grid_cols, max_iter, tol, patience,
               allowed, prune_w2, g, ridge):
    """DGS (CoSaMP with the group prior) for every pixel to the end, in the real layout.

    The compiled form of :func:`extract.solvers.dgs.dgs` (groups on a line, or on planes of ``grid_rows x
    grid_cols`` blocks: the operator's ``grid``'s last two axes): same selection, pruning and
    stopping rules, each pixel iterating until it stops (no batch bookkeeping). ``X0`` ``(B, R)`` is the
    warm start (zeros: cold), ``new`` the candidates merged per iteration (CoSaMP's ``2K``), ``allowed`` ``(B, K_band)`` or ``(0, 0)`` for every group, ``w2`` and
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
    cap = (new + max(K, start)) * g
    work = _workspace(cap)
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
            for f in range(band):
                v = 0.0
                for t in range(g):
                    v += c[g * f + t] ** 2
                e[f] = v
            _scores(e, w2, radius, grid_rows, grid_cols, z)
            if use_allowed:
                for f in range(band):
                    if not allowed[b, f]:
                        z[f] = 0.0
            # merge the `new` best candidates with the current support, least squares on the union
            sel[:] = False
            _select(z, new, sel)
            for f in range(band):
                for t in range(g):
                    if x[g * f + t] != 0:
                        sel[f] = True
            m = _columns(sel, g, cols)
            if m:
                _normal(G, Aty[b], cols, m, ridge, work)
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
            fit = _normal(G, Aty[b], cols, m, ridge, work) if m else 0.0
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
