"""Every linear operator in the house passes the dot test (pylops' ``dottest``: ``<A x, y> = <x, A^H y>``).

Tiny even and odd sizes, float32 and float64 (where DFT and CS code breaks).
"""

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import compose, plan
from envmatte.acquisition.backdrops import period
from envmatte.extract.operators import FrequencyOperator, band, dottest


def _op(n, M, k=2, o=11, seed=0):
    rng = np.random.default_rng(seed)
    N = period(n, k, o)
    return FrequencyOperator(np.sort(rng.choice(N, M, replace=False)), band(n, k, 10), N)


def test_the_dot_test_catches_a_wrong_adjoint():
    op = _op(32, 20)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, op.shape[1])) + 1j * rng.standard_normal((2, op.shape[1]))
    y = rng.standard_normal((2, op.shape[0]))
    assert not dottest(op.forward, lambda v: v @ op.E, x, y)  # missing conjugate
    assert not dottest(op.forward, lambda v: 2 * op.adjoint(v), x, y)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("M", [40, 41])
@pytest.mark.parametrize("n", [64, 62])
def test_frequency_operator_both_layouts(n, M, dtype):
    # Eq. (3): complex X -> real frames, and the same operator on [Re X, Im X] interleaved
    op = _op(n, M)
    rng = np.random.default_rng(2)
    K = op.shape[1]
    x = (rng.standard_normal((3, K)) + 1j * rng.standard_normal((3, K))).astype(np.complex64 if dtype == np.float32
                                                                             else np.complex128)
    y = rng.standard_normal((3, M)).astype(dtype)
    rtol = 1e-5 if dtype == np.float32 else 1e-10
    assert dottest(op.forward, op.adjoint, x, y, rtol)
    xr = rng.standard_normal((3, 2 * K)).astype(dtype)
    assert dottest(lambda v: v @ op.real.T, op.real_adjoint, xr, y, rtol)
    # the two layouts are one operator
    X = x.astype(np.complex128)
    np.testing.assert_allclose(np.stack([X.real, X.imag], -1).reshape(3, -1) @ op.real.T, op.forward(X), atol=1e-10)


@pytest.mark.parametrize("o", [11, 12])
@pytest.mark.parametrize("M", [7, 40])
def test_frequency_operator_by_fft_equals_the_dense_products(M, o):
    # the zero-filled frames' FFT (odd and even periods) against E and its real layout; the dot test too
    rng = np.random.default_rng(3)
    N = period(64, 2, o)
    omega, freqs = np.sort(rng.choice(N, M, replace=False)), band(64, 2, 10)
    dense, fft = FrequencyOperator(omega, freqs, N, fft=False), FrequencyOperator(omega, freqs, N, fft=True)
    assert fft.use_fft and not dense.use_fft
    x = rng.standard_normal((3, len(freqs))) + 1j * rng.standard_normal((3, len(freqs)))
    y = rng.standard_normal((3, M))
    np.testing.assert_allclose(fft.forward(x), dense.forward(x), atol=1e-10)
    np.testing.assert_allclose(fft.adjoint(y), dense.adjoint(y), atol=1e-10)
    np.testing.assert_allclose(fft.real_adjoint(y), dense.real_adjoint(y), atol=1e-10)
    assert dottest(fft.forward, fft.adjoint, x, y)
    # the default picks by the measured cost model: dense at few frames, FFT at every frame of a long period
    N = period(2048, 2, 11)
    assert not FrequencyOperator(np.arange(200), band(2048, 2, 10), N).use_fft
    assert FrequencyOperator(np.arange(N), band(2048, 2, 10), N).use_fft


@pytest.mark.parametrize("n", [4, 5, 8])
def test_marginal_operators(n):
    # a transport row -> [rho, row marginal, column marginal]
    R = compose.marginal_operators(n)
    rng = np.random.default_rng(n)
    t, m = rng.standard_normal((2, n * n)), rng.standard_normal((2, 1 + 2 * n))
    assert dottest(lambda v: v @ R, lambda v: (R @ v.T).T, t, m)
    T = rng.uniform(size=(1, n * n))
    out = (T @ R)[0]
    img = T.reshape(n, n)
    np.testing.assert_allclose(out, np.concatenate([[img.sum()], img.sum(axis=1), img.sum(axis=0)]))


@pytest.mark.parametrize("n,k", [(8, 2), (10, 1), (16, 4)])
def test_frame_operator_against_full_backdrop_images(n, k):
    # compose: a transport row -> the frames it records (Eq. (1) without F). Its adjoint is built from each
    # frame's full n x n backdrop image (plan.image), so the dot test also checks that the separable shortcut
    # (marginals times a pattern table), the block shortcut (block sums times block patterns), the diagonal
    # shortcut (sums along diagonals times Chuang et al.'s swept stripes at 45 and 135 degrees) and the 2-D
    # path (checkerboards) equal the plain sum over texels.
    blocks = [{"family": "blocks", "blocks": G, "seed": 3, "t": t} for G in (2, n // 2) for t in range(3)]
    sweeps = [{"family": "sweep", "angle": a, "position": s, "width": 1.5} for a in (0, 45, 90, 135) for s in (0.5, 3)]
    haar = [{"family": "haar", "level": lv, "row": lv // 2, "col": lv % 2, "kind": kd} for lv in (0, 1, 2)
            for kd in ("h", "v", "d") if n % 2 ** (lv + 1) == 0]
    entries = (plan.make_plan(n, k, 0.5, seed=1).frames + blocks + sweeps + haar
               + [{"family": "checkerboard", "size": 2}])
    b = compose.group(entries, n)
    images = np.stack([plan.image(e, n).ravel() for e in entries], axis=1)  # (n^2, frames)
    rng = np.random.default_rng(3)
    t = sp.csr_matrix(rng.uniform(size=(4, n * n)))
    f = rng.standard_normal((4, len(entries)))
    forward = lambda v: compose.compose(sp.csr_matrix(v), np.zeros(len(v)), b).astype(float)  # noqa: E731
    assert dottest(forward, lambda v: v @ images.T, t.toarray(), f, rtol=1e-6)
    np.testing.assert_allclose(forward(t.toarray()), t.toarray() @ images, rtol=1e-5)


@pytest.mark.parametrize("batched", [False, True])
@pytest.mark.parametrize("M,K", [(40, 64), (41, 63)])
def test_block_operator(M, K, batched):
    # Duan et al.'s spatial measurement: random +-1/2 block patterns, real weights; shared or one per pixel
    from envmatte.extract.operators import BlockOperator

    rng = np.random.default_rng(M + K)
    A = rng.integers(0, 2, (3, M, K) if batched else (M, K)) - 0.5
    op = BlockOperator(A, (1, 1, K))
    x, y = rng.standard_normal((3, K)), rng.standard_normal((3, M))
    assert dottest(op.forward, op.adjoint, x, y)
    # the Gram route the solvers take is A^T (y - A x)
    np.testing.assert_allclose(op.residual_correlation(op.real_adjoint(y), x), op.adjoint(y - op.forward(x)),
                               atol=1e-10)
    sub = op.take(np.array([2, 0]))
    np.testing.assert_allclose(sub.forward(x[[2, 0]]), op.forward(x)[[2, 0]])


@pytest.mark.parametrize("spread", [4, 400])
def test_block_operator_of_each_pixels_columns_is_its_own_matrix(spread, monkeypatch):
    # Duan et al.'s fine level: each pixel its own columns of one matrix (-1: none), never formed; both routes
    # to its Gram matrix (the union's, where the pixels' columns overlap: spread 4; a product per pixel: 400)
    # give exactly what the pixels' own matrices give (entries +-1/2: every sum exact), and so do the products
    from envmatte.extract.operators import BlockOperator

    rng = np.random.default_rng(spread)
    M, L, B, K = 30, 500, 6, 16
    A = rng.integers(0, 2, (M, L)) - 0.5
    start = np.full(B, 100) if spread == 4 else rng.integers(0, L - spread - K, B)
    cols = np.stack([rng.permutation(np.arange(s, s + spread + K))[:K] for s in start])
    cols[1, [3, 7]] = -1
    own = np.stack([A[:, c] * (c >= 0) for c in cols])  # (B, M, K)
    op, ref = BlockOperator(A, (1, 4, 4), cols=cols), BlockOperator(own, (1, 4, 4))
    assert op.shape == (M, K) and op.batched
    assert (op._union[0].shape[1] ** 2 <= B * K * K) == (spread == 4)  # the route this case is for
    assert np.array_equal(op.gram, ref.gram)
    x, y = rng.standard_normal((B, K)), rng.standard_normal((B, M))
    x[1, [3, 7]] = 0.0
    np.testing.assert_allclose(op.forward(x), ref.forward(x), atol=1e-12)
    np.testing.assert_allclose(op.adjoint(y), ref.adjoint(y), atol=1e-12)
    sub, sub_ref = op.take(np.array([4, 1])), ref.take(np.array([4, 1]))
    np.testing.assert_allclose(sub.adjoint(y[[4, 1]]), sub_ref.adjoint(y[[4, 1]]), atol=1e-12)
    np.testing.assert_allclose(sub.forward(x[[4, 1]]), sub_ref.forward(x[[4, 1]]), atol=1e-12)
    assert np.array_equal(sub.gram_rows(2)[1], [4, 1])
    # the products through each pixel's own matrix (a union too wide: UNION_COLUMNS) give the same
    from envmatte.extract import operators

    monkeypatch.setattr(operators, "UNION_COLUMNS", 0)
    assert not op._through_union()
    np.testing.assert_allclose(op.forward(x), ref.forward(x), atol=1e-12)
    np.testing.assert_allclose(sub.adjoint(y[[4, 1]]), sub_ref.adjoint(y[[4, 1]]), atol=1e-12)
    with pytest.raises(ValueError, match="3 pixels given to an operator of 6"):
        op.adjoint(y[:3])
