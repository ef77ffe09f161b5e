"""A convex solver for Eq. (3): complex L1 by FISTA (Beck & Teboulle 2009), batched.

Solves ``min_X 0.5 ||y - Re(E X)||^2 + lam sum_f |X_f|`` per pixel, the
Lagrangian form of ``min ||X||_1 s.t. y = D(omega, :) X``; ``|X_f|`` is the
complex modulus (one group per frequency), so the proximal step is complex
soft-thresholding. ``lam`` is relative to each pixel's ``max |A^T y|``: the
smallest ``lam`` that gives ``X = 0``.
"""

from __future__ import annotations

import numpy as np

from .common import lstsq_support, residual


def soft(v: np.ndarray, thr) -> np.ndarray:
    """Complex soft-thresholding: shrink ``|v|`` by ``thr``, keep the phase."""
    mag = np.abs(v)
    return v * np.maximum(0.0, 1.0 - thr / np.where(mag > 0, mag, 1.0))


def fista(op, y: np.ndarray, lam: float = 0.01, max_iter: int = 500, tol: float = 1e-6,
          debias: bool = True):
    """Batched FISTA for the complex L1 problem.

    Parameters
    ----------
    op : FrequencyOperator
    y : ndarray, shape (B, M)
    lam : float
        Regularisation relative to ``max |A^T y|`` per pixel.
    max_iter : int
    tol : float
        Stopping rule: a pixel stops when ``||X_new - X|| <= tol ||X_new||``.
    debias : bool
        Re-fit the selected frequencies by least squares (removes the L1 shrinkage).

    Returns
    -------
    X : ndarray, shape (B, K_band), complex
    info : dict
        ``residual``, ``iterations`` per pixel.
    """
    y = np.asarray(y, dtype=float)
    B, band = len(y), op.shape[1]
    step = 1.0 / op.lipschitz
    thr = step * lam * np.abs(op.adjoint(y)).max(axis=1, keepdims=True)
    X = np.zeros((B, band), dtype=complex)
    Z = X.copy()
    t = np.ones((B, 1))
    iters = np.zeros(B, dtype=int)
    active = np.linalg.norm(y, axis=1) > 0
    for _ in range(max_iter):
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        Za = Z[idx]
        g = op.adjoint(op.forward(Za) - y[idx])
        Xn = soft(Za - step * g, thr[idx])
        tn = (1 + np.sqrt(1 + 4 * t[idx] ** 2)) / 2
        Z[idx] = Xn + ((t[idx] - 1) / tn) * (Xn - X[idx])
        change = np.linalg.norm(Xn - X[idx], axis=1)
        X[idx], t[idx] = Xn, tn
        iters[idx] += 1
        done = change <= tol * np.maximum(np.linalg.norm(Xn, axis=1), 1e-300)
        active[idx[done]] = False
    if debias:
        M = y.shape[1]
        mag = np.abs(X)
        # at most M/2 complex unknowns keep the refit determined
        keep = mag > 0
        cap = max(1, M // 2)
        too_many = keep.sum(axis=1) > cap
        if too_many.any():
            kth = -np.sort(-mag[too_many], axis=1)[:, cap - 1:cap]
            keep[too_many] &= mag[too_many] >= kth
        X = lstsq_support(op, y, keep)
    return X, {"residual": residual(op, y, X), "iterations": iters}
