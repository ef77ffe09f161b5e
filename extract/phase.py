"""Phase inference, Eqs. (6)-(8): which of the ``k`` regions a frequency came from.

For a contributing frequency ``f`` the ``k/2`` phase settings give complex
values ``X^q(f) = sum_p alpha_p (cos phi_p^q + j sin phi_p^q)`` (Eq. (6)), i.e.
``Q alpha = epsilon`` (Eq. (7)) with ``epsilon = [R^1..R^{k/2}, I^1..I^{k/2}]``.
Eq. (8) asks for ``min ||alpha||_1 s.t. Q alpha = epsilon, alpha >= 0``; with
noise the equality is infeasible, so we solve its Lagrangian form
``min 0.5 ||Q alpha - epsilon||^2 + lam ||alpha||_1, alpha >= 0`` (projected
FISTA, batched over all pixels and frequencies at once) and then re-fit the
selected regions by least squares. Noise-free data give the exact ``alpha``.
"""

from __future__ import annotations

import numpy as np


def epsilon(Xq: np.ndarray) -> np.ndarray:
    """Right-hand side of Eq. (7) from ``(..., S)`` complex values over the ``S = k/2`` settings."""
    return np.concatenate([Xq.real, Xq.imag], axis=-1)


def nonneg_lasso(Q: np.ndarray, eps: np.ndarray, lam: float = 1e-3, max_iter: int = 300,
                 tol: float = 1e-9) -> np.ndarray:
    """Batched ``min 0.5 ||Q a - e||^2 + lam ||e|| ||a||_1, a >= 0`` by projected FISTA.

    Parameters
    ----------
    Q : ndarray, shape (k, k)
    eps : ndarray, shape (B, k)
    lam : float
        Relative to each right-hand side's norm.

    Returns
    -------
    ndarray, shape (B, k), non-negative
    """
    eps = np.asarray(eps, dtype=float)
    L = float(np.linalg.norm(Q, 2) ** 2)
    thr = lam * np.linalg.norm(eps, axis=1, keepdims=True) / L
    a = np.zeros_like(eps)
    z = a.copy()
    t = 1.0
    QtQ, Qte = Q.T @ Q, eps @ Q
    for _ in range(max_iter):
        an = np.maximum(z - (z @ QtQ - Qte) / L - thr, 0.0)
        tn = (1 + np.sqrt(1 + 4 * t * t)) / 2
        z = an + ((t - 1) / tn) * (an - a)
        done = np.abs(an - a).max() <= tol * max(np.abs(an).max(), 1e-300)
        a, t = an, tn
        if done:
            break
    return _refit(Q, eps, a > 0)


def _refit(Q: np.ndarray, eps: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Least squares on each row's support, clipped at 0 (removes the L1 shrinkage)."""
    out = np.zeros_like(eps)
    for pattern in np.unique(support, axis=0):
        rows = np.all(support == pattern, axis=1)
        if not pattern.any():
            continue
        sol, *_ = np.linalg.lstsq(Q[:, pattern], eps[rows].T, rcond=None)
        out[np.ix_(rows, pattern)] = np.maximum(sol.T, 0.0)
    return out


#: Frequencies weaker than this fraction of a pixel's strongest are not worth a phase solve
#: (far below any useful threshold T; it skips float round-off in a DFT's empty bins).
NEGLIGIBLE = 1e-4


def region_weights(Xq: np.ndarray, Q: np.ndarray | None, lam: float = 1e-3) -> np.ndarray:
    """``alpha_p(f)`` for every pixel and frequency: Eq. (8), or ``|X(f)|`` for ``k = 1``.

    Parameters
    ----------
    Xq : ndarray, shape (B, K, S), complex
        Frequency content of each pixel under each of the ``S`` phase settings.
    Q : ndarray, shape (k, k), or None for k = 1

    Returns
    -------
    ndarray, shape (B, K, k)
        Non-negative; row ``r = f_index + (n/k) p`` has weight ``alpha[..., f_index, p]``.
    """
    B, K, S = Xq.shape
    if Q is None:
        return np.abs(Xq[..., :1])
    k = Q.shape[1]
    alpha = np.zeros((B, K, k))
    mag = np.abs(Xq).max(axis=2)
    nz = mag > NEGLIGIBLE * mag.max(axis=1, keepdims=True)
    if nz.any():
        eps = epsilon(Xq[nz])
        # Q is square and non-singular (rule 1): Q alpha = epsilon has one solution; where it is
        # non-negative it solves Eq. (8) outright, and only the rest needs the relaxed problem
        direct = np.linalg.solve(Q, eps.T).T
        feasible = np.all(direct >= -1e-9 * np.abs(eps).max(axis=1, keepdims=True), axis=1)
        out = np.maximum(direct, 0.0)
        if (~feasible).any():
            out[~feasible] = nonneg_lasso(Q, eps[~feasible], lam=lam)
        alpha[nz] = out
    return alpha


def rows_from_regions(alpha: np.ndarray) -> np.ndarray:
    """``(B, K, k)`` region weights to ``(B, n)`` line weights, ``r = f_index + (n/k) p``."""
    B, K, k = alpha.shape
    return alpha.transpose(0, 2, 1).reshape(B, K * k)
