"""Compiled per-pixel kernels for the batched solvers (numba): what numpy cannot do without large temporaries.

:func:`support_normal_solve` is the inner step of :func:`extract.solvers.common.lstsq_support`: for every
pixel, gather its support's block of the Gram matrix, add the ridge and solve the normal equations by
Cholesky (LAPACK ``dpotrf`` and BLAS ``dtrsv`` from SciPy's ``cython_lapack`` / ``cython_blas``, so the
same LAPACK numpy uses). numpy's batched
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
for _lib, _name in (("lapack", "dpotrf"), ("lapack", "dgesv"), ("blas", "dtrsv")):
    llvm.add_symbol(f"envmatte_{_name}", get_cython_function_address(f"scipy.linalg.cython_{_lib}", _name))
_ptr = types.voidptr
_dpotrf = types.ExternalFunction("envmatte_dpotrf", types.void(*(_ptr,) * 5))
_dgesv = types.ExternalFunction("envmatte_dgesv", types.void(*(_ptr,) * 8))
_dtrsv = types.ExternalFunction("envmatte_dtrsv", types.void(*(_ptr,) * 8))
#: LAPACK's character arguments: lower, no transpose (also: non-unit diagonal), transpose
_CHARS = np.array([ord("L"), ord("N"), ord("T")], np.uint8)


@njit(nogil=True, cache=True)
def _cholesky_solve(A, rhs, n_, one, info, chars):
    """Solve ``A x = rhs`` (``n_[0]`` unknowns, ``A`` symmetric, destroyed) by ``dpotrf`` and two ``dtrsv``;
    ``x`` replaces ``rhs``. ``info[0]`` is LAPACK's (non-zero: not positive definite).

    ``dposv``'s own solve (``dpotrs``) goes through the matrix-matrix ``dtrsm`` and cost a quarter of
    ``dposv`` at 150 unknowns (measured 2026-12-15); with one right-hand side ``dtrsv`` does the same work.
    """
    L, N, T = chars[0:1], chars[1:2], chars[2:3]
    _dpotrf(L.ctypes.data, n_.ctypes.data, A.ctypes.data, n_.ctypes.data, info.ctypes.data)
    if info[0] != 0:
        return
    _dtrsv(L.ctypes.data, N.ctypes.data, N.ctypes.data, n_.ctypes.data, A.ctypes.data, n_.ctypes.data,
           rhs.ctypes.data, one.ctypes.data)
    _dtrsv(L.ctypes.data, T.ctypes.data, N.ctypes.data, n_.ctypes.data, A.ctypes.data, n_.ctypes.data,
           rhs.ctypes.data, one.ctypes.data)


@njit(nogil=True, cache=True)
def _lu_solve(A, rhs, ipiv, n_, one, info):
    """Solve ``A x = rhs`` by LU (``dgesv``, ``A`` destroyed): where Cholesky found ``A`` not numerically
    positive definite (a padded or collinear support), as numpy would; ``x`` replaces ``rhs``."""
    _dgesv(n_.ctypes.data, one.ctypes.data, A.ctypes.data, n_.ctypes.data, ipiv.ctypes.data, rhs.ctypes.data,
           n_.ctypes.data, info.ctypes.data)


@njit(nogil=True, cache=True)
def _gather(G, cols, m, ridge, A, rhs, Aty_b, lower):
    """``G[cols, cols] + ridge I`` into ``A`` (row-major) and ``Aty_b[cols]`` into ``rhs``; ``lower``: only the
    entries ``dpotrf('L')`` and ``dtrsv('L')`` read (``A[i, j]``, ``j >= i``: the column-major lower triangle),
    half the scattered reads of ``G``."""
    for i in range(m):
        ci = cols[i]
        rhs[i] = Aty_b[ci]
        for j in range(i if lower else 0, m):
            A[i * m + j] = G[ci, cols[j]]
        A[i * m + i] += ridge


@njit(nogil=True, cache=True)
def _gather_tables(T, fr, cols, m, ridge, A, rhs, Aty_b):
    """:func:`_gather`'s lower triangle for a frequency operator's support of whole groups (``cols`` pairs
    ``2f, 2f + 1``), from its tables ``T`` (:attr:`extract.operators.FrequencyOperator.gram_tables`).

    A frequency's two columns are ``cos`` and ``-sin`` of ``2 pi f t / N``, so each 2 x 2 block of two
    frequencies is half a sum or difference of ``C(d) = sum_t cos(2 pi d t / N)`` and ``S(d)`` at ``d = f1 -+
    f2``: four reads of a table of ``6N`` doubles (in the core's cache) instead of four scattered reads of the
    ``(2K)^2`` matrix (8 MB at n = 1024, 32 MB at 2048): the gathers were 15% of the kernel's samples.
    """
    off = T.shape[1] // 3
    C, S = T[0], T[1]
    for i in range(0, m, 2):
        f1 = fr[cols[i] >> 1]
        rhs[i], rhs[i + 1] = Aty_b[cols[i]], Aty_b[cols[i + 1]]
        for j in range(i, m, 2):
            f2 = fr[cols[j] >> 1]
            dm, dp = f1 - f2 + off, f1 + f2 + off
            cm, cp, sm, sp = C[dm], C[dp], S[dm], S[dp]
            A[i * m + j] = 0.5 * (cm + cp)  # cos f1 . cos f2
            A[i * m + j + 1] = 0.5 * (sm - sp)  # cos f1 . -sin f2
            A[(i + 1) * m + j + 1] = 0.5 * (cm - cp)  # sin f1 . sin f2
            if j > i:
                A[(i + 1) * m + j] = -0.5 * (sm + sp)  # -sin f1 . cos f2
        A[i * m + i] += ridge
        A[(i + 1) * m + i + 1] += ridge


@njit(nogil=True, cache=True)
def workspace(size):
    """Arrays one pixel's solves of up to ``size`` unknowns reuse: the matrix (twice: Cholesky's input is
    destroyed, LU may need it again), right-hand side and its copy, pivots, and LAPACK's scalar arguments (the
    order, the increment 1, the status)."""
    return (np.empty(size * size), np.empty(size * size), np.empty(size), np.empty(size), np.empty(size, np.int32),
            np.empty(1, np.int32), np.ones(1, np.int32), np.zeros(1, np.int32))


@njit(nogil=True, cache=True)
def normal_solve(G, T, fr, Aty_b, cols, m, ridge, work):
    """Solve ``(G[cols, cols] + ridge I) c = Aty_b[cols]`` (Cholesky, LU if that fails); ``c`` is left in
    ``work[2][:m]``. Returns ``c^T Aty_b[cols]``. ``T`` with columns: ``G``'s tables, where ``cols`` are whole
    groups of a frequency operator (:func:`_gather_tables`); ``T`` of shape ``(2, 0)``: ``G`` alone."""
    A, A2, rhs, rhs2, ipiv, n_, one, info = work
    if T.shape[1] > 0:
        _gather_tables(T, fr, cols, m, ridge, A, rhs, Aty_b)
    else:
        _gather(G, cols, m, ridge, A, rhs, Aty_b, True)
    for i in range(m):
        rhs2[i] = rhs[i]
    n_[0] = m
    _cholesky_solve(A, rhs, n_, one, info, _CHARS)
    if info[0] != 0:
        _gather(G, cols, m, ridge, A2, rhs, Aty_b, False)
        _lu_solve(A2, rhs, ipiv, n_, one, info)
    f = 0.0
    for i in range(m):
        f += rhs[i] * rhs2[i]
    return f


@njit(nogil=True, cache=True)
def frame_workspace(M, N):
    """Arrays :func:`frame_solve` reuses for ``M`` frames of period ``N``: ``h``, the frames' Gram matrix (twice,
    for the LU fallback), the right-hand side, pivots."""
    return np.empty(N), np.empty(M * M), np.empty(M * M), np.empty(M), np.empty(M, np.int32)


@njit(nogil=True, cache=True)
def _frame_gram(ctab, omega, cols, m, ridge, h, D, lower):
    """``A_S A_S^T + ridge I`` (``M x M``) of a support of whole frequency groups (``cols`` pairs ``2f, 2f + 1``).

    A frequency's two columns are ``cos`` and ``-sin`` of ``2 pi f t / N``, so their part of ``A_S A_S^T`` at
    frames ``t_p, t_q`` is ``cos(2 pi f (t_p - t_q) / N)``: the whole matrix is ``h(t_p - t_q mod N)`` with
    ``h(d) = sum_{f in S} cos(2 pi f d / N)``, summed from the table ``ctab[f, d]`` in ``|S| N / 2`` additions
    instead of the ``M^2 |S|`` of the product.
    """
    N, M = ctab.shape[1], len(omega)
    half = N // 2 + 1  # h(N - d) = h(d): half the table's columns are all of h
    h[:half] = 0.0
    for i in range(0, m, 2):
        row = ctab[cols[i] // 2]
        for d in range(half):
            h[d] += row[d]
    for p in range(M):
        # Cholesky reads one triangle (see _gather); LU (the fallback) the whole matrix
        for q in range(p if lower else 0, M):
            d = omega[p] - omega[q]
            d = d + N if d < 0 else d
            D[p * M + q] = h[min(d, N - d)]
        D[p * M + p] += ridge


@njit(nogil=True, cache=True)
def frame_solve(ctab, omega, AT, y_b, cols, m, ridge, out, fw, work):
    """``(A_S^T A_S + ridge I)^{-1} A_S^T y`` by the frames' side: ``A_S^T (A_S A_S^T + ridge I)^{-1} y``.

    The same solution (the push-through identity), from an ``M x M`` system instead of an ``m x m`` one:
    cheaper where a support has more unknowns than frames (CoSaMP's merged support near ``K_max``), and
    better conditioned there (``A_S A_S^T`` has full rank, ``A_S^T A_S`` only the ridge in ``m - M``
    directions). ``ctab`` ``(K_band, N)``: ``cos(2 pi f d / N)`` per band frequency; ``AT`` ``(2 K_band,
    M)``: the real matrix's transpose. The solution is left in ``out[:m]``; ``work`` (:func:`workspace`) lends
    LAPACK's scalar arguments.
    """
    h, D, D2, u, ipiv = fw
    n_, one, info = work[5], work[6], work[7]
    M = len(omega)
    _frame_gram(ctab, omega, cols, m, ridge, h, D, True)
    for p in range(M):
        u[p] = y_b[p]
    n_[0] = M
    _cholesky_solve(D, u, n_, one, info, _CHARS)
    if info[0] != 0:
        _frame_gram(ctab, omega, cols, m, ridge, h, D2, False)
        for p in range(M):
            u[p] = y_b[p]
        _lu_solve(D2, u, ipiv, n_, one, info)
    for i in range(m):
        row = AT[cols[i]]
        v = 0.0
        for p in range(M):
            v += row[p] * u[p]
        out[i] = v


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
    work = workspace(size)
    cols = np.empty(size, np.int64)
    where = np.empty(size, np.int64)
    dense, freqs = np.zeros((2, 0)), np.zeros(0, np.int64)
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
        fit[b] = normal_solve(gram[rows[b]], dense, freqs, Aty[b], cols, m, ridge, work)
        for i in range(m):
            coef[b, where[i]] = work[2][i]
    return coef, fit


@njit(nogil=True, cache=True)
def group_energy(c, g, out):
    """``out[f] = sum_t c[g f + t]^2``: each group's energy from its ``g`` reals."""
    for f in range(len(out)):
        e = 0.0
        for t in range(g):
            e += c[g * f + t] ** 2
        out[f] = e
