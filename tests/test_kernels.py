"""The compiled solver kernels (extract/solvers/kernels.py) against their numpy forms and LAPACK through numpy."""

import importlib

import numpy as np
import pytest

from envmatte.acquisition.backdrops import period
from envmatte.extract.operators import BlockOperator, FrequencyOperator, band
from envmatte.extract.solvers import dgs_compiled, kernels, select
from envmatte.extract.solvers.common import lstsq_support

dgs_mod = importlib.import_module("envmatte.extract.solvers.dgs")


def _op(n=256, k=2, M=60, seed=0):
    rng = np.random.default_rng(seed)
    N = period(n, k, 11)
    return FrequencyOperator(np.sort(rng.choice(N, M, replace=False)), band(n, k, 10), N)


def _planted(op, B, s, seed=1):
    rng = np.random.default_rng(seed)
    X = np.zeros((B, op.shape[1]), complex)
    for b in range(B):
        idx = rng.integers(0, op.shape[1] - s) + np.arange(s)
        X[b, idx] = rng.uniform(0.2, 1.0, s) * np.exp(1j * rng.uniform(0, 2 * np.pi, s))
    return X


def test_normal_solve_matches_numpy_and_falls_back_to_lu():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((30, 16))
    G = A.T @ A
    S = np.array([[0, 3, 5, 9], [2, 4, 6, 0]])
    valid = np.array([[True, True, True, True], [True, True, True, False]])  # the second pixel padded
    Aty = rng.standard_normal((2, 16))
    coef, fit = kernels.support_normal_solve(G[None], np.zeros(2, np.int64), Aty, S, valid, 1, 0.0)
    for b in range(2):
        cols = S[b][valid[b]]
        x = np.linalg.solve(G[np.ix_(cols, cols)], Aty[b, cols])
        np.testing.assert_allclose(coef[b][valid[b]], x, rtol=1e-10)
        assert fit[b] == pytest.approx(x @ Aty[b, cols], rel=1e-10)
        assert np.all(coef[b][~valid[b]] == 0)
    # an indefinite matrix: Cholesky fails, the LU fallback still solves it (as numpy's solve would)
    H = np.diag([2.0, -1.0, 3.0])
    coef, _ = kernels.support_normal_solve(H[None], np.zeros(1, np.int64), np.ones((1, 3)), np.array([[0, 1, 2]]),
                                           np.ones((1, 3), bool), 1, 0.0)
    np.testing.assert_allclose(coef[0], [0.5, -1.0, 1 / 3], rtol=1e-12)


def test_compiled_dgs_equals_the_numpy_form():
    # well-determined supports (K = 3, M = 60): the two forms take the same steps, not only the same answer
    op = _op(M=60)
    X = _planted(op, 300, 3)
    rng = np.random.default_rng(4)
    y = op.forward(X) + 0.01 * rng.standard_normal((300, 60))
    tol = np.full(300, 1e-9)
    args = (op, y, 3, 0.5, 1, 30, tol, 2, None, False, None, None)
    a, c = dgs_mod._dgs_batched(*args), dgs_mod._dgs_compiled(*args)
    assert np.array_equal(a.X != 0, c.X != 0)
    np.testing.assert_array_equal(a.iterations, c.iterations)
    np.testing.assert_allclose(c.residual, a.residual, rtol=1e-8)
    np.testing.assert_allclose(c.X, a.X, atol=1e-9)
    # noise-free: both recover the planted signal
    clean = dgs_mod._dgs_compiled(op, op.forward(X), *args[2:])
    assert np.mean(np.linalg.norm(clean.X - X, axis=1) / np.linalg.norm(X, axis=1) < 1e-6) >= 0.99


def test_compiled_dgs_with_merged_supports_wider_than_m_follows_the_numpy_form():
    # K = 8 at M = 40: CoSaMP's merged supports (3K groups, 48 reals) are wider than M, so the compiled form
    # solves them on the frames' side (frame_solve) where the numpy form solves the ridge normal equations;
    # the ridge makes those ill-conditioned (cond ~ ||G|| / ridge ~ 1e11), so rounding may part them on a few
    # pixels, not on most (measured: on none); noise-free likewise (16 of 40 reals: both recover a third). The
    # compiled form reads the Gram matrix's entries from its tables (kernels._gather_tables), which differ from
    # the product's in the last bits: at cond 1e11 that moves the noise-free residuals (~1e-6) by up to 7e-9
    # (measured; 1.5e-10 with the product's entries), so atol is 1e-8
    op = _op(M=40)
    m, N = 48, op.N
    assert m**3 > 40**3 + 3 * (m // 2) * N  # the kernel's rule for the frames' side holds for these supports
    X = _planted(op, 200, 8)
    for noise in (0.01, 0.0):
        y = op.forward(X) + noise * np.random.default_rng(6).standard_normal((200, 40))
        args = (op, y, 8, 0.5, 1, 30, np.full(200, 1e-9), 2, None, False, None, None)
        a, c = dgs_mod._dgs_batched(*args), dgs_mod._dgs_compiled(*args)
        same = np.all((a.X != 0) == (c.X != 0), axis=1) & (a.iterations == c.iterations)
        assert same.mean() >= 0.95
        np.testing.assert_allclose(c.residual[same], a.residual[same], rtol=1e-6, atol=1e-8)
    exact = np.linalg.norm(c.X - X, axis=1) / np.linalg.norm(X, axis=1) < 1e-6
    assert 0.2 < exact.mean() < 0.6


def test_compiled_dgs_honours_allowed_groups_and_warm_starts():
    op = _op(M=60)
    X = _planted(op, 50, 2)
    y = op.forward(X)
    allowed = np.ones((50, op.shape[1]), bool)
    allowed[:, :64] = False
    r = dgs_mod.dgs(op, y, 2, allowed=allowed)
    assert not np.any(r.X[:, :64])
    # a warm start off the truth (one wrong group added): both forms take the same steps from it
    X0 = X.copy()
    X0[:, -1] = 0.3
    args = (op, y, 2, 0.5, 1, 30, np.full(50, 1e-9), 2, X0, False, allowed, None)
    a, c = dgs_mod._dgs_batched(*args), dgs_mod._dgs_compiled(*args)
    np.testing.assert_array_equal(a.iterations, c.iterations)
    np.testing.assert_allclose(c.X, a.X, atol=1e-9)
    np.testing.assert_allclose(c.X, X, atol=1e-6)


def test_lstsq_support_without_gram_rows_uses_numpy():
    class Plain:  # a user's operator that only gathers Gram blocks
        group_size, dtype = 2, complex

        def __init__(self, op):
            self.op = op

        def real_adjoint(self, y):
            return self.op.real_adjoint(y)

        def gram_block(self, cols):
            return self.op.gram_block(cols)

    op = _op(M=40)
    rng = np.random.default_rng(5)
    y = rng.standard_normal((4, 40))
    mask = np.zeros((4, op.shape[1]), bool)
    mask[:, [3, 4, 50]] = True
    a, ra = lstsq_support(op, y, mask, with_residual=True)
    b, rb = lstsq_support(Plain(op), y, mask, with_residual=True)
    np.testing.assert_allclose(a, b, rtol=1e-9)
    np.testing.assert_allclose(ra, rb, rtol=1e-9)


def test_compiled_dgs_on_a_block_grid_equals_the_numpy_form():
    # Duan et al.'s levels: real block weights on a 2-D grid (the prior scores a block with its 4 neighbours),
    # one shared matrix (coarse) and one per pixel (fine)
    rng = np.random.default_rng(7)
    G = 6
    A = rng.random((40, G * G)) - 0.5
    w = np.zeros((80, G * G))
    for b in range(80):
        r, c = rng.integers(0, G - 1, 2)
        for dr, dc in ((0, 0), (0, 1), (1, 0)):
            w[b, (r + dr) * G + c + dc] = rng.uniform(0.2, 1.0)
    for op in (BlockOperator(A, (1, G, G)), BlockOperator(A + 0.1 * rng.random((80, 40, G * G)), (1, G, G))):
        y = op.forward(w) + 1e-3 * rng.standard_normal((80, 40))
        args = (op, y, 3, 0.5, 1, 30, np.full(80, 1e-9), 2, None, False, None, None)
        a, c = dgs_mod._dgs_batched(*args), dgs_mod._dgs_compiled(*args)
        assert np.array_equal(a.X != 0, c.X != 0)
        np.testing.assert_array_equal(a.iterations, c.iterations)
        np.testing.assert_allclose(c.X, a.X, atol=1e-9)
    # the 2-D scores themselves against group_scores
    e = rng.random((1, 2 * G * G))
    z = np.empty(2 * G * G)
    dgs_compiled._scores(e[0], 0.25, 1, G, G, z)
    np.testing.assert_array_equal(z, dgs_mod.group_scores(e, 0.5, 1, (2, G, G))[0])


@pytest.mark.parametrize("k", [1, 2, 7, select.INSERT_MAX, select.INSERT_MAX + 1, 60])
def test_selection_marks_the_k_largest_positive_scores_first_ties_first(k):
    # the reference: a stable sort (ties in index order), non-positive scores never marked
    rng = np.random.default_rng(k)
    z = rng.choice(np.array([0.0, -1.0, 0.5, 0.25, 2.0]), 80) * rng.choice([1.0, 1.0, 3.0], 80)
    z[rng.choice(80, 20, replace=False)] = rng.uniform(0.01, 5.0, 20)  # distinct values among the repeats
    buf = np.empty(80)
    for n in (80, 37):
        sel = np.zeros(80, bool)
        select.mark_largest(z, n, k, sel, buf)
        order = np.argsort(-z[:n], kind="stable")[:min(k, n)]
        want = np.zeros(80, bool)
        want[order[z[order] > 0]] = True
        np.testing.assert_array_equal(sel, want)
        assert select.kth_largest(z, n, min(k, n), buf) == np.sort(z[:n])[::-1][min(k, n) - 1]


@pytest.mark.parametrize("M", [40, 90])
def test_compiled_adadgs_takes_the_loops_steps(M):
    # the compiled AdaDGS (every K of a pixel in one kernel) against the loop over K of the compiled DGS on the
    # active pixels: the same supports, residuals, K and flags to the bit, where the merged supports are wider
    # than M (M = 40: solved on the frames' side) and where they are not (M = 90)
    op = _op(M=M)
    X = _planted(op, 24, 6)
    X[::3] += _planted(op, 8, 9, seed=5)  # wider supports on a third of the pixels
    y = op.forward(X) + 0.01 * np.random.default_rng(2).standard_normal((24, M))
    K_max = M // 4
    r = dgs_mod.adadgs(op, y, K_max=K_max, tol=1e-3)
    ref = dgs_mod._adadgs_loop(op, y, K_max, np.full(24, 1e-3), 0.9, 3, 1.5, 1)
    np.testing.assert_array_equal(r.info["K"], ref.info["K"])
    assert K_max in r.info["K"] and len(set(r.info["K"])) >= 2  # pixels stop at different K, the cap included
    np.testing.assert_array_equal(r.X, ref.X)
    np.testing.assert_array_equal(r.residual, ref.residual)
    np.testing.assert_array_equal(r.iterations, ref.iterations)
    np.testing.assert_array_equal(r.capped, ref.capped)


def test_frames_side_solve_equals_the_normal_equations():
    # a support wider than M: A_S^T (A_S A_S^T + r I)^-1 y against (A_S^T A_S + r I)^-1 A_S^T y in numpy, both
    # at a ridge large enough for the second to be well conditioned (the identity holds for any ridge)
    op = _op(M=30)
    ctab, omega, AT = op.frame_parts
    rng = np.random.default_rng(3)
    groups = np.sort(rng.choice(op.shape[1], 25, replace=False))
    cols = np.sort(np.r_[2 * groups, 2 * groups + 1]).astype(np.int64)
    y = rng.standard_normal(30)
    ridge = 1e-3
    A = op.real[:, cols]
    want = np.linalg.solve(A.T @ A + ridge * np.eye(50), A.T @ y)
    out = np.empty(50)
    kernels.frame_solve(ctab, omega, AT, y, cols, 50, ridge, out, kernels.frame_workspace(30, op.N), kernels.workspace(50))
    np.testing.assert_allclose(out, want, rtol=1e-8, atol=1e-10)


def test_normal_solve_from_the_gram_tables_is_the_products_solve():
    # a frequency operator's Gram entries are half sums of two tables (gram_tables); the least squares that
    # reads them (whole groups, the lower triangle only) must solve what the dense product gives, to rounding:
    # the reference is numpy's solve on op.real's columns, independent of both kernels
    op = _op(M=60)
    T, fr = op.gram_tables
    assert T.shape == (2, 3 * op.N)
    rng = np.random.default_rng(3)
    groups = np.sort(rng.choice(op.shape[1], 12, replace=False))
    cols = np.stack([2 * groups, 2 * groups + 1], axis=1).ravel()
    y = rng.standard_normal(60)
    Aty, ridge = op.real.T @ y, 1e-6
    A = op.real[:, cols]
    want = np.linalg.solve(A.T @ A + ridge * np.eye(24), A.T @ y)
    for tables in ((T, fr), (np.zeros((2, 0)), np.zeros(0, np.int64))):  # the tables, the dense matrix
        work = kernels.workspace(24)
        fit = kernels.normal_solve(op.gram, *tables, Aty, cols, 24, ridge, work)
        np.testing.assert_allclose(work[2][:24], want, rtol=1e-9, atol=1e-12)
        assert fit == pytest.approx(want @ (A.T @ y), rel=1e-10)
    # the tables alone hold every entry: rebuilt from them, the whole matrix is the product's
    f1, f2 = np.meshgrid(fr, fr, indexing="ij")
    C, S = T[0], T[1]
    dm, dp = f1 - f2 + op.N, f1 + f2 + op.N
    G = np.empty_like(op.gram)
    G[0::2, 0::2], G[1::2, 1::2] = 0.5 * (C[dm] + C[dp]), 0.5 * (C[dm] - C[dp])
    G[0::2, 1::2], G[1::2, 0::2] = 0.5 * (S[dm] - S[dp]), -0.5 * (S[dm] + S[dp])
    np.testing.assert_allclose(G, op.gram, atol=1e-11 * np.abs(op.gram).max())


def test_scan_order_starts_below_the_neighbours_k_and_falls_back_where_fewer_fit():
    # pixels in scan order: a run of wide supports (they need the largest K), then sparse ones (3 groups). With
    # scan_order each pixel first follows AdaDGS's rule from one schedule step below the K its predecessor used:
    # the wide run's pixels skip the small K (fewer iterations, the same K and residual as the whole schedule);
    # the first sparse pixel chooses that first step (14 before 22: no larger K is worth it) and so runs the
    # rule again from K = 1, reusing the steps it has: exactly the whole schedule's K and X (without that
    # fallback it would keep the neighbour's K). tol 1e-6 is below the ridge's floor (1.4e-6 here), so the
    # sparse pixels stop by the stall rule, not the tolerance
    op = _op(M=90)
    wide = _planted(op, 8, 14, seed=7) + _planted(op, 8, 8, seed=8)
    X = np.concatenate([wide, _planted(op, 8, 3, seed=9)])
    y = op.forward(X)
    full = dgs_mod.adadgs(op, y, tol=1e-6)
    scan = dgs_mod.adadgs(op, y, tol=1e-6, scan_order=True)
    K_max = 90 // 4
    np.testing.assert_array_equal(full.info["K"], [K_max] * 8 + [3] * 8)
    np.testing.assert_array_equal(scan.info["K"], full.info["K"])
    np.testing.assert_array_equal(scan.X[8:], full.X[8:])
    np.testing.assert_array_equal(scan.residual[8:], full.residual[8:])
    np.testing.assert_allclose(scan.residual, full.residual, rtol=1e-6)
    np.testing.assert_array_equal(scan.capped, full.capped)
    assert scan.iterations[1:8].sum() < 0.8 * full.iterations[1:8].sum()
    assert np.all(scan.iterations[9:] <= full.iterations[9:])
    # the first sparse pixel: the neighbour's steps tried, then the smaller ones
    assert scan.iterations[8] > full.iterations[8]
