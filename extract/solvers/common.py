"""Batched pieces shared by the solvers: least squares on per-pixel supports."""

from __future__ import annotations

import numpy as np

#: Ridge added to normal equations: keeps padded or collinear columns harmless.
RIDGE = 1e-12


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


def lstsq_support(op, y: np.ndarray, mask: np.ndarray, with_residual: bool = False, Aty=None, yy=None):
    """Least squares of every pixel's signal on its own support of complex groups.

    Works on the normal equations gathered from the operator's Gram matrix, so
    the cost per pixel depends on the support size, not on ``M``.

    Parameters
    ----------
    op : FrequencyOperator
    y : ndarray, shape (B, M)
    mask : ndarray of bool, shape (B, K)
        Groups (complex frequencies) each pixel may use.
    with_residual : bool
        Also return the relative residual, from the normal equations
        (``||y - A c||^2 = ||y||^2 - c^T A^T y`` at the solution).
    Aty, yy : ndarray, optional
        ``op.real_adjoint(y)`` and ``||y||^2`` per pixel, if already computed.

    Returns
    -------
    X : ndarray, shape (B, K), complex
        Zero outside each support.
    residual : ndarray, shape (B,)
        Only with ``with_residual``.
    """
    B, K = mask.shape
    Aty = op.real_adjoint(y) if Aty is None else Aty
    yy = np.einsum("bm,bm->b", y, y) if yy is None else yy
    size = int(mask.sum(axis=1).max()) if B else 0
    X = np.zeros((B, K), dtype=complex)
    fit = np.zeros(B)
    if size:
        S, valid = support_indices(mask, size)
        cols = np.stack([2 * S, 2 * S + 1], axis=-1).reshape(B, -1)  # (B, 2s)
        v2 = np.repeat(valid, 2, axis=1)
        G = op.gram[cols[:, :, None], cols[:, None, :]] * (v2[:, :, None] & v2[:, None, :])
        G += RIDGE * y.shape[1] * np.eye(cols.shape[1])  # relative to diag(G) ~ M / 2
        rhs = np.take_along_axis(Aty, cols, axis=1) * v2
        flat = np.linalg.solve(G, rhs[..., None])[..., 0]
        fit = np.einsum("bj,bj->b", flat, rhs)
        coef = flat.reshape(B, -1, 2)
        # S is a prefix of a permutation: indices are distinct, padding writes zeros
        np.put_along_axis(X, S, (coef[..., 0] + 1j * coef[..., 1]) * valid, axis=1)
    if not with_residual:
        return X
    res = np.sqrt(np.maximum(yy - fit, 0.0) / np.where(yy > 0, yy, 1.0))
    return X, np.where(yy > 0, res, 0.0)
