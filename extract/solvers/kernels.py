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
def workspace(size):
    """Arrays one pixel's solves of up to ``size`` unknowns reuse: the matrix (twice: Cholesky's input is
    destroyed, LU may need it again), right-hand side and its copy, pivots, and LAPACK's scalar arguments."""
    return (np.empty(size * size), np.empty(size * size), np.empty(size), np.empty(size), np.empty(size, np.int32),
            np.array([ord("L")], np.uint8), np.empty(1, np.int32), np.ones(1, np.int32), np.zeros(1, np.int32))


@njit(nogil=True, cache=True)
def normal_solve(G, Aty_b, cols, m, ridge, work):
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
    work = workspace(size)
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
        fit[b] = normal_solve(gram[rows[b]], Aty[b], cols, m, ridge, work)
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
