"""Non-negative least squares from the Gram matrix, compiled (numba): ``qian-coherent``'s row-domain fits.

Every pixel of an axis solves ``min ||A v - y||, v >= 0`` with the *same* ``A`` (the frames' patterns, ``M``
frames by ``J`` monitor lines): Lawson & Hanson's active-set method needs ``A`` only through ``G = A^T A``
and ``g = A^T y`` (Bro & De Jong 1997, "A fast non-negativity-constrained least squares algorithm", J.
Chemometrics 11(5)). ``G`` is computed once per axis and ``g`` for a whole batch of pixels in one matrix
product, so a pixel costs its support's Cholesky factor, grown one column at a time, and one gradient
``g - G[:, P] v_P`` per column added, instead of SciPy's per-pixel QR of ``A``'s columns (measured: the
SciPy solve was 60% of ``qian-coherent``'s time, docs/methods/qian-coherent.md).

A free offset (``y ~ c + A v``, ``c`` of any sign) is the same problem with ``A`` and ``y`` centred on their
means (the offset that minimises the residual for any ``v`` is the mean of ``y - A v``): :func:`centred`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: A column joins the passive set only where its gradient exceeds this share of ``||a_j|| ||r||`` (the
#: cosine between the column and the residual: the KKT test, to rounding).
TOL = 1e-9
#: A fit whose residual is below this share of ``||y||`` is exact: frames are float32 (rounding 6e-8), and
#: columns that lower it further fit that rounding (measured: 80 of them, up to 200 ms a pixel against 0.7).
EXACT = 1e-7
#: Columns that may enter the passive set with the one of largest gradient (:func:`_extras`).
EXTRA = 3
#: A column whose Cholesky pivot is below this share of its own norm is (numerically) a combination of the
#: passive ones: it is not added (adding it cannot lower the residual beyond rounding).
PIVOT = 1e-10


def centred(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A - mean, G, mean)``: the centred patterns, their Gram matrix and the column means, for fits with
    a free offset (module docstring)."""
    mu = A.mean(axis=0)
    Ac = np.ascontiguousarray(A - mu)
    return Ac, Ac.T @ Ac, mu


@njit(nogil=True, cache=True, fastmath=True)
def _chol_append(L, s, G, cols, j):
    """Append column ``j`` to the Cholesky factor ``L[:s, :s]`` of ``G[cols[:s], cols[:s]]``; False (and
    ``L`` unchanged in use) where ``j`` is numerically a combination of the others."""
    for a in range(s):
        acc = G[cols[a], j]
        for b in range(a):
            acc -= L[a, b] * L[s, b]
        L[s, a] = acc / L[a, a]
    d = G[j, j]
    for b in range(s):
        d -= L[s, b] * L[s, b]
    if d <= PIVOT * G[j, j] or d <= 0.0:
        return False
    L[s, s] = np.sqrt(d)
    return True


@njit(nogil=True, cache=True, fastmath=True)
def _forward(L, s, g, cols, u, start):
    """``u[start:s]`` of ``L u = g[cols]`` (the entries before ``start`` are already solved: appending a
    column to the factor leaves them as they were)."""
    for a in range(start, s):
        acc = g[cols[a]]
        for b in range(a):
            acc -= L[a, b] * u[b]
        u[a] = acc / L[a, a]


@njit(nogil=True, cache=True, fastmath=True)
def _back(L, s, u, z):
    """``z[:s]`` of ``L^T z = u``: with :func:`_forward`, ``z = G[P, P]^-1 g[P]``. (By rows of ``L``, which
    are contiguous: ``L^T``'s columns.)"""
    for a in range(s):
        z[a] = u[a]
    for a in range(s - 1, -1, -1):
        za = z[a] / L[a, a]
        z[a] = za
        row = L[a]
        for b in range(a):
            z[b] -= row[b] * za


@njit(nogil=True, cache=True, fastmath=True)
def _refactor(L, s, G, cols, first):
    """Rows ``first`` on of ``L`` again, after columns left the passive set (the rows before the first that
    left are unchanged); the count kept (a column whose pivot fails is dropped from ``cols``)."""
    kept = first
    for a in range(first, s):
        cols[kept] = cols[a]
        if _chol_append(L, kept, G, cols, cols[a]):
            kept += 1
    return kept


@njit(nogil=True, cache=True, fastmath=True)
def _delete(L, s, cols, a):
    """Column ``cols[a]`` out of the passive set and its Cholesky factor ``L[:s, :s]``; returns ``s - 1``.

    The factor's rows after ``a`` move up one, which leaves them one entry past the diagonal; Givens
    rotations of neighbouring columns (orthogonal: ``L L^T`` unchanged) zero those entries again. ``O((s -
    a) s)``, against ``O((s - a) s^2)`` for re-appending the columns after ``a`` (Golub & Van Loan,
    "Matrix Computations", section 6.5)."""
    for i in range(a, s - 1):
        cols[i] = cols[i + 1]
        for j in range(i + 2):
            L[i, j] = L[i + 1, j]
    for j in range(a, s - 1):
        x, y = L[j, j], L[j, j + 1]
        r = np.sqrt(x * x + y * y)
        c, sn = x / r, y / r
        for i in range(j, s - 1):
            lj, lk = L[i, j], L[i, j + 1]
            L[i, j] = c * lj + sn * lk
            L[i, j + 1] = c * lk - sn * lj
    return s - 1


@njit(nogil=True, cache=True, fastmath=True)
def _feasible(G, g, v, cols, s, L, u, z, passive):
    """Lawson & Hanson's inner loop, from ``z``, the passive set's unconstrained solution (``u``: its forward
    solve): taken as far towards ``z`` as feasibility allows from ``v``, the columns that reach zero leaving,
    until it is positive; returns the set's size."""
    while s > 0:
        alpha = 2.0
        for a in range(s):
            if z[a] <= 0.0:
                xa = v[cols[a]]
                alpha = min(alpha, xa / (xa - z[a]))
        if alpha > 1.0:
            for a in range(s):
                v[cols[a]] = z[a]
            return s
        first = s
        for a in range(s - 1, -1, -1):  # (from the last: a deletion moves only the positions after it)
            c = cols[a]
            v[c] += alpha * (z[a] - v[c])
            if v[c] <= 0.0 or (z[a] <= 0.0 and v[c] <= 1e-12 * abs(z[a])):
                v[c] = 0.0
                passive[c] = False
                s = _delete(L, s, cols, a)
                first = a
        _forward(L, s, g, cols, u, first)
        _back(L, s, u, z)
    return s


@njit(nogil=True, cache=True, fastmath=True)
def _gradient(G, g, v, cols, s, w, passive, skip):
    """``w = g - G v`` over the passive set ``cols[:s]``, and the column outside it (nor skipped) of largest
    ``w`` (-1: none); returns ``(v.(g + w), that column)``: the squared
    residual is ``y.y`` minus the first (``w = g - G v`` gives ``v.G v = v.g - v.w``)."""
    J = len(g)
    w[:] = g
    for a in range(s - 1):
        va = v[cols[a]]
        row = G[cols[a]]  # (G is symmetric: its contiguous rows are its columns, and vectorise)
        for c in range(J):
            w[c] -= va * row[c]
    best, j = 0.0, -1
    # the last row, with the KKT test (a column outside the passive set whose gradient is positive could
    # lower the residual) in the same pass
    va = v[cols[s - 1]] if s > 0 else 0.0
    row = G[cols[s - 1]] if s > 0 else G[0]
    for c in range(J):
        wc = w[c] - va * row[c]
        w[c] = wc
        if wc > best and not passive[c] and not skip[c]:
            best, j = wc, c
    done = 0.0
    for a in range(s):
        done += v[cols[a]] * (g[cols[a]] + w[cols[a]])
    return done, j


@njit(nogil=True, cache=True, fastmath=True)
def _next(G, w, passive, skip, tol, j):
    """``j`` if its gradient passes the KKT test at ``tol`` (else the next best such column, -1: none)."""
    while j >= 0:
        if w[j] > tol * np.sqrt(G[j, j]):
            return j
        # (the largest failed on its norm: a smaller one may pass on its own)
        skip[j] = True
        j = _best(w, passive, skip)
    return -1


@njit(nogil=True, cache=True, fastmath=True)
def _lawson_hanson(G, g, yy, v, cols, s, L, max_iter):
    """Lawson & Hanson over every column of ``G``, from the feasible ``v`` whose passive set is ``cols[:s]``
    (factor ``L``; ``s = 0``: from ``v = 0``); returns ``(s, squared residual)``, the passive set in
    ``cols[:s]``."""
    J, cap = len(g), len(cols)
    u, z, w = np.empty(cap), np.empty(cap), np.empty(J)
    passive, skip = np.zeros(J, np.bool_), np.zeros(J, np.bool_)
    for a in range(s):
        passive[cols[a]] = True
    _forward(L, s, g, cols, u, 0)  # (the warm start's forward solve: each column entering extends it)
    done, j = _gradient(G, g, v, cols, s, w, passive, skip)
    r2 = yy - done
    for _ in range(max_iter):
        if r2 <= EXACT**2 * yy:
            break  # exact to far below any camera's noise: more columns would fit rounding
        tol_r = TOL * np.sqrt(max(r2, 0.0))
        j = _next(G, w, passive, skip, tol_r, j)
        if j < 0 or s == cap:
            break
        if not _chol_append(L, s, G, cols, j):
            skip[j] = True  # numerically a combination of the passive columns
            j = _best(w, passive, skip)
            continue
        cols[s] = j
        _forward(L, s + 1, g, cols, u, s)
        _back(L, s + 1, u, z)
        if z[s] <= 0.0:
            # a column that would enter at zero or below makes no progress (rounding): skipped until another
            # enters
            skip[j] = True
            j = _best(w, passive, skip)
            continue
        passive[j] = True
        s = _extras(G, g, w, v, cols, s + 1, L, u, z, passive, skip, tol_r)
        s = _feasible(G, g, v, cols, s, L, u, z, passive)
        skip[:] = False
        done, j = _gradient(G, g, v, cols, s, w, passive, skip)
        r2 = yy - done
    return s, max(r2, 0.0)


@njit(nogil=True, cache=True, fastmath=True)
def _extras(G, g, w, v, cols, s, L, u, z, passive, skip, tol_r):
    """After column ``cols[s - 1]`` entered (its coefficient positive, ``z``: the passive set's solution): up
    to :data:`EXTRA` more columns of the largest gradients join with it, those of them whose coefficient
    comes out non-positive leaving again at once (``v`` is 0 there: no step is taken); returns the set's size.

    Each column that enters costs one gradient over every column (``J`` by the passive set's size): entering
    several per gradient is the same algorithm's iterations taken together (the solution is still the one
    that satisfies the KKT conditions), and cuts the gradients several times over (measured in
    docs/methods/qian-coherent.md)."""
    first = s
    cap = len(cols)
    for _ in range(EXTRA):
        if s == cap:
            break
        j = _best(w, passive, skip)
        if j < 0 or w[j] <= tol_r * np.sqrt(G[j, j]):
            break
        if not _chol_append(L, s, G, cols, j):
            skip[j] = True
            continue
        cols[s] = j
        passive[j] = True
        s += 1
    if s == first:
        return s
    _forward(L, s, g, cols, u, first)
    _back(L, s, u, z)
    while True:
        bad = s
        for a in range(first, s):
            if z[a] <= 0.0:
                bad = a
                break
        if bad == s and z[first - 1] > 0.0:
            return s
        # the extras of non-positive coefficient leave; or, where only the first column's went non-positive
        # with them, all of them (alone, its coefficient is positive: the step makes progress)
        everyone = bad == s
        bad = first if everyone else bad
        for a in range(s - 1, first - 1, -1):
            if z[a] <= 0.0 or everyone:
                passive[cols[a]] = False
                skip[cols[a]] = True
                s = _delete(L, s, cols, a)
        _forward(L, s, g, cols, u, bad)
        _back(L, s, u, z)


@njit(nogil=True, cache=True, fastmath=True)
def _best(w, passive, skip):
    """The column outside the passive set, not skipped, of largest positive gradient (-1: none)."""
    best, j = 0.0, -1
    for c in range(len(w)):
        if w[c] > best and not passive[c] and not skip[c]:
            best, j = w[c], c
    return j


@njit(nogil=True, cache=True)
def _solve_on(G, g, yy, idx, v, gcols, s, cap, max_iter):
    """Lawson & Hanson over columns ``idx`` of ``G`` (their own contiguous block, or ``G`` itself where they
    are all its columns), from the feasible ``v`` whose passive set is ``gcols[:s]`` (columns of ``G``, all
    in ``idx``); ``v`` and ``gcols`` updated, returns ``(s, squared residual)``."""
    J, m = len(g), len(idx)
    cap = min(m, cap)
    cols = np.empty(cap, np.int64)
    L = np.empty((cap, cap))
    whole = m == J
    if whole:
        Gs, gs, vs = G, g, v
        cols[:s] = gcols[:s]
    else:
        Gs, gs, vs = np.empty((m, m)), g[idx], np.zeros(m)
        for a in range(m):
            for b in range(m):
                Gs[a, b] = G[idx[a], idx[b]]
        local = np.full(J, -1, np.int64)
        local[idx] = np.arange(m)
        for a in range(s):
            cols[a] = local[gcols[a]]
            vs[cols[a]] = v[gcols[a]]
    s0 = s
    s = _refactor(L, s, Gs, cols, 0)
    if s < s0:  # (a column the refactorisation dropped leaves the solution too)
        keep = vs[cols[:s]].copy()
        vs[:] = 0.0
        vs[cols[:s]] = keep
    s, r2 = _lawson_hanson(Gs, gs, yy, vs, cols, s, L, max_iter)
    if not whole:
        v[:] = 0.0
        v[idx[cols[:s]]] = vs[cols[:s]]
    gcols[:s] = idx[cols[:s]]
    return s, r2


@njit(nogil=True, cache=True)
def nnls_gram(G, g, yy, allowed, v, cap, start, max_iter):
    """``min ||A v - y||, v >= 0`` over the columns where ``allowed``, from ``G = A^T A``, ``g = A^T y`` and
    ``yy = y^T y``; the solution is written to ``v`` (``(J,)``, zero elsewhere). Returns the squared residual.

    Bro & De Jong's form of Lawson & Hanson's algorithm 23.10 (1974), first over the ``start`` allowed columns
    most correlated with ``y`` (as SciPy's working set was), then over all from that solution: frames fitted
    exactly by several marginals get the one made of the lines most like the signal (transport W1 2.78 px
    against 2.88 from no start, the same MSE; docs/methods/qian-coherent.md). ``cap``: the most passive
    columns (``A``'s rank: its rows, at most).
    """
    v[:] = 0.0
    idx = np.flatnonzero(allowed)
    gcols = np.empty(min(len(idx), cap), np.int64)
    s = 0
    if start < len(idx):
        ws = np.sort(idx[np.argsort(-g[idx])[:start]])
        s, r2 = _solve_on(G, g, yy, ws, v, gcols, 0, cap, max_iter)
        if r2 <= EXACT**2 * yy:
            return r2
    s, r2 = _solve_on(G, g, yy, idx, v, gcols, s, cap, max_iter)
    return r2
