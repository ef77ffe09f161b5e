"""Chuang et al.'s candidate Gaussians from pairs of sweeps' lobes, and their responses, compiled (numba).

:func:`extract.chuang_fit.candidates` pairs every lobe of one sweep with every lobe of another into a 2-D
Gaussian (Chuang et al. 2000, Section 3; the rule is that function's docstring), and
:func:`extract.chuang_fit.match` fits all the candidates' responses to the frames. In Python, a pixel's few
dozen pairings were a quarter of ``chuang``'s extraction, nearly all of it numpy's per-call overhead on
2 x 2 and 3 x 3 systems (cProfile of 640 goblet-on-pan pixels: docs/methods/chuang.md#run-time), so the
pairing is compiled here with the small systems in closed form:

- a candidate's centre solves the pair's two projections (2 x 2, Cramer's rule);
- its covariance ``(S_rr, S_rc, S_cc)`` is the least-squares solution of two or more directions' variances:
  with two rows the minimum-norm solution ``A^T (A A^T)^-1 b`` (what LAPACK's ``gelsd`` returns), with more
  the normal equations, both by Cholesky (positive definite: the rows of distinct directions are
  independent, a quadratic form is fixed by three directions);
- the nearest positive ``Sigma`` raises eigenvalues below ``MIN_STD^2`` (the 2 x 2 eigenvalues in closed
  form, :func:`eigen2`, which :func:`extract.chuang.gaussian_boxes` uses too), leaving a ``Sigma`` with none
  below it unchanged.

Scalar loops only: numba compiles them in a fraction of the time array expressions and LAPACK calls take,
which every fresh install pays once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .chuang_lm import _damped_step


@njit(cache=True, nogil=True)
def _covariance(rows, rhs, m):
    """Least-squares ``(S_rr, S_rc, S_cc)`` of ``rows[:m] x = rhs[:m]`` (``m >= 2``; module docstring)."""
    if m < 3:  # minimum norm: x = A^T y, (A A^T) y = b
        AA, y = np.empty((m, m)), np.empty(m)
        for i in range(m):
            y[i] = rhs[i]
            for j in range(m):
                AA[i, j] = rows[i, 0] * rows[j, 0] + rows[i, 1] * rows[j, 1] + rows[i, 2] * rows[j, 2]
        y = _spd_solve(AA, y)
        x = np.zeros(3)
        for i in range(m):
            for j in range(3):
                x[j] += rows[i, j] * y[i]
        return x
    N, c = np.zeros((3, 3)), np.zeros(3)
    for i in range(m):
        for a in range(3):
            c[a] += rows[i, a] * rhs[i]
            for b in range(3):
                N[a, b] += rows[i, a] * rows[i, b]
    return _spd_solve(N, c)


@njit(cache=True, nogil=True)
def _spd_solve(A, b):
    """``A x = b`` for a small positive definite ``A`` (:func:`extract.chuang_lm._damped_step`'s Cholesky,
    undamped, which solves ``A x = -g``)."""
    x = np.empty(len(b))
    _damped_step(A, -b, 0.0, x)
    return x


@njit(cache=True, nogil=True)
def eigen2(srr, src, scc):
    """Eigenvalues (ascending) and unit eigenvectors of ``[[srr, src], [src, scc]]``, in closed form (the
    smaller eigenvalue as the determinant over the larger: no cancellation for a needle)."""
    half, diff = 0.5 * (srr + scc), 0.5 * (srr - scc)
    big = half + np.sqrt(diff * diff + src * src)
    small = (srr * scc - src * src) / big if big > 0.0 else half - np.sqrt(diff * diff + src * src)
    vecs = np.empty((2, 2))
    for k, lam in enumerate((small, big)):
        # (src, lam - srr) and (lam - scc, src) both solve (Sigma - lam) v = 0: the longer, for rounding
        v0, v1, w0, w1 = src, lam - srr, lam - scc, src
        if w0 * w0 + w1 * w1 > v0 * v0 + v1 * v1:
            v0, v1 = w0, w1
        norm = np.sqrt(v0 * v0 + v1 * v1)
        if norm == 0.0:  # Sigma = lam I: the axes
            v0, v1, norm = (1.0, 0.0, 1.0) if k == 0 else (0.0, 1.0, 1.0)
        vecs[k, 0], vecs[k, 1] = v0 / norm, v1 / norm
    return small, big, vecs


@njit(cache=True, nogil=True)
def nearest_pd(srr, src, scc, floor):
    """``Sigma`` with its eigenvalues raised to at least ``floor`` (:func:`extract.chuang_fit.nearest_pd`):
    ``Sigma + sum (floor - lam) v v^T`` over the eigenvalues below it (none: ``Sigma`` unchanged)."""
    small, big, V = eigen2(srr, src, scc)
    out = np.array([srr, src, scc])
    for k, lam in enumerate((small, big)):
        if lam < floor:
            g = floor - lam
            out[0] += g * V[k, 0] * V[k, 0]
            out[1] += g * V[k, 0] * V[k, 1]
            out[2] += g * V[k, 1] * V[k, 1]
    return out


@njit(cache=True, nogil=True)
def _row(rows, m, d0, d1):
    """Row ``m``: the direction's variance ``u^T Sigma u`` as a function of ``(S_rr, S_rc, S_cc)``."""
    rows[m, 0], rows[m, 1], rows[m, 2] = d0 * d0, 2.0 * d0 * d1, d1 * d1


@njit(cache=True, nogil=True)
def pair_candidates(dirs, lobes, first, w, min_std):
    """2-D Gaussians ``(1, mu_r, mu_c, S_rr, S_rc, S_cc)`` from pairs of lobes of two sweeps, in
    :func:`extract.chuang_fit.candidates`' order: ``dirs`` ``(D, 2)`` the directions with lobes, their lobes
    ``lobes[first[d]:first[d + 1]]`` (rows ``(A, m, t)``)."""
    D = len(dirs)
    out = np.empty((0, 6))
    count = 0
    rows, rhs = np.empty((D, 3)), np.empty(D)
    for i in range(D):
        for j in range(i + 1, D):
            a0, a1, b0, b1 = dirs[i, 0], dirs[i, 1], dirs[j, 0], dirs[j, 1]
            det = a0 * b1 - a1 * b0
            if abs(det) < 0.5:
                continue
            for p in range(first[i], first[i + 1]):
                for q in range(first[j], first[j + 1]):
                    mp, mq = lobes[p, 1], lobes[q, 1]
                    mu0, mu1 = (mp * b1 - a1 * mq) / det, (a0 * mq - mp * b0) / det
                    m = 0
                    for d, lobe in ((i, p), (j, q)):
                        _row(rows, m, dirs[d, 0], dirs[d, 1])
                        rhs[m] = lobes[lobe, 2] - w * w
                        m += 1
                    for k in range(D):
                        if k == i or k == j or first[k + 1] == first[k]:
                            continue
                        mk = dirs[k, 0] * mu0 + dirs[k, 1] * mu1
                        near = first[k]
                        for r in range(first[k] + 1, first[k + 1]):
                            if abs(lobes[r, 1] - mk) < abs(lobes[near, 1] - mk):
                                near = r
                        if abs(lobes[near, 1] - mk) <= 2 * np.sqrt(lobes[near, 2]):
                            _row(rows, m, dirs[k, 0], dirs[k, 1])
                            rhs[m] = lobes[near, 2] - w * w
                            m += 1
                    for r in range(m):
                        rhs[r] = max(rhs[r], min_std * min_std)
                    S = _covariance(rows, rhs, m)
                    S = nearest_pd(S[0], S[1], S[2], min_std * min_std)
                    new = True
                    for c in range(count):
                        if not np.hypot(out[c, 1] - mu0, out[c, 2] - mu1) > 0.5:
                            new = False
                            break
                    if new:
                        if count == len(out):
                            grown = np.empty((max(8, 2 * count), 6))
                            grown[:count] = out[:count]
                            out = grown
                        out[count, 0], out[count, 1], out[count, 2] = 1.0, mu0, mu1
                        out[count, 3], out[count, 4], out[count, 5] = S[0], S[1], S[2]
                        count += 1
    return out[:count].copy()


@njit(cache=True, nogil=True)
def responses(params, u, s, w):
    """``(F, G)``: each Gaussian's :func:`extract.chuang_fit.response` on its own, at every frame."""
    F, G = len(s), len(params)
    out = np.empty((F, G))
    for g in range(G):
        a, mr, mc = params[g, 0], params[g, 1], params[g, 2]
        srr, src, scc = params[g, 3], params[g, 4], params[g, 5]
        for i in range(F):
            u0, u1 = u[i, 0], u[i, 1]
            m = u0 * mr + u1 * mc
            t = w * w + max(u0 * u0 * srr + 2 * u0 * u1 * src + u1 * u1 * scc, 0.0)
            d = s[i] - m
            out[i, g] = a * w / np.sqrt(t) * np.exp(-(d * d) / (2 * t))
    return out
