"""A convex solver for Eq. (3): complex L1 by FISTA (Beck & Teboulle 2009), batched.

Solves ``min_X 0.5 ||y - Re(E X)||^2 + lam sum_f |X_f|`` per pixel, the
Lagrangian form of ``min ||X||_1 s.t. y = D(omega, :) X``; ``|X_f|`` is the
complex modulus (one group per frequency), so the proximal step is complex
soft-thresholding. ``lam`` is relative to each pixel's ``max |A^T y|``: the
smallest ``lam`` that gives ``X = 0``.
"""

from __future__ import annotations

import numpy as np

from .common import SolverResult, lstsq_support, noise_target, residual


def soft(v: np.ndarray, thr) -> np.ndarray:
    """Complex soft-thresholding: shrink ``|v|`` by ``thr``, keep the phase."""
    mag = np.abs(v)
    return v * np.maximum(0.0, 1.0 - thr / np.where(mag > 0, mag, 1.0))


def _iterate(op, y: np.ndarray, thr: np.ndarray, X0: np.ndarray, max_iter: int, tol: float):
    """FISTA from ``X0`` with per-pixel shrinkage ``thr`` (B, 1, step included); returns ``(X, iterations)``."""
    B = len(y)
    step = 1.0 / op.lipschitz
    X = X0.copy()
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
    return X, iters


def _debias(op, y: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Least squares on each pixel's selected frequencies (at most ``M / 2``: the refit stays determined)."""
    mag = np.abs(X)
    keep = mag > 0
    cap = max(1, y.shape[1] // 2)
    too_many = keep.sum(axis=1) > cap
    if too_many.any():
        kth = -np.sort(-mag[too_many], axis=1)[:, cap - 1:cap]
        keep[too_many] &= mag[too_many] >= kth
    return lstsq_support(op, y, keep)


def fista(op, y: np.ndarray, lam: float = 0.01, max_iter: int = 500, tol: float = 1e-6,
          debias: bool = True, noise: np.ndarray | None = None, steps: int = 8) -> SolverResult:
    """Batched FISTA for the complex L1 problem.

    Parameters
    ----------
    op : FrequencyOperator
    y : ndarray, shape (B, M)
    lam : float
        Regularisation relative to ``max |A^T y|`` per pixel (the smallest tried, with ``noise``).
    max_iter : int
    tol : float
        Stopping rule: a pixel stops when ``||X_new - X|| <= tol ||X_new||``.
    debias : bool
        Re-fit the selected frequencies by least squares (removes the L1 shrinkage).
    noise : ndarray, shape (B,), optional
        The relative residual the camera's noise alone leaves in each pixel.
        Given it, ``lam`` is chosen per pixel by the discrepancy principle:
        FISTA runs warm-started along ``steps`` values from ``0.5`` down to
        ``lam`` (geometric), and each pixel keeps the first (largest) whose
        residual is down to its noise; smaller ones would fit noise.
    steps : int
        Values of ``lam`` tried with ``noise``.

    Returns
    -------
    SolverResult
        ``residual`` and ``iterations`` (summed over the ``lam`` values) per pixel.
    """
    y = np.asarray(y, dtype=float)
    B, band = len(y), op.shape[1]
    step = 1.0 / op.lipschitz
    scale = np.abs(op.adjoint(y)).max(axis=1, keepdims=True)
    finish = (lambda yy, X: _debias(op, yy, X)) if debias else (lambda yy, X: X)
    X0 = np.zeros((B, band), dtype=complex)
    if noise is None:
        X, iters = _iterate(op, y, step * lam * scale, X0, max_iter, tol)
        X = finish(y, X)
        return SolverResult.of(X, residual(op, y, X), iters)
    target = noise_target(noise, B)
    lams = np.geomspace(0.5, lam, max(1, int(steps))) if lam < 0.5 else np.array([lam])
    X, out, iters = X0, X0.copy(), np.zeros(B, dtype=int)
    res = np.ones(B)
    todo = np.arange(B)
    for lam_j in lams:
        Xj, it = _iterate(op, y[todo], step * lam_j * scale[todo], X[todo], max_iter, tol)
        X[todo], iters[todo] = Xj, iters[todo] + it
        fit = finish(y[todo], Xj)
        out[todo], res[todo] = fit, residual(op, y[todo], fit)
        todo = todo[res[todo] > target[todo]]
        if not len(todo):
            break
    return SolverResult.of(out, res, iters)
