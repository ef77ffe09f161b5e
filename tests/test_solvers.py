"""Solvers of Eq. (3) against planted signals and an exact convex solver (cvxpy, tests only)."""

import numpy as np
import pytest

from envmatte.acquisition.backdrops import period
from envmatte.extract.operators import FrequencyOperator, band
from envmatte.extract.solvers import SOLVERS, get_solver
from envmatte.extract.solvers.common import SolverResult, lstsq_support


def _op(n=256, k=2, M=60, seed=0, o=11):
    rng = np.random.default_rng(seed)
    N = period(n, k, o)
    return FrequencyOperator(np.sort(rng.choice(N, M, replace=False)), band(n, k, 10), N)


def _planted(op, B, s, seed=1, clustered=True):
    rng = np.random.default_rng(seed)
    X = np.zeros((B, op.shape[1]), complex)
    for b in range(B):
        idx = (rng.integers(0, op.shape[1] - s) + np.arange(s)) if clustered else rng.choice(op.shape[1], s, replace=False)
        X[b, idx] = rng.uniform(0.2, 1.0, s) * np.exp(1j * rng.uniform(0, 2 * np.pi, s))
    return X


BATCHED = ["dgs", "fista"]  # spgl1 is the slow per-pixel baseline: tested on fewer pixels below


@pytest.mark.parametrize("name", BATCHED)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_planted_sparse_signals_are_recovered(name, dtype):
    # s = 3 complex groups among 128, M = 60 real measurements: comfortably above s log(N/s)
    op = _op(n=256, k=2, M=60)
    X = _planted(op, 200, 3)
    y = op.forward(X).astype(dtype)
    r = get_solver(name)(op, y)
    err = np.linalg.norm(r.X - X, axis=1) / np.linalg.norm(X, axis=1)
    assert np.mean(err < 1e-3) >= 0.99, np.sort(err)[-5:]
    assert np.all(np.isfinite(r.X)) and np.median(r.residual) < 1e-4


@pytest.mark.parametrize("M,N_odd", [(37, True), (38, False)])
def test_odd_and_even_sizes(M, N_odd):
    op = _op(n=128, k=2, M=M, o=11 if N_odd else 12)
    assert (op.N % 2 == 1) == N_odd
    X = _planted(op, 50, 2)
    Xh = get_solver("dgs")(op, op.forward(X)).X
    assert np.mean(np.linalg.norm(Xh - X, axis=1) / np.linalg.norm(X, axis=1) < 1e-3) >= 0.98


def test_frequencies_near_nyquist():
    # o = 10 puts f_max at (N - 10) / 2: the band's top is 5 bins below Nyquist
    op = _op(n=128, k=1, M=80, o=10)
    assert op.freqs.max() == (op.N - 10) // 2
    X = np.zeros((1, op.shape[1]), complex)
    X[0, -3:] = [0.5, 1.0 * np.exp(1j), 0.3j]
    np.testing.assert_allclose(get_solver("dgs")(op, op.forward(X)).X, X, atol=1e-6)


def test_too_few_measurements_degrade_gracefully():
    # 12 real measurements cannot pin down 10 complex groups: no NaN, no exception, a large residual
    op = _op(n=256, k=2, M=12)
    X = _planted(op, 30, 10, clustered=False)
    for name in SOLVERS:
        r = get_solver(name)(op, op.forward(X))
        assert np.all(np.isfinite(r.X)) and np.all(np.isfinite(r.residual))
    # an overfit is possible with M that small; but a wrong model shows: noise is not fit exactly
    rng = np.random.default_rng(5)
    y = rng.standard_normal((30, 12))
    assert np.all(get_solver("dgs")(op, y, K_max=1).residual > 0.3)


def test_per_pixel_baseline_recovers_planted_signals():
    pytest.importorskip("spgl1")
    op = _op(n=256, k=2, M=60)
    X = _planted(op, 5, 3)
    np.testing.assert_allclose(get_solver("spgl1")(op, op.forward(X)).X, X, atol=1e-3)


def test_zero_signal_gives_zero():
    op = _op()
    for name in SOLVERS:
        r = get_solver(name)(op, np.zeros((4, op.shape[0])))
        assert not r.X.any() and not r.residual.any()


def test_unknown_solver_lists_known():
    with pytest.raises(ValueError, match="dgs"):
        get_solver("omp")


def test_lstsq_support_matches_dense_solve():
    op = _op(n=64, M=40)
    rng = np.random.default_rng(3)
    y = rng.standard_normal((5, 40))
    mask = np.zeros((5, op.shape[1]), bool)
    for b in range(5):
        mask[b, rng.choice(op.shape[1], 4, replace=False)] = True
    X, res = lstsq_support(op, y, mask, with_residual=True)
    for b in range(5):
        cols = np.flatnonzero(np.repeat(mask[b], 2))
        sol, *_ = np.linalg.lstsq(op.real[:, cols], y[b], rcond=None)
        xb = np.stack([X[b].real, X[b].imag], -1).ravel()[cols]
        np.testing.assert_allclose(xb, sol, atol=1e-8)
        r = np.linalg.norm(y[b] - op.real[:, cols] @ sol) / np.linalg.norm(y[b])
        assert res[b] == pytest.approx(r, abs=1e-6)


def test_solvers_match_exact_basis_pursuit():
    cp = pytest.importorskip("cvxpy")
    # tiny problem: 20 complex unknowns, 24 real measurements, 2 groups: the L1 minimiser is unique
    op = _op(n=40, k=2, M=24, seed=4)
    X = _planted(op, 6, 2, seed=7)
    y = op.forward(X)
    for b in range(len(X)):
        z = cp.Variable(op.shape[1], complex=True)
        prob = cp.Problem(cp.Minimize(cp.sum(cp.abs(z))), [cp.real(op.E @ z) == y[b]])
        prob.solve()
        exact = z.value
        np.testing.assert_allclose(exact, X[b], atol=1e-4)  # basis pursuit finds the planted signal
        for name in SOLVERS:
            np.testing.assert_allclose(get_solver(name)(op, y[b:b + 1]).X[0], exact, atol=1e-3)


def test_residual_correlation_matches_forward_adjoint():
    op = _op(n=64, M=30)
    rng = np.random.default_rng(9)
    y = rng.standard_normal((4, 30))
    X = _planted(op, 4, 3)
    np.testing.assert_allclose(op.residual_correlation(op.real_adjoint(y), X), op.adjoint(y - op.forward(X)),
                               atol=1e-10)


def test_every_solver_takes_noise_and_returns_one_record():
    # planted 3-group signals plus white noise of known level: given that level, no solver fits below it
    # (the discrepancy principle), and each still finds the planted frequencies; without it, they fit noise
    op = _op(n=256, k=2, M=60)
    X = _planted(op, 8, 3)
    clean = op.forward(X)
    rng = np.random.default_rng(11)
    sigma = 0.03 * np.linalg.norm(clean, axis=1, keepdims=True) / np.sqrt(op.shape[0])
    y = clean + sigma * rng.standard_normal(clean.shape)
    level = np.sqrt(op.shape[0]) * sigma[:, 0] / np.linalg.norm(y, axis=1)  # what the noise alone leaves
    for name in SOLVERS:
        plain, aware = get_solver(name)(op, y), get_solver(name)(op, y, noise=level)
        for r in (plain, aware):
            assert isinstance(r, SolverResult) and r.X.shape == X.shape
            assert r.residual.shape == r.iterations.shape == r.capped.shape == (len(X),)
        assert np.all(aware.residual > 0.5 * level), (name, aware.residual / level)
        assert np.mean(aware.residual) > np.mean(plain.residual), name
        err = np.linalg.norm(aware.X - X, axis=1) / np.linalg.norm(X, axis=1)
        assert np.median(err) < 0.1, (name, err)
    with pytest.raises(TypeError):
        get_solver("fista")(op, y, K=3)  # an option a solver does not use is an error, not ignored


@pytest.mark.parametrize("batched", [False, True])
def test_dgs_recovers_clustered_blocks_on_a_grid(batched):
    # Duan et al.'s setting: 40 random +-1/2 block patterns over a 16 x 16 block grid, each pixel's light on
    # 1-3 adjacent blocks (non-negative). K groups of one real each: 40 measurements >> 3 log(256 / 3)
    from envmatte.extract.operators import BlockOperator

    rng = np.random.default_rng(4)
    B, G, M = 60, 16, 40
    A = rng.integers(0, 2, (M, G * G)) - 0.5
    W = np.zeros((B, G, G))
    for b in range(B):
        r, c = rng.integers(0, G - 2, 2)
        s = rng.integers(1, 4)
        W[b, r, c:c + s] = rng.uniform(0.3, 1.0, s)  # a run of adjacent blocks
    W = W.reshape(B, -1)
    op = BlockOperator(np.broadcast_to(A, (B, M, G * G)).copy() if batched else A, (1, G, G))
    r = get_solver("dgs")(op, W @ A.T)
    assert r.X.dtype == float
    err = np.linalg.norm(r.X - W, axis=1) / np.linalg.norm(W, axis=1)
    assert np.mean(err < 1e-6) >= 0.95, np.sort(err)[-5:]


def test_block_group_prior_counts_grid_neighbours():
    from envmatte.extract.solvers.dgs import group_scores

    e = np.zeros((1, 9))
    e[0, 4] = 1.0  # the centre of a 3 x 3 grid
    z = group_scores(e, weight=0.5, radius=1, grid=(1, 3, 3)).reshape(3, 3)
    np.testing.assert_allclose(z, [[0, 0.25, 0], [0.25, 1, 0.25], [0, 0.25, 0]])  # 4-neighbours, not diagonals
