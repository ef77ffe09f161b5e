"""DGS compiled per pixel (numba): :func:`dgs_pixels`, the kernel behind :func:`extract.solvers.dgs.dgs`.

Each pixel runs CoSaMP's loop with the group prior to the end in compiled code (no batch bookkeeping),
with the normal-equation solves of :mod:`extract.solvers.kernels`. Selections are O(n) partitions, the
group scores sum in the numpy form's order, so a well-determined problem takes the numpy form's steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import frame_solve, frame_workspace, group_energy, normal_solve, workspace
from .select import mark_largest


@njit(nogil=True, cache=True)
def _scores(e, w2, radius, rows, cols, z):
    """DGS's scores, as :func:`extract.solvers.dgs.group_scores` (same summation order): the groups laid out
    as planes of ``rows x cols`` (``rows = 1``: a line), neighbours along a row, then along a column."""
    n = len(e)
    if rows == 1 and cols == n:
        # a line: the same sums as below (each score adds its neighbours in the same order), as whole shifted
        # passes the compiler vectorises instead of a branch per neighbour
        for f in range(n):
            z[f] = e[f]
        for t in range(1, radius + 1):
            for f in range(t, n):
                z[f] += w2 * e[f - t]
            for f in range(n - t):
                z[f] += w2 * e[f + t]
        return
    for f in range(n):
        v = e[f]
        c = f % cols
        for t in range(1, radius + 1):
            if c - t >= 0:
                v += w2 * e[f - t]
            if c + t < cols:
                v += w2 * e[f + t]
        if rows > 1:
            r = (f // cols) % rows
            for t in range(1, radius + 1):
                if r - t >= 0:
                    v += w2 * e[f - t * cols]
                if r + t < rows:
                    v += w2 * e[f + t * cols]
        z[f] = v


@njit(nogil=True, cache=True)
def _columns(sel, g, cols):
    """The real columns of the selected groups into ``cols``; returns how many."""
    m = 0
    for f in range(len(sel)):
        if sel[f]:
            for t in range(g):
                cols[m] = g * f + t
                m += 1
    return m


@njit(nogil=True, cache=True)
def _workspace(R, band, cap, M, N):
    """What one pixel's DGS reuses: the solves' workspace, support columns, the proxy, the iterate, group
    energies and scores, two selections, a scratch for :func:`mark_largest`, the frames' side's workspace,
    the iterate's non-zeros."""
    return (workspace(cap), np.empty(cap, np.int64), np.empty(R), np.empty(R), np.empty(band), np.empty(band),
            np.zeros(band, np.bool_), np.zeros(band, np.bool_), np.empty(band), frame_workspace(M, N),
            np.empty(R, np.int64))


@njit(nogil=True, cache=True)
def _dgs_pixel(G, T, fr, Aty_b, yy_b, y_b, x0, K, w2, radius, grid_rows, grid_cols, max_iter, tol_b, patience,
               allowed_b, prune_w2, g, ridge, ctab, omega, AT, ws, best_b):
    """One pixel's DGS to the end (the body of :func:`dgs_pixels`); the best iterate into ``best_b``.
    Returns ``(residual, iterations)``."""
    work, cols, c, x, e, z, sel, keep, buf, fw, nz = ws
    R = len(Aty_b)
    band = R // g
    use_frames = ctab.shape[0] > 0 and g == 2
    M, N = len(omega), ctab.shape[1]
    res = 1.0 if yy_b > 0 else 0.0
    iters = 0
    if not res > tol_b:
        return res, iters
    # the iterate and its non-zeros in ascending order (the loops below visit only those, in the order a scan of
    # the whole iterate would: the same sums)
    nnz = 0
    for j in range(R):
        x[j] = x0[j]
        if x[j] != 0:
            nz[nnz] = j
            nnz += 1
    stale = 0
    for _ in range(max_iter):
        # the proxy: A^T (y - A x) from A^T y and the Gram rows of x's non-zeros
        for j in range(R):
            c[j] = Aty_b[j]
        for t in range(nnz):
            i = nz[t]
            xi = x[i]
            for j in range(R):
                c[j] -= xi * G[i, j]
        group_energy(c, g, e)
        _scores(e, w2, radius, grid_rows, grid_cols, z)
        for f in range(len(allowed_b)):
            if not allowed_b[f]:
                z[f] = 0.0
        # merge the 2K best candidates with the current support, least squares on the union
        sel[:] = False
        mark_largest(z, band, 2 * K, sel, buf)
        for t in range(nnz):
            sel[nz[t] // g] = True
        m = _columns(sel, g, cols)
        # a merged support with more unknowns than frames: on the frames' side where the operator offers its
        # cosine table (frequency operators) and that is cheaper (flops of the two factorisations and of h)
        if m and use_frames and m ** 3 > M ** 3 + 3 * (m // 2) * N:
            frame_solve(ctab, omega, AT, y_b, cols, m, ridge, work[2], fw, work)
        elif m:
            normal_solve(G, T, fr, Aty_b, cols, m, ridge, work)
        # prune to the K strongest, least squares on them
        if prune_w2 == 0.0:
            # CoSaMP's rule: the scores are the merged groups' own energies, so select among those m / g
            # (in group order, as over the whole band: the same ties) instead of the whole band
            for i in range(0, m, g):
                v = 0.0
                for t in range(g):
                    v += work[2][i + t] ** 2
                z[i // g] = v
                keep[i // g] = False
            mark_largest(z, m // g, K, keep, buf)
            kept = 0
            for i in range(0, m, g):
                if keep[i // g]:
                    for t in range(g):
                        cols[kept] = cols[i + t]
                        kept += 1
            m = kept
        else:
            e[:] = 0.0
            for i in range(0, m, g):
                v = 0.0
                for t in range(g):
                    v += work[2][i + t] ** 2
                e[cols[i] // g] = v
            _scores(e, prune_w2, radius, grid_rows, grid_cols, z)
            sel[:] = False
            mark_largest(z, band, K, sel, buf)
            m = _columns(sel, g, cols)
        fit = normal_solve(G, T, fr, Aty_b, cols, m, ridge, work) if m else 0.0
        for t in range(nnz):
            x[nz[t]] = 0.0
        nnz = 0
        for i in range(m):
            x[cols[i]] = work[2][i]
            if work[2][i] != 0:
                nz[nnz] = cols[i]
                nnz += 1
        rn = np.sqrt(max(yy_b - fit, 0.0) / yy_b)
        iters += 1
        if rn < res * (1 - 1e-9):
            for j in range(R):
                best_b[j] = x[j]
            res = rn
            stale = 0
        else:
            stale += 1
        if res <= tol_b or stale >= patience:
            break
    return res, iters


@njit(nogil=True, cache=True)
def dgs_pixels(gram, rows, T, fr, Aty, yy, X0, K, w2, radius, grid_rows, grid_cols, max_iter, tol, patience,
               allowed, prune_w2, g, ridge, y, ctab, omega, AT):
    """DGS (CoSaMP with the group prior) for every pixel to the end, in the real layout.

    The compiled form of :func:`extract.solvers.dgs.dgs` (groups on a line, or on planes of ``grid_rows x
    grid_cols`` blocks: the operator's ``grid``'s last two axes): same selection, pruning and
    stopping rules, each pixel iterating until it stops (no batch bookkeeping). ``X0`` ``(B, R)`` is the
    warm start (zeros: cold), ``allowed`` ``(B, K_band)`` or ``(0, 0)`` for every group, ``w2`` and
    ``prune_w2`` the squared neighbour weights of selection and pruning, ``tol`` per pixel; ``y`` the frames,
    ``ctab``, ``omega``, ``AT`` the operator's :attr:`~extract.operators.FrequencyOperator.frame_parts` (or
    empty: no solve on the frames' side).

    Returns
    -------
    best : ndarray, shape (B, R)
        The iterate with the smallest residual.
    res : ndarray, shape (B,)
    iters : ndarray of int64, shape (B,)
    """
    B, R = Aty.shape
    band = R // g
    best = np.zeros((B, R))
    res = np.zeros(B)
    iters = np.zeros(B, np.int64)
    start = 0
    for b in range(B):
        nz = 0
        for f in range(band):
            for t in range(g):
                if X0[b, g * f + t] != 0:
                    nz += 1
                    break
        start = max(start, nz)
    cap = (2 * K + max(K, start)) * g  # CoSaMP merges 2K candidates with the current support
    ws = _workspace(R, band, cap, len(omega), ctab.shape[1])
    every = np.zeros(0, np.bool_)
    for b in range(B):
        res[b], iters[b] = _dgs_pixel(gram[rows[b]], T, fr, Aty[b], yy[b], y[b], X0[b], K, w2, radius, grid_rows,
                                      grid_cols, max_iter, tol[b], patience,
                                      allowed[b] if allowed.shape[0] > 0 else every, prune_w2, g, ridge, ctab,
                                      omega, AT, ws, best[b])
    return best, res, iters


@njit(nogil=True, cache=True)
def _schedule_path(start, schedule, stall, patience, tol_b, have, rlev):
    """AdaDGS's rule over the schedule's steps from ``start`` (the best residual from 1): each step's residual
    ``rlev[s]`` where ``have[s]``. Returns ``(chosen step, its residual, stale steps, -1)``, or ``(.., s)``
    with ``s`` the first step it needs that is not computed yet."""
    res, chosen, stale = 1.0, -1, 0
    for s in range(start, len(schedule)):
        if not have[s]:
            return chosen, res, stale, s
        if rlev[s] < stall * res:
            res, chosen, stale = rlev[s], s, 0
        else:
            stale += 1
        if res <= tol_b or stale >= patience:
            break
    return chosen, res, stale, -1


@njit(nogil=True, cache=True)
def adadgs_pixels(gram, rows, T, fr, Aty, yy, schedule, stall, patience, tol, w2, radius, grid_rows, grid_cols,
                  max_iter, inner_patience, inner_tol, allowed, prune_w2, g, ridge, y, ctab, omega, AT, scan):
    """AdaDGS (:func:`extract.solvers.dgs.adadgs`) for every pixel, all its ``K`` in compiled code.

    Each pixel runs DGS from a cold start (to ``inner_tol``, :func:`~extract.solvers.dgs.dgs`'s default, or to
    the pixel's ``tol`` where that is larger: the schedule stops there, so more iterations only fit the noise)
    at every ``K`` of ``schedule`` until its residual reaches ``tol`` or ``patience`` steps bring no
    residual below ``stall`` times its best: the same steps as the batched loop, without its per-step
    gathers of every active pixel's rows. ``scan``: the problems are pixels in scan order, so each first
    follows the rule from one step below the ``K`` its predecessor used; where that first step is the one
    chosen (no larger ``K`` was worth its groups, so a smaller one may be enough), the rule runs again from
    ``K = 1``, computing only the steps not yet computed (each step is a cold start: the same result
    whenever it is computed), so such a pixel gets exactly what it gets without ``scan``. Returns ``(X (B,
    R), residual, iterations, K used, stale steps)``.
    """
    B, R = Aty.shape
    band = R // g
    L = len(schedule)
    X = np.zeros((B, R))
    res = np.zeros(B)
    iters = np.zeros(B, np.int64)
    used = np.zeros(B, np.int64)
    stale = np.zeros(B, np.int64)
    ws = _workspace(R, band, 3 * schedule.max() * g, len(omega), ctab.shape[1])
    cold = np.zeros(R)
    xlev = np.zeros((L, R))  # each computed step's iterate, its residual, whether computed
    rlev = np.ones(L)
    have = np.zeros(L, np.bool_)
    every = np.zeros(0, np.bool_)
    level = 0  # the step of the K the previous problem used
    for b in range(B):
        res[b] = 1.0 if yy[b] > 0 else 0.0
        if not res[b] > tol[b]:
            level = 0
            continue
        have[:] = False
        start = max(level - 1, 0) if scan else 0
        while True:
            chosen, rb, st, missing = _schedule_path(start, schedule, stall, patience, tol[b], have, rlev)
            if missing >= 0:
                xlev[missing, :] = 0.0
                # a step stops at the pixel's own target too: the schedule stops there, more would fit noise
                rlev[missing], it = _dgs_pixel(gram[rows[b]], T, fr, Aty[b], yy[b], y[b], cold, schedule[missing], w2,
                                               radius, grid_rows, grid_cols, max_iter, max(inner_tol, tol[b]),
                                               inner_patience,
                                               allowed[b] if allowed.shape[0] > 0 else every, prune_w2, g, ridge,
                                               ctab, omega, AT, ws, xlev[missing])
                have[missing] = True
                iters[b] += it
            elif start > 0 and chosen == start:
                start = 0
            else:
                break
        if chosen >= 0:
            for j in range(R):
                X[b, j] = xlev[chosen, j]
            res[b], used[b] = rb, schedule[chosen]
        stale[b] = st
        level = max(chosen, 0)
    return X, res, iters, used, stale
