"""Cells: a tilted or bent footprint as ``q x q`` rescaled pieces of its product (``qian-diagonal``).

Eq. (4) rebuilds a pixel's transport as the product ``W_row W_col`` of its marginals: an axis-aligned
box, whatever the footprint's shape (a glossy lobe tilted across the backdrop is smeared into its bounding
box). Cut the row lines into ``q`` segments of equal weight (``R_a``, in line order) and the columns
likewise (``C_b``); the transport

    W(r, c) = s_ab W_row(r) W_col(c),   r in R_a, c in C_b,                       (cells)

keeps the product's shape within each cell (its averaging of the paths that made the marginals) and moves
weight between cells with ``q^2`` ratios ``s_ab``. The cell masses ``M_ab = s_ab W_row(R_a) W_col(C_b)``
are kept on the marginals (rows of ``M`` sum to ``W_row(R_a)``, columns to ``W_col(C_b)``), so the row and
column frames are fitted exactly as before and only the diagonal frames, which see ``r + c`` (or
``r - c``), decide the ratios: a tilted lobe lights fewer diagonal lines than its box. ``s = 1`` is the
product.

Choices (the paper has none: this is its future work): segments by equal weight (quantiles of the
cumulative marginal), so that neighbouring pixels' cells line up; the masses by non-negative least squares
with the marginals as heavily weighted equations, then made exact by iterative proportional fitting; the
cells replace the product only where the Bayesian information criterion prefers them (``(q - 1)^2`` extra
parameters: the marginal-preserving directions), since most pixels' frames cannot tell a tilt from noise.
Measured against texels and the separable oracle on four scenes by ``experiments/diagonal_cells.py``
(docs/methods/qian-diagonal.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Segments per axis (``q``): 4 measured best of 3, 4 and 6 on the pie pan and the goblet on the pan.
CELLS = 4
#: Weight of the marginal equations against the frames' (relative: both are in units of the pixel's weight).
_MARGINAL_WEIGHT = 1e3


def segments(weight: np.ndarray, q: int) -> np.ndarray:
    """Segment ``0 .. q - 1`` of each line (by its weight's midpoint in the cumulative marginal), -1 where zero.

    ``weight`` ``(L,)`` are the line weights in line order; the segments are contiguous runs of lines
    holding about ``1/q`` of the weight each.
    """
    lab = np.full(len(weight), -1, np.int8)
    nz = np.flatnonzero(weight > 0)
    if not len(nz):
        return lab
    w = weight[nz].astype(float)
    mid = (np.cumsum(w) - 0.5 * w) / w.sum()
    lab[nz] = np.clip((mid * q).astype(int), 0, q - 1)
    return lab


def frame_tables(axes, profiles) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The diagonal frames by axis, once per extraction: ``(axis, frame positions, profiles (m, lines))``.

    ``axes`` and ``profiles`` are the diagonal frames' (:func:`extract.diagonal.frame_profiles`).
    """
    return [(axis, np.array([j for j, a in enumerate(axes) if a == axis]),
             np.stack([np.asarray(p, float) for a, p in zip(axes, profiles, strict=True) if a == axis]))
            for axis in sorted(set(axes))]


def design(rows: np.ndarray, rw: np.ndarray, rlab: np.ndarray, cols: np.ndarray, cw: np.ndarray,
           clab: np.ndarray, q: int, tables, n: int) -> np.ndarray:
    """``X[j, a q + b]``: frame ``j``'s mean pattern over cell ``(a, b)``'s product (its weight normalised to 1).

    ``rows``, ``rw``, ``rlab``: a pixel's row lines (ascending), weights and segments; the same for columns;
    ``tables``: :func:`frame_tables` of the diagonal frames.
    """
    X = np.zeros((sum(len(on) for _, on, _ in tables), q * q))
    for axis, on, prof in tables:
        X[on] = _design_axis(np.asarray(rows, np.int64), np.asarray(rw, np.float64), np.asarray(rlab, np.int64),
                             np.asarray(cols, np.int64), np.asarray(cw, np.float64), np.asarray(clab, np.int64),
                             q, prof, axis == "anti", n)
    return X


@njit(cache=True, nogil=True)
def _design_axis(rows, rw, rlab, cols, cw, clab, q, prof, anti, n):
    # (compiled, texel pair by texel pair: the cells' products as dense runs convolved in numpy were most of
    # qian-diagonal's refit; a texel (r, c) lies on line r + c, or r - c + n - 1 for the anti-diagonals)
    m = prof.shape[0]
    X = np.zeros((m, q * q))
    mass_r, mass_c = np.zeros(q), np.zeros(q)
    for i in range(len(rows)):
        mass_r[rlab[i]] += rw[i]
    for i in range(len(cols)):
        mass_c[clab[i]] += cw[i]
    for i in range(len(rows)):
        for k in range(len(cols)):
            cell = rlab[i] * q + clab[k]
            line = rows[i] - cols[k] + n - 1 if anti else rows[i] + cols[k]
            wt = rw[i] * cw[k] / (mass_r[rlab[i]] * mass_c[clab[k]])
            for j in range(m):
                X[j, cell] += wt * prof[j, line]
    return X


def proportional_fit(M: np.ndarray, row_sums: np.ndarray, col_sums: np.ndarray, sweeps: int = 100) -> np.ndarray:
    """``M`` (non-negative) rescaled to the given row and column sums (iterative proportional fitting)."""
    return _ipf(np.array(M, dtype=np.float64), np.asarray(row_sums, np.float64), np.asarray(col_sums, np.float64),
                sweeps)


@njit(cache=True, nogil=True)
def _ipf(M, row_sums, col_sums, sweeps):
    # (compiled: a q x q matrix's sweeps in numpy were a quarter of qian-diagonal's refit)
    q, p = M.shape
    for _ in range(sweeps):
        for a in range(q):
            s = M[a].sum()
            f = row_sums[a] / max(s, 1e-300) if s > 0 else 0.0
            M[a] *= f
        for b in range(p):
            s = M[:, b].sum()
            f = col_sums[b] / max(s, 1e-300) if s > 0 else 0.0
            M[:, b] *= f
        err = 0.0
        for a in range(q):
            err = max(err, abs(M[a].sum() - row_sums[a]))
        if err < 1e-12:
            break
    return M


@njit(cache=True, nogil=True)
def _bic(rss, frames, params):
    return frames * np.log(max(rss, 1e-300) / frames) + params * np.log(frames)


def fit_cells(y: np.ndarray, X: np.ndarray, row_mass: np.ndarray, col_mass: np.ndarray) -> tuple[np.ndarray, bool]:
    """Cell ratios ``s`` ``(q, q)`` from the diagonal frames ``y = X vec(M)``, and whether they beat the product.

    ``row_mass``, ``col_mass``: the segments' weights (``W_row(R_a)``, ``W_col(C_b)``, each summing to 1).
    Returns ``s = 1`` where the cells are empty or the Bayesian information criterion prefers the product.
    The masses by non-negative least squares with the marginals as heavily weighted equations
    (:func:`_nnls`), made exact by :func:`proportional_fit`.
    """
    s, used = _fit_cells(np.asarray(y, np.float64), np.asarray(X, np.float64), np.asarray(row_mass, np.float64),
                         np.asarray(col_mass, np.float64))
    return s, bool(used)


@njit(cache=True, nogil=True)
def _fit_cells(y, X, row_mass, col_mass):
    # (compiled with its NNLS: SciPy's nnls and the numpy around it were a third of the cells' refit)
    q = len(row_mass)
    m = len(y)
    A = np.zeros((m + 2 * q, q * q))
    b = np.zeros(m + 2 * q)
    A[:m] = X
    b[:m] = y
    for a in range(q):
        for c in range(q):
            A[m + a, a * q + c] = _MARGINAL_WEIGHT
            A[m + q + a, c * q + a] = _MARGINAL_WEIGHT
        b[m + a] = _MARGINAL_WEIGHT * row_mass[a]
        b[m + q + a] = _MARGINAL_WEIGHT * col_mass[a]
    M = _ipf(_nnls(A, b, 50 * q * q).reshape(q, q), row_mass, col_mass, 100)
    P = np.outer(row_mass, col_mass)
    rss_cells = ((X @ M.ravel() - y) ** 2).sum()
    rss_product = ((X @ P.ravel() - y) ** 2).sum()
    if _bic(rss_cells, m, (q - 1) ** 2) >= _bic(rss_product, m, 0):
        return (P > 0).astype(np.float64), False
    out = np.zeros((q, q))
    for a in range(q):
        for c in range(q):
            if P[a, c] > 0:
                out[a, c] = M[a, c] / max(P[a, c], 1e-300)
    return out, True


@njit(cache=True, nogil=True)
def _nnls(A, b, max_iter):
    """``argmin ||A x - b||, x >= 0``: Lawson & Hanson's active set (algorithm 23.10, 1974) with each passive
    set's least squares from the normal equations (``A^T A`` of 16 columns: LAPACK's SVD per set cost three
    times SciPy's whole fit), the tolerance SciPy's (``max(m, n) ||A||_1 eps``)."""
    m, n = A.shape
    G, g = A.T @ A, A.T @ b
    x = np.zeros(n)
    passive = np.zeros(n, np.bool_)
    tol = max(m, n) * np.abs(A).sum(axis=0).max() * 2.220446049250313e-16
    w = g - G @ x
    skip = np.zeros(n, np.bool_)
    for _ in range(max_iter):
        j, best = -1, tol
        for c in range(n):
            if not passive[c] and not skip[c] and w[c] > best:
                j, best = c, w[c]
        if j < 0:
            break
        passive[j] = True
        first = True
        while True:
            cols = np.flatnonzero(passive)
            z = np.zeros(n)
            zp, ok = _spd_solve(G, g, cols)
            if not ok:  # (only the column just added can make the set dependent: it stays out until one enters)
                passive[j], skip[j] = False, True
                break
            if first:
                skip[:] = False
                first = False
            z[cols] = zp
            if np.all(z[cols] > 0):
                x = z
                break
            alpha = 1.0
            for c in cols:
                if z[c] <= 0 and x[c] - z[c] > 0:
                    alpha = min(alpha, x[c] / (x[c] - z[c]))
            x = x + alpha * (z - x)
            for c in cols:
                if x[c] <= tol:
                    x[c] = 0.0
                    passive[c] = False
            if not passive.any():
                break
        w = g - G @ x
    return x


@njit(cache=True, nogil=True)
def _spd_solve(G, g, cols):
    """``G[cols, cols] z = g[cols]`` by Cholesky; ``ok`` False where a pivot falls below ``1e-12`` of its
    diagonal entry (the columns are numerically dependent: SciPy's QR then gave the least-norm solution)."""
    k = len(cols)
    L = np.zeros((k, k))
    for a in range(k):
        for c in range(a + 1):
            acc = G[cols[a], cols[c]]
            for d in range(c):
                acc -= L[a, d] * L[c, d]
            if a == c:
                if acc <= 1e-12 * G[cols[a], cols[a]] or acc <= 0.0:
                    return np.zeros(k), False
                L[a, a] = np.sqrt(acc)
            else:
                L[a, c] = acc / L[c, c]
    u = np.zeros(k)
    for a in range(k):
        acc = g[cols[a]]
        for d in range(a):
            acc -= L[a, d] * u[d]
        u[a] = acc / L[a, a]
    z = np.zeros(k)
    for a in range(k - 1, -1, -1):
        acc = u[a]
        for d in range(a + 1, k):
            acc -= L[d, a] * z[d]
        z[a] = acc / L[a, a]
    return z, True


def pixel_cells(y, ri, rw, ci, cw, q: int, tables, n: int):
    """One pixel's cells from its line slots: ``(row segments (L,), column segments (L,), s (q, q), used)``.

    ``ri``, ``rw`` (``(L,)``, -1 for unused slots) are the matte's row lines and weights, likewise ``ci``,
    ``cw``; segments are -1 on unused slots. ``y``: the diagonal frames in units of ``(C - F) / rho``, in the
    order of ``tables`` (:func:`frame_tables`).
    """
    ro, rws, rlab, rmass = _lines(np.asarray(ri, np.int64), np.asarray(rw, np.float64), q)
    co, cws, clab, cmass = _lines(np.asarray(ci, np.int64), np.asarray(cw, np.float64), q)
    rlab_out, clab_out = np.full(len(ri), -1, np.int8), np.full(len(ci), -1, np.int8)
    if len(ro) < 2 or len(co) < 2:
        return rlab_out, clab_out, np.ones((q, q)), False
    X = design(ri[ro], rws, rlab, ci[co], cws, clab, q, tables, n)
    s, used = fit_cells(y, X, rmass, cmass)
    rlab_out[ro], clab_out[co] = rlab, clab
    return rlab_out, clab_out, s, used


@njit(cache=True, nogil=True)
def _lines(index, weight, q):
    """A pixel's used line slots in line order, their weights (summing to 1), :func:`segments` and the
    segments' weights: compiled, one pixel's few lines in numpy were a third of the cells' refit."""
    used = np.flatnonzero((index >= 0) & (weight > 0))
    order = used[np.argsort(index[used], kind="mergesort")]
    w = weight[order]
    total = w.sum()
    if total > 0:
        w = w / total
    lab = np.zeros(len(order), np.int64)
    mass = np.zeros(q)
    if not len(order):
        return order, w, lab, mass
    mid = (np.cumsum(w) - 0.5 * w) / w.sum()  # (segments' own arithmetic)
    for i in range(len(order)):
        lab[i] = min(max(int(mid[i] * q), 0), q - 1)
        mass[lab[i]] += w[i]
    return order, w, lab, mass


def pair_ratios(row_cell: np.ndarray, col_cell: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """``(p, L, L')``: the ratio ``s`` of each (row slot, column slot) pair, 1 where a pixel has no cells.

    ``row_cell`` ``(p, L)`` and ``col_cell`` ``(p, L')`` are the slots' segments (-1: unused, or no cells),
    ``ratio`` ``(p, q, q)`` the pixels' ``s``.
    """
    # a pixel without cells has every slot in segment 0, whose ratio ratios_or_one makes 1
    S = ratios_or_one(row_cell, col_cell, ratio)
    p = np.arange(len(row_cell))[:, None, None]
    return S[p, np.maximum(row_cell, 0)[:, :, None], np.maximum(col_cell, 0)[:, None, :]].astype(np.float32)


def ratios_or_one(row_cell: np.ndarray, col_cell: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """``(p, q, q)``: each pixel's ``s``, and for a pixel without cells (every slot -1, so every line counts
    as segment 0) 1 at ``(0, 0)`` and 0 elsewhere: the product."""
    has = (row_cell >= 0).any(axis=1) & (col_cell >= 0).any(axis=1)
    one = np.zeros(ratio.shape[1:])
    one[0, 0] = 1.0
    return np.where(has[:, None, None], ratio, one)
