"""The compiled NNLS from the Gram matrix (``extract/solvers/nnls.py``) and the sparse marginals' W1
(``extract/marginals.py``) against SciPy's ``nnls`` and the dense cumulative sums they replace."""

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from envmatte.extract import marginals
from envmatte.extract.coherent import fit, gram
from envmatte.extract.solvers import nnls


def _solve(A, y, allowed=None):
    Ac, G, _ = nnls.centred(A)
    yc = y - y.mean()
    v = np.zeros(A.shape[1])
    allowed = np.ones(A.shape[1], bool) if allowed is None else allowed
    r2 = nnls.nnls_gram(G, Ac.T @ yc, float(yc @ yc), allowed, v, A.shape[0] + 2, A.shape[0] // 3, 3 * A.shape[1] + 10)
    return v, r2


@pytest.mark.parametrize("seed", range(6))
def test_the_gram_solve_is_scipys_with_a_free_offset(seed):
    # noisy, fewer columns than rows (where there are more, as in the row-domain fits, random columns fit the
    # frames exactly in many ways: only the residual is then unique), so the solution is unique and both
    # solvers must find it; SciPy's nnls on [A, 1, -1] is the same problem with the offset as two signed columns
    g = np.random.default_rng(seed)
    M, J = 120, 80
    # (each column a line's cosine of its own frequency at the frames' times, as Eq. (5)'s)
    A = 0.5 + 0.5 * np.cos(2 * np.pi * g.uniform(0, 1, (M, 1)) * g.permutation(J) + g.uniform(0, 6, J))
    truth = np.zeros(J)
    truth[g.choice(J, 5, replace=False)] = g.uniform(0.1, 1, 5)
    y = 0.2 + A @ truth + 0.01 * g.standard_normal(M)
    ref, r_ref = scipy_nnls(np.hstack([A, np.ones((M, 1)), -np.ones((M, 1))]), y, maxiter=50 * J)
    v, r2 = _solve(A, y)
    assert np.abs(v - ref[:J]).sum() <= 1e-9 * ref[:J].sum()
    assert np.sqrt(r2) == pytest.approx(r_ref, rel=1e-8)
    assert (v >= 0).all() and 5 < (v > 0).sum() < J  # (noise fitted: wider than the truth's support)


def test_a_subset_of_columns_is_solved_on_its_own():
    g = np.random.default_rng(7)
    M, J = 40, 120
    A = g.uniform(0, 1, (M, J))
    y = A[:, [3, 50, 90]] @ [0.5, 0.2, 0.7] + 0.005 * g.standard_normal(M)
    allowed = np.zeros(J, bool)
    allowed[[3, 10, 50, 51, 90, 100]] = True
    v, _ = _solve(A, y, allowed)
    cols = np.flatnonzero(allowed)
    ref, _ = scipy_nnls(np.hstack([A[:, cols], np.ones((M, 1)), -np.ones((M, 1))]), y)
    assert (v[~allowed] == 0).all()
    np.testing.assert_allclose(v[cols], ref[:len(cols)], rtol=1e-9, atol=1e-12)


def test_noise_free_planted_marginal_comes_back_exactly():
    # a sparse non-negative solution is unique (Bruckstein, Elad & Zibulevsky 2008): noise-free, the fit is it
    g = np.random.default_rng(3)
    M, J = 50, 256
    A = 0.5 + 0.5 * np.cos(2 * np.pi * g.uniform(0, 1, (M, 1)) * g.permutation(J) + g.uniform(0, 6, J))
    truth = np.zeros(J)
    truth[[20, 21, 22, 140]] = [0.3, 0.4, 0.2, 0.1]
    v, rel = fit(A, 0.05 + A @ truth, prepared=gram(A))
    np.testing.assert_allclose(v, truth, atol=1e-7)
    assert rel < 1e-8


def _dense_w1(ia, wa, ib, wb, n):
    def cdf(i, w):
        d = np.zeros(n)
        np.add.at(d, np.maximum(i, 0), w)
        return np.cumsum(d)

    return np.abs(cdf(ia, wa) - cdf(ib, wb)).sum()


@pytest.mark.parametrize("seed", range(5))
def test_sparse_w1_is_the_dense_cumulative_sums(seed):
    g = np.random.default_rng(seed)
    n, L = 1024, 16
    ia, ib = g.integers(0, n, L), g.integers(0, n, L)
    wa, wb = g.uniform(0, 1, L), g.uniform(0, 1, L)
    wa[g.random(L) < 0.3] = 0.0  # unused slots
    wa, wb = wa / wa.sum(), wb / wb.sum()
    assert marginals.w1(ia, wa, ib, wb, n) == pytest.approx(_dense_w1(ia, wa, ib, wb, n), rel=1e-12)
    # one marginal empty: the other's weight, each line's as far as the monitor's end
    assert marginals.w1(ia, np.zeros(L), ib, wb, n) == pytest.approx(((n - ib) * wb).sum(), rel=1e-12)
