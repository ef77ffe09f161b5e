"""Zongker et al.'s rectangles and Gray-code correspondences: exact on their own models, sane on scenes."""

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import backdrops, plan
from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import composite_errors, source_errors
from envmatte.evaluate.oracle import oracle_matte
from envmatte.extract.methods import get_method
from envmatte.extract.pipeline import extract
from envmatte.extract.stripes import cell_start, gray_decode

from .conftest import composed_acquisition, planted_acquisition, tiny


def _rectangles(rng, n, P, cells, longest):
    """``P`` random rectangles whose edges lie on the stripes' cell boundaries, and their transport."""
    edges = cell_start(np.arange(cells + 1), n, cells)
    T, rects = np.zeros((P, n, n)), []
    for i in range(P):
        a, c = rng.integers(0, cells - 1, 2)
        b, d = a + rng.integers(1, longest + 1), c + rng.integers(1, longest + 1)
        b, d = min(b, cells), min(d, cells)
        r = (edges[a], edges[b], edges[c], edges[d])
        rects.append(r)
        T[i, r[0]:r[1], r[2]:r[3]] = 1.0 / ((r[1] - r[0]) * (r[3] - r[2]))
    rho = rng.uniform(0.4, 0.9, P)
    return sp.csr_matrix(T.reshape(P, -1) * rho[:, None]), rects


@pytest.mark.parametrize("n", [64, 48])  # 48: cells of 1.5 texels (stripe levels floor(log2 n) = 5)
def test_zongker_finds_planted_rectangles(tmp_path, rng, n):
    # its own model exactly: one evenly lit rectangle per pixel, edges on the finest stripe cells, no noise.
    # The coarse-to-fine search with window 3 found all of 900 (three seeds x 300) at n = 48, 64 and 96; with
    # window 2, all at n = 64 but 90-96% where n is no power of two (cells of uneven size)
    cells = 2 ** backdrops.stripe_levels(n)
    T, rects = _rectangles(rng, n, 60, cells, longest=cells // 3)
    path = composed_acquisition(tmp_path / "a", plan.make_stripe_plan(n).frames, n, T, np.full(60, 0.02))
    m = extract(path, method="zongker", mask="all", progress=False)
    assert [tuple(map(int, b)) for b in m.box_index[:, 0, 0]] == [tuple(map(int, r)) for r in rects]
    assert m.meta["m"] == 2 * backdrops.stripe_levels(n) and m.residual.max() < 1e-6
    B = rng.uniform(size=(n, n))
    np.testing.assert_allclose(m.composite(B).reshape(-1), 0.02 + T @ B.ravel(), rtol=1e-5)


def test_graycode_finds_planted_texels(tmp_path, rng):
    # its own model: each pixel sees one texel; every bit's pattern and inverse differ by rho > 0.4
    n, P = 64, 60
    tex = rng.integers(0, n * n, P)
    rho = rng.uniform(0.4, 0.9, P)
    T = sp.csr_matrix((rho, (np.arange(P), tex)), shape=(P, n * n))
    path = composed_acquisition(tmp_path / "a", plan.make_stripe_plan(n, inverse=True).frames, n, T, np.full(P, 0.02))
    m = extract(path, method="graycode", mask="all", progress=False)
    got = m.box_index[:, 0, 0]
    np.testing.assert_array_equal(got[:, 0] * n + got[:, 2], tex)
    assert np.all(got[:, 1] - got[:, 0] == 1) and m.meta["m"] == 4 * 6
    assert m.residual.max() < 0.61  # 1 - smallest contrast: rho > 0.4 leaves at most 0.6


def test_gray_decoding_matches_the_stripes():
    # the stripe backdrops' bits at every position decode back to that position
    n, L = 32, 5
    bits = np.stack([backdrops.stripe_profile(n, lv, L) for lv in range(1, L + 1)], axis=1)
    np.testing.assert_array_equal(gray_decode(bits > 0.5), np.arange(n))


def test_needs(tmp_path):
    path, _ = planted_acquisition(tmp_path / "a", n=32, k=2, sigma=0.5)
    # any acquisition holds the calibration stripes: Zongker et al.'s method runs on the CS method's capture
    assert extract(path, method="zongker", mask="all", progress=False).box_index.shape[2] == 1
    with pytest.raises(AcquisitionError, match="inverted stripe level"):
        extract(path, method="graycode", mask="all", progress=False)


@pytest.mark.parametrize("name,method,ratio", [("sphere", "zongker", 1.4), ("goblet-on-pan", "zongker", 1.8),
                                               ("sphere", "graycode", 2.3), ("goblet-on-pan", "graycode", 4.5)])
def test_scenes(tmp_path, name, method, ratio):
    # 48 px, n = 64, 16 / 32 spp. Against the separable oracle, seeds 0-1 gave zongker 1.16 / 1.15 (sphere),
    # 1.47 / 1.53 (goblet-on-pan); graycode 1.70 / 1.87 and 3.62 / 3.85: one texel per pixel cannot hold the
    # pan's broad glossy lobe. Sources: median 0.2 px (zongker) and 0.4 px (graycode) on the sphere
    from envmatte.simulate.pipeline import simulate

    scene = tiny(name, res=48, n=64, spp=16, truth_spp=32)
    a = open_acquisition(simulate(scene, tmp_path / name, progress=False, plan=get_method(method).make_plan(64)))
    mask = a.truth["mask"][:]
    m = extract(a, method=method, progress=False)
    mse = float(np.mean(composite_errors(m, a, mask)))
    oracle = float(np.mean(composite_errors(oracle_matte(a), a, mask)))
    assert mse < ratio * oracle, (mse, oracle)
    if name == "sphere":
        assert source_errors(m, a)["source_error_median_px"] < 1.0
