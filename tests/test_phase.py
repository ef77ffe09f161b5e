"""Phase inference (Eqs. (6)-(8)) and the weights of Section 4.3.2 / Eq. (4)."""

import numpy as np
import pytest

from envmatte.acquisition.phases import draw_phase_settings, phase_matrix
from envmatte.extract import phase, weights


@pytest.mark.parametrize("k", [2, 4, 8])
def test_phase_inference_is_exact_on_planted_data(k):
    rng = np.random.default_rng(k)
    settings = draw_phase_settings(k, rng)
    Q = phase_matrix(settings)
    B, K = 50, 7
    alpha = np.zeros((B, K, k))
    # each contributing frequency comes from one or two regions (adjacent rows often share one)
    for b in range(B):
        for f in rng.choice(K, 3, replace=False):
            alpha[b, f, rng.choice(k, rng.integers(1, 3), replace=False)] = rng.uniform(0.2, 1.0)
    phi = np.deg2rad(settings)  # (S, k)
    Xq = np.einsum("bfp,sp->bfs", alpha, np.exp(1j * phi))  # Eq. (6) for every setting
    est = phase.region_weights(Xq, Q)
    np.testing.assert_allclose(est, alpha, atol=1e-6)


def test_k1_uses_magnitudes():
    Xq = np.array([[[0.5 + 0j], [0.0], [-0.3j]]])
    np.testing.assert_allclose(phase.region_weights(Xq, None)[0, :, 0], [0.5, 0.0, 0.3])


def test_noisy_inference_stays_non_negative():
    rng = np.random.default_rng(0)
    Q = phase_matrix(draw_phase_settings(4, rng))
    eps = rng.standard_normal((100, 4))
    a = phase.nonneg_lasso(Q, eps)
    assert np.all(a >= 0) and np.all(np.isfinite(a))


def test_rows_from_regions_index_eq7():
    # r = f_index + (n/k) p: region 1's first frequency is row n/k
    alpha = np.zeros((1, 4, 2))
    alpha[0, 0, 1] = 1.0
    alpha[0, 3, 0] = 2.0
    rows = phase.rows_from_regions(alpha)[0]
    assert rows[4] == 1.0 and rows[3] == 2.0 and rows.sum() == 3.0


def test_threshold_and_normalisation():
    w = np.array([[0.0, 4.0, 1.0, 2.5, 0.0], [0.0] * 5])
    out = weights.normalise_threshold(w, 0.5)  # keep > 2: rows 1 and 3
    np.testing.assert_allclose(out[0], [0, 4 / 6.5, 0, 2.5 / 6.5, 0])
    assert not out[1].any() and np.all(np.isfinite(out))  # nothing found: zero, not NaN
    np.testing.assert_allclose(weights.normalise_threshold(w, 0.0)[0], w[0] / 7.5)
    with pytest.raises(ValueError, match="threshold"):
        weights.normalise_threshold(w, 1.5)


def test_top_lines_pad_and_renormalise():
    w = np.array([[0.1, 0.0, 0.5, 0.4]])
    idx, val = weights.top(w, 2)
    assert idx.tolist() == [[2, 3]]
    np.testing.assert_allclose(val, [[5 / 9, 4 / 9]], rtol=1e-6)
    idx, val = weights.top(np.array([[0.0, 1.0, 0.0]]), 3)
    assert idx.tolist() == [[1, -1, -1]]
