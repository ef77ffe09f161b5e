"""Batched pieces shared by the solvers: their result record, least squares on per-pixel supports."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import ThreadpoolController

from .kernels import support_normal_solve

#: Ridge added to normal equations: keeps padded or collinear columns harmless.
RIDGE = 1e-12


@dataclass(frozen=True)
class SolverResult:
    """What every solver of Eq. (3) returns for a batch of ``B`` pixels.

    Attributes
    ----------
    X : ndarray, shape (B, K_band), complex
        The recovered frequency content.
    residual : ndarray, shape (B,)
        Relative residual ``||y - A X|| / ||y||`` (0 for an all-zero signal).
    iterations : ndarray of int, shape (B,)
        Iterations (or solver calls) each pixel took.
    capped : ndarray of bool, shape (B,)
        True where the fit still improved at the largest sparsity the ``M``
        frames determine (too few frames); False where a solver has no such limit.
    info : dict
        Solver-specific diagnostics (e.g. AdaDGS's ``K`` per pixel).
    """

    X: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    capped: np.ndarray
    info: dict = field(default_factory=dict)

    @classmethod
    def of(cls, X, residual, iterations=None, capped=None, **info) -> SolverResult:
        """A record with zero iterations and nothing capped unless given."""
        B = len(X)
        return cls(X=X, residual=np.asarray(residual, dtype=float),
                   iterations=np.zeros(B, dtype=int) if iterations is None else np.asarray(iterations),
                   capped=np.zeros(B, dtype=bool) if capped is None else np.asarray(capped, dtype=bool), info=info)


def noise_target(noise, B: int, tol: float = 0.0) -> np.ndarray:
    """Per-pixel residual a fit should stop at: ``max(tol, noise)`` (``noise`` None: ``tol``).

    ``noise`` is the relative residual the camera's noise alone leaves in each
    pixel's signal (``sqrt(M) sigma / ||y||``): fitting below it fits noise.
    """
    if noise is None:
        return np.full(B, float(tol))
    noise = np.broadcast_to(np.asarray(noise, dtype=float), (B,))
    if np.any(np.isnan(noise)) or np.any(noise < 0):
        msg = f"noise must be non-negative relative residuals, one per pixel; got {noise!r}"
        raise ValueError(msg)
    return np.maximum(float(tol), noise)


def residual(op, y: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Relative residual ``||y - A X|| / ||y||`` per pixel (0 for an all-zero signal)."""
    r = np.linalg.norm(y - op.forward(X), axis=1)
    ny = np.linalg.norm(y, axis=1)
    return np.where(ny > 0, r / np.where(ny > 0, ny, 1.0), 0.0)


def support_indices(mask: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pad every pixel's support (boolean ``(B, K)``) to ``size`` indices.

    Returns ``(S, valid)``: ``S`` ``(B, size)`` group indices, ``valid`` marks
    the real ones (padding points at unselected groups and is masked out).
    """
    size = min(size, mask.shape[1])
    if size == mask.shape[1]:
        order = np.broadcast_to(np.arange(size), mask.shape).copy()
    else:
        # selected groups first (any order); argpartition is O(K), a sort would be O(K log K)
        order = np.argpartition(~mask, size - 1, axis=1)[:, :size]
    valid = np.take_along_axis(mask, order, axis=1)
    return order, valid


@functools.cache
def _blas_controller():
    return ThreadpoolController()


def one_blas_thread():
    """A context holding BLAS and LAPACK to one thread: the compiled solves' small factorisations only contend
    with their own threads (an extraction's workers already use every core)."""
    return _blas_controller().limit(limits=1, user_api="blas")


def lstsq_support(op, y: np.ndarray, mask: np.ndarray, with_residual: bool = False, Aty=None, yy=None):
    """Least squares of every pixel's signal on its own support of complex groups.

    Works on the normal equations gathered from the operator's Gram matrix, so
    the cost per pixel depends on the support size, not on ``M``.

    Parameters
    ----------
    op : FrequencyOperator or BlockOperator
    y : ndarray, shape (B, M)
    mask : ndarray of bool, shape (B, K)
        Groups (complex frequencies, or real block weights) each pixel may use.
    with_residual : bool
        Also return the relative residual, from the normal equations
        (``||y - A c||^2 = ||y||^2 - c^T A^T y`` at the solution).
    Aty, yy : ndarray, optional
        ``op.real_adjoint(y)`` and ``||y||^2`` per pixel, if already computed.

    Returns
    -------
    X : ndarray, shape (B, K), ``op.dtype``
        Zero outside each support.
    residual : ndarray, shape (B,)
        Only with ``with_residual``.
    """
    B, K = mask.shape
    g = op.group_size
    Aty = op.real_adjoint(y) if Aty is None else Aty
    yy = np.einsum("bm,bm->b", y, y) if yy is None else yy
    size = int(mask.sum(axis=1).max()) if B else 0
    X = np.zeros((B, K), dtype=op.dtype)
    fit = np.zeros(B)
    if size:
        S, valid = support_indices(mask, size)
        ridge = RIDGE * y.shape[1]  # relative to diag(G) ~ M / 2
        if hasattr(op, "gram_rows"):
            gram, rows = op.gram_rows(B)
            with one_blas_thread():  # LAPACK's own threads on a 100-column factorisation only contend
                coef, fit = support_normal_solve(gram, rows, np.ascontiguousarray(Aty, dtype=float), S, valid, g,
                                                 ridge)
        else:  # an operator that only gathers its Gram blocks (a user's own): numpy's batched LU
            cols = (g * S[..., None] + np.arange(g)).reshape(B, -1)  # (B, g s): each group's real columns
            v2 = np.repeat(valid, g, axis=1)
            G = op.gram_block(cols) * (v2[:, :, None] & v2[:, None, :])
            G += ridge * np.eye(cols.shape[1])
            rhs = np.take_along_axis(Aty, cols, axis=1) * v2
            coef = np.linalg.solve(G, rhs[..., None])[..., 0]
            fit = np.einsum("bj,bj->b", coef, rhs)
        coef = coef.reshape(B, -1, g)
        value = coef[..., 0] + 1j * coef[..., 1] if g == 2 else coef[..., 0]
        # S is a prefix of a permutation: indices are distinct, padding writes zeros
        np.put_along_axis(X, S, value * valid, axis=1)
    if not with_residual:
        return X
    res = np.sqrt(np.maximum(yy - fit, 0.0) / np.where(yy > 0, yy, 1.0))
    return X, np.where(yy > 0, res, 0.0)
