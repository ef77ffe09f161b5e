"""Chuang et al.'s nonlinear fits, compiled (numba): Levenberg-Marquardt on the Gaussians' own models.

A pixel's fit (:mod:`extract.chuang_fit`) is a few small nonlinear least squares: the joint fit of 1 to 3
oriented 2-D Gaussians to every windowed frame (``refine``: 5 parameters a Gaussian and ``G - 1`` weights,
a few hundred frames), and each sweep's 1-D lobes (``fit_sweep``: ``(A, m, t)`` a lobe, ``A >= 0`` and
``t >= w^2 + MIN_STD^2``). SciPy's ``least_squares`` spent nine tenths of ``chuang``'s time in its own Python
around residuals of a few hundred numbers (py-spy, goblet-on-pan 48 x 48, n = 64: docs/methods/chuang.md),
so the model, its analytic Jacobian and the iteration are compiled here:

- the models are :func:`extract.chuang_fit.response` and :func:`extract.chuang_fit.jacobian` (the mixture
  through :func:`extract.chuang_fit.unpack`'s parametrisation) and the lobes' sum, the same formulas
  (``tests/test_chuang.py`` holds the compiled residuals and Jacobians to them);
- the iteration is Levenberg-Marquardt (Nocedal & Wright, *Numerical Optimization*, 2nd ed., Section 10.3)
  with Levenberg's damping, the identity times the largest diagonal entry of ``J^T J``, not Marquardt's
  diagonal: that scaling takes long steps along the weakly determined parameters (a log-std, a log-weight)
  onto the flat clipped ends of :func:`extract.chuang_fit.unpack`'s parametrisation, where the fit stalls;
  ``tests/test_chuang.py`` asks this one to reach two planted Gaussians from every one of 20 random starts.
  A step is accepted where it lowers the misfit, the damping then rescaled
  by Nielsen's rule (down by up to 3 where the linear model predicted the fall well, up by up to 2 where
  it did not), else doubled, then quadrupled and so on. Bounds are kept by projecting each trial point
  onto them. It stops by SciPy's ``ftol`` (a well-predicted step lowered the misfit by less than that
  fraction) and ``xtol`` (the step was below that fraction of ``||x||``) and at the same budget of
  evaluations (:data:`extract.chuang_fit.MAX_EVALS` per parameter; a failed factorisation counts as one);
  SciPy's third rule, ``gtol`` (a gradient of at most 1e-8), is not used. SciPy's trust-region reflective
  method takes other steps to nearly the same minima, so the mattes agree to the tolerance, not bit for bit
  (what changed: docs/methods/chuang.md#run-time).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Damping's start (times the largest diagonal entry of ``J^T J``), its largest fall and its first growth.
DAMP, SHRINK, GROW = 1e-3, 3.0, 2.0


@njit(cache=True, nogil=True)
def _mixture(x, G, u, s, w, z, min_std, r, J, want_jac):
    """Residuals ``response(unpack(x)) - z`` into ``r`` and (``want_jac``) their Jacobian into ``J``."""
    # (scalar loops throughout, no array expressions: they took most of the module's compilation time)
    F = len(s)
    top = 0.0
    for g in range(G - 1):
        top = max(top, x[5 * G + g])
    a = np.empty(G)
    total_a = 0.0
    for g in range(G):
        lw = x[5 * G + g] if g < G - 1 else 0.0
        a[g] = np.exp(min(max(lw - top, -60.0), 0.0))
        total_a += a[g]
    for g in range(G):
        a[g] /= total_a
    total = np.empty(F)
    for i in range(F):
        r[i] = -z[i]
        total[i] = 0.0
    fk = np.empty((G, F))
    for g in range(G):
        mr, mc, l1, l21, l2 = x[5 * g], x[5 * g + 1], x[5 * g + 2], x[5 * g + 3], x[5 * g + 4]
        L11 = np.exp(min(max(l1, -20.0), 8.0)) + min_std
        L22 = np.exp(min(max(l2, -20.0), 8.0)) + min_std
        srr, src, scc = L11 * L11, L11 * l21, l21 * l21 + L22 * L22
        g1 = np.exp(l1) if -20.0 < l1 < 8.0 else 0.0  # (the clip is flat outside)
        g2 = np.exp(l2) if -20.0 < l2 < 8.0 else 0.0
        for i in range(F):
            u0, u1 = u[i, 0], u[i, 1]
            m = u0 * mr + u1 * mc
            v = u0 * u0 * srr + 2.0 * u0 * u1 * src + u1 * u1 * scc
            d = s[i] - m
            f = a[g] * w / np.sqrt(w * w + max(v, 0.0)) * np.exp(-(d * d) / (2.0 * (w * w + max(v, 0.0))))
            r[i] += f
            fk[g, i] = f
            total[i] += f
            if want_jac:
                t = w * w + v
                dm = f * d / t
                dt = f * (-1.0 / (2.0 * t) + d * d / (2.0 * t * t))
                J[i, 5 * g] = dm * u0
                J[i, 5 * g + 1] = dm * u1
                J[i, 5 * g + 2] = dt * (2.0 * u0 * u0 * L11 + 2.0 * u0 * u1 * l21) * g1
                J[i, 5 * g + 3] = dt * (2.0 * u0 * u1 * L11 + 2.0 * u1 * u1 * l21)
                J[i, 5 * g + 4] = dt * (2.0 * u1 * u1 * L22) * g2
    if want_jac:
        for k in range(G - 1):  # softmax: d a_g / d x_k = a_g (delta_gk - a_k)
            for i in range(F):
                J[i, 5 * G + k] = fk[k, i] - a[k] * total[i]


@njit(cache=True, nogil=True)
def _lobes(x, s, z, r, J, want_jac):
    """Residuals ``sum_k A_k exp(-(s - m_k)^2 / (2 t_k)) - z`` into ``r`` and their Jacobian into ``J``."""
    K = len(x) // 3
    for i in range(len(s)):
        r[i] = -z[i]
        for k in range(K):
            A, m, t = x[3 * k], x[3 * k + 1], x[3 * k + 2]
            d = s[i] - m
            e = np.exp(-(d * d) / (2.0 * t))
            r[i] += A * e
            if want_jac:
                J[i, 3 * k] = e
                J[i, 3 * k + 1] = A * e * d / t
                J[i, 3 * k + 2] = A * e * d * d / (2.0 * t * t)


@njit(cache=True, nogil=True)
def _evaluate(kind, x, G, u, s, w, z, min_std, r, J, want_jac):
    if kind == 0:
        _mixture(x, G, u, s, w, z, min_std, r, J, want_jac)
    else:
        _lobes(x, s, z, r, J, want_jac)


@njit(cache=True, nogil=True)
def _damped_step(A, g, damp, step) -> bool:
    """``step = -(A + damp I)^{-1} g`` by Cholesky (``A`` is ``J^T J``: the damped matrix is positive definite
    but for rounding); False where a pivot is not positive. (Loops here and below rather than numpy's array
    expressions and ``np.linalg.solve``: the module compiled in 20 s with them, 6 s so, once per fresh
    install.)"""
    n = len(g)
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j] + damp
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    for i in range(n):  # L y = -g
        v = -g[i]
        for k in range(i):
            v -= L[i, k] * step[k]
        step[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T step = y
        v = step[i]
        for k in range(i + 1, n):
            v -= L[k, i] * step[k]
        step[i] = v / L[i, i]
    return True


@njit(cache=True, nogil=True)
def _normal(J, r, A, g) -> None:
    """``A = J^T J`` and ``g = J^T r`` (loops: small, and quick to compile). By rows of ``J``, which are
    contiguous; each sum still runs over the rows in order, so the result is the column-wise loop's to the
    bit."""
    F, n = J.shape
    for a in range(n):
        g[a] = 0.0
        for b in range(a + 1):
            A[a, b] = 0.0
    for i in range(F):
        ri = r[i]
        for a in range(n):
            Jia = J[i, a]
            g[a] += Jia * ri
            for b in range(a + 1):
                A[a, b] += Jia * J[i, b]
    for a in range(n):
        for b in range(a):
            A[b, a] = A[a, b]


@njit(cache=True, nogil=True)
def levenberg_marquardt(kind, x0, lo, hi, G, u, s, w, z, min_std, max_nfev, ftol, xtol):
    """Minimise ``||r(x)||^2`` from ``x0`` within ``[lo, hi]``: ``kind`` 0 the Gaussian mixture of ``G``
    (:func:`_mixture`), 1 the 1-D lobes (:func:`_lobes`). Returns ``(x, r, evaluations)``."""
    n, F = len(x0), len(s)
    x, xt, dx, step = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        x[k] = min(max(x0[k], lo[k]), hi[k])
    r, J = np.empty(F), np.empty((F, n))
    rt, Jt = np.empty(F), np.empty((F, n))
    A, gvec = np.empty((n, n)), np.empty(n)
    _evaluate(kind, x, G, u, s, w, z, min_std, r, J, True)
    _normal(J, r, A, gvec)
    cost = 0.0
    for i in range(F):
        cost += r[i] * r[i]
    nfev = 1
    lam, nu = DAMP, GROW
    while nfev < max_nfev:
        top = 1e-300
        for k in range(n):
            top = max(top, A[k, k])
        if not _damped_step(A, gvec, lam * top, step):
            # a singular damped system (or a NaN in it): damp more, counted as an evaluation so that it ends
            nfev += 1
            lam *= nu
            nu *= GROW
            continue
        dxx, xx, lin, quad = 0.0, 0.0, 0.0, 0.0
        for k in range(n):
            xt[k] = min(max(x[k] + step[k], lo[k]), hi[k])
            dx[k] = xt[k] - x[k]
            dxx += dx[k] * dx[k]
            xx += x[k] * x[k]
            lin += gvec[k] * dx[k]
        for a in range(n):
            for b in range(n):
                quad += dx[a] * A[a, b] * dx[b]
        # the trial's Jacobian too: an accepted trial then needs no second evaluation (the exponentials are
        # most of an evaluation's cost, and most trials are accepted)
        _evaluate(kind, xt, G, u, s, w, z, min_std, rt, Jt, True)
        nfev += 1
        ct = 0.0
        for i in range(F):
            ct += rt[i] * rt[i]
        # the gain ratio: the misfit's fall against what the linear model predicted for the step taken
        predicted = -(2.0 * lin + quad)
        ratio = (cost - ct) / predicted if predicted > 0 else -1.0
        small = np.sqrt(dxx) < xtol * (xtol + np.sqrt(xx))
        if ct < cost:  # (a NaN or an overflow is never lower: rejected)
            fell = cost - ct < ftol * cost and ratio > 0.25
            cost = ct
            for k in range(n):
                x[k] = xt[k]
            r, rt = rt, r
            J, Jt = Jt, J
            _normal(J, r, A, gvec)
            # Nielsen's update: less damping the better the model predicted the fall
            lam *= max(1.0 / SHRINK, 1.0 - (2.0 * ratio - 1.0) ** 3) if ratio > 0 else 1.0
            nu = GROW
            if fell or small:
                break
        else:
            if small:
                break
            lam *= nu
            nu *= GROW
    return x, r, nfev


def load_kernels() -> None:
    """Load the compiled fits from numba's cache (a fifth of a 48 x 48 extraction's time, once per process):
    the registry entry's ``load``, which the pipeline times apart from the solve."""
    s = np.arange(4.0)
    levenberg_marquardt(0, np.zeros(5), np.full(5, -np.inf), np.full(5, np.inf), 1, np.ones((4, 2)), s, 1.0,
                        s, 0.3, 2, 1e-4, 1e-4)
    levenberg_marquardt(1, np.array([1.0, 1.0, 1.0]), np.zeros(3), np.full(3, np.inf), 0, np.zeros((0, 2)), s, 1.0,
                        s, 0.3, 2, 1e-4, 1e-4)
