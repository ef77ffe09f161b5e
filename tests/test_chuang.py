"""Chuang et al.'s oriented Gaussians: recovered on their own model (up to three lobes), better than separable
on scenes, at the acquisition whose count is documented."""

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import plan
from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import composite_errors, source_errors
from envmatte.evaluate.oracle import oracle_matte
from envmatte.extract import boxes
from envmatte.extract.chuang import gaussian_boxes, sweep_angles
from envmatte.extract.chuang_fit import DIRECTIONS, fit_sweep, jacobian, pack, response, unpack
from envmatte.extract.methods import get_method
from envmatte.extract.pipeline import extract

from .conftest import composed_acquisition, planted_acquisition, tiny

DOC = Path(__file__).parents[1] / "docs" / "methods" / "chuang.md"


def _texels(params, n):
    """Gaussians ``(G, 6)`` as the ``(n, n)`` texel transport the test plants (each texel its cell's mass)."""
    bi, bw = gaussian_boxes(np.asarray(params, dtype=float), n, 1 << 14)
    W = np.zeros((n, n))
    for (r0, r1, c0, c1), w in zip(bi, bw, strict=True):
        if r0 >= 0:
            W[r0:r1, c0:c1] += w / ((r1 - r0) * (c1 - c0))
    return W


def _gaussian(rng, lo, hi, sd=(1.0, 4.0)):
    mu, std, th = rng.uniform(lo, hi, 2), rng.uniform(*sd, 2), rng.uniform(0, np.pi)
    V = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    S = V @ np.diag(std**2) @ V.T
    return [mu[0], mu[1], S[0, 0], S[0, 1], S[1, 1]]


def _planted(rng, n, P):
    """``P`` pixels of one or two random oriented Gaussians (std 1-4 texels), as texel transports."""
    rows, truth = [], []
    for i in range(P):
        G = 1 if i % 3 else 2
        truth.append(np.array([[1.0 / G, *_gaussian(rng, 12, n - 12)] for _ in range(G)]))
        rows.append(_texels(truth[-1], n).ravel())
    rho = rng.uniform(0.4, 0.9, P)
    return sp.csr_matrix(np.array(rows) * rho[:, None]), truth


def _sweeps(n, **kw):
    sweeps = [e for e in plan.make_sweep_plan(n, **kw).frames if e["family"] == "sweep"]
    return sweeps, np.array([DIRECTIONS[e["angle"]] for e in sweeps]), np.array([e["position"] for e in sweeps])


def test_the_stripe_response_is_the_texel_sum():
    # the closed form z(s) (a stripe convolved with a Gaussian's projection) against the discrete sum over texels
    n = 64
    params = np.array([[1.0, 30.2, 25.7, 6.0, 2.0, 3.0]])
    W = _texels(params, n)
    sweeps, u, s = _sweeps(n, angles=(0, 45, 90, 135))
    exact = np.array([(W * plan.image(e, n)).sum() for e in sweeps])
    # the texel sum is the midpoint rule of the integral over a Gaussian cut at +-3 std and renormalised:
    # measured, at most 0.0025 off (0.3% of the peak response, 0.84): the model's own error that chuang's
    # `floor` (0.003 of the peak) keeps BIC from fitting
    np.testing.assert_allclose(response(params, u, s, 4.0), exact, atol=0.004)


def test_its_own_model_is_recovered(tmp_path, rng):
    # 30 pixels, 10 of them two Gaussians: measured (the rng fixture's seed), composites within 0.0030 of the
    # truth's (mean 0.0003), every centroid within 0.09 texel, all 10 pairs found as two and nothing as three
    # (before issue 30's per-sweep fits and matching: 0.003 / 0.11 texel, two near pairs fitted as one)
    n, P = 64, 30
    T, truth = _planted(rng, n, P)
    path = composed_acquisition(tmp_path / "a", plan.make_sweep_plan(n).frames, n, T, np.full(P, 0.02))
    m = extract(path, method="chuang", mask="all", progress=False)
    B = rng.uniform(size=(n, n))
    err = np.abs(m.composite(B).reshape(-1) - (0.02 + T @ B.ravel()))
    assert err.max() < 0.01 and err.mean() < 0.001, (err.max(), err.mean())
    centre = np.array([(t[:, :1] * t[:, 1:3]).sum(0) for t in truth])
    assert np.abs(m.centroids(0) - centre).max() < 0.25
    # every pair as two, no single split, nothing as three
    assert m.meta["gaussians"] == pytest.approx({"1": 20 / 30, "2": 10 / 30, "3": 0.0}), m.meta["gaussians"]


def _lobes(W, centres):
    """Each planted lobe's share of a transport ``W`` (``(n, n)``): the texels nearer its centre than any
    other's, their weight, mean and std along the rows and the columns."""
    r, c = np.indices(W.shape)
    near = np.argmin([np.hypot(r - y, c - x) for y, x in centres], axis=0)
    out = []
    for g in range(len(centres)):
        w = np.where(near == g, W, 0.0)
        a = w.sum()
        with np.errstate(invalid="ignore"):  # NaN where a lobe has no weight at all
            mr, mc = (w * r).sum() / a, (w * c).sum() / a
            out.append([a, mr, mc, np.sqrt((w * (r - mr) ** 2).sum() / a), np.sqrt((w * (c - mc) ** 2).sum() / a)])
    return np.array(out)


def _three_lobe_pixels(rng, n, P):
    """``P`` pixels of three separate oriented Gaussians (weights 0.5, 0.3, 0.2; std 1-2.5 texels; centres at
    least 14 texels apart, so every sweep of std-4 stripes but at most one resolves each pair)."""
    truth = []
    while len(truth) < P:
        g = np.array([[a, *_gaussian(rng, 10, n - 10, (1.0, 2.5))] for a in (0.5, 0.3, 0.2)])
        d = np.hypot(*(g[:, None, 1:3] - g[None, :, 1:3]).transpose(2, 0, 1)) + 99 * np.eye(3)
        if d.min() > 14:
            truth.append(g)
    return truth


def test_three_lobes_are_recovered_and_a_two_gaussian_cap_is_not_enough(tmp_path, rng):
    # six pixels of three lobes each, composed exactly through the paper's acquisition (three sweeps) and
    # extracted. Measured (the rng fixture's seed): every lobe's weight within 0.0005 of the planted one, its
    # centre within 0.015 texel, its stds within 3.2% (a lobe's share: the texels nearest its centre); capped
    # at two Gaussians no pixel passes the same check (centres 1.7-7.4 texels off, or a lobe with no weight at
    # all: lost, or two merged into one broad Gaussian) and the composites' largest error is 0.081 against 0.0009
    n, P = 64, 6
    truth = _three_lobe_pixels(rng, n, P)
    Ws = [_texels(t, n) for t in truth]
    T = sp.csr_matrix(np.array([W.ravel() for W in Ws]))
    path = composed_acquisition(tmp_path / "a", plan.make_sweep_plan(n).frames, n, T, np.full(P, 0.02))
    B = rng.uniform(size=(n, n))
    errs, worst = {}, {}
    for M in (3, 2):
        m = extract(path, method="chuang", mask="all", progress=False, max_gaussians=M, max_boxes=2048)
        px, tex, bw = boxes.texels(m.box_index[:, 0], m.box_weight[:, 0], n)
        errs[M] = np.abs(m.composite(B).reshape(-1) - (0.02 + T @ B.ravel())).max()
        rows = []
        for p in range(P):
            fit = np.bincount(tex[px == p], bw[px == p], n * n).reshape(n, n)
            want, got = _lobes(Ws[p], truth[p][:, 1:3]), _lobes(fit, truth[p][:, 1:3])
            # a lobe with no weight at all has no mean: a failure
            rows.append(np.nan_to_num([np.abs(got[:, 0] - want[:, 0]).max(), np.abs(got[:, 1:3] - want[:, 1:3]).max(),
                                       np.abs(got[:, 3:] / want[:, 3:] - 1).max()], nan=np.inf))
        worst[M] = np.array(rows)
        if M == 3:
            assert m.meta["gaussians"] == {"1": 0.0, "2": 0.0, "3": 1.0}
    passes = {M: (w[:, 0] < 0.01) & (w[:, 1] < 0.1) & (w[:, 2] < 0.1) for M, w in worst.items()}
    assert passes[3].all(), worst[3]
    assert not passes[2].any(), worst[2]  # the same check fails on every pixel with two Gaussians at most
    assert errs[2] > 5 * errs[3], errs


def test_each_sweep_gets_as_many_lobes_as_bic_sees():
    # the paper's first step: one sweep's response as 1-D Gaussians. Two lobes 15 texels apart come back as
    # two at their places; one lobe is not split (BIC with the model-error floor)
    s = np.arange(0.0, 80.0, 2.0)
    two = 0.6 * np.exp(-((s - 30) ** 2) / (2 * 20.0)) + 0.3 * np.exp(-((s - 45) ** 2) / (2 * 25.0))
    lobes = fit_sweep(two, s, 4.0, 3, 0.003)
    assert len(lobes) == 2
    np.testing.assert_allclose(np.sort(lobes[:, 1]), [30, 45], atol=0.05)
    assert len(fit_sweep(0.6 * np.exp(-((s - 30) ** 2) / (2 * 20.0)), s, 4.0, 3, 0.003)) == 1


def test_it_needs_swept_stripes(tmp_path):
    path, _ = planted_acquisition(tmp_path / "a", n=32, k=2, sigma=0.5)
    with pytest.raises(AcquisitionError, match="method 'chuang' needs swept Gaussian stripes"):
        extract(path, method="chuang", mask="all", progress=False)


def test_the_image_count_at_1024_is_the_documented_one():
    # three sweeps at a 2-texel step: (1023 + 24) / 2 + 1 = 524 positions along the rows and the columns,
    # (1023 sqrt 2 + 24) / 2 + 1 = 736 along the diagonal; with black, solid and the 20 calibration stripes
    method = get_method("chuang")
    p = method.make_plan(1024)
    assert (p.m, len(p.frames)) == (524 + 524 + 736, 1784 + 22)
    row = next(line for line in DOC.read_text().splitlines() if line.startswith("| `chuang` |"))
    assert re.search(rf"\b{len(p.frames)} \({p.m} stripes", row), row
    # the acquisition until issue 30, still a parameter setting: four sweeps at a 1.5-texel step
    assert method.make_plan(1024, angles="0,45,90,135", step=1.5).m == 3360
    for bad in ("0,90", "0,0,90", "0,90,30", "x"):
        with pytest.raises(ValueError, match="at least 3 distinct sweep directions"):
            sweep_angles(bad)


@pytest.mark.slow
@pytest.mark.parametrize("name,ratio", [("sphere", 0.8), ("goblet-on-pan", 1.25)])
def test_scenes(tmp_path, name, ratio):
    # 48 px, n = 64, 16 / 32 spp, the defaults (three sweeps, m <= 3). Against the separable oracle, scene seeds
    # 0-1 gave 0.53 / 0.61 (sphere: not bound by the row-times-column model) and 1.04 / 1.15 (goblet-on-pan),
    # median sources 0.05-0.06 px; before issue 30 (four sweeps, m <= 2) 0.62 / 0.63 and 1.07 / 1.08
    from envmatte.simulate.pipeline import simulate

    scene = tiny(name, res=48, n=64, spp=16, truth_spp=32)
    a = open_acquisition(simulate(scene, tmp_path / name, progress=False, plan=get_method("chuang").make_plan(64)))
    mask = a.truth["mask"][:]
    m = extract(a, method="chuang", progress=False)
    mse = float(np.mean(composite_errors(m, a, mask)))
    oracle = float(np.mean(composite_errors(oracle_matte(a), a, mask)))
    assert mse < ratio * oracle, (mse, oracle)
    assert source_errors(m, a)["source_error_median_px"] < 0.5


def test_the_jacobian_is_the_derivative():
    # the fit's analytic Jacobian against central differences, one, two and three Gaussians
    _, u, s = _sweeps(32)
    for params in ([[1.0, 14.0, 12.5, 6.0, 2.0, 3.0]], [[0.7, 10.0, 9.0, 4.0, -1.0, 2.5], [0.3, 20.0, 22.0, 2.0, 0.5, 5.0]],
                   [[0.5, 10.0, 9.0, 4.0, -1.0, 2.5], [0.3, 20.0, 22.0, 2.0, 0.5, 5.0], [0.2, 8.0, 24.0, 3.0, 0, 1.0]]):
        x = pack(np.array(params))
        G, h = len(params), 1e-6
        np.testing.assert_allclose(unpack(x, G), params, atol=1e-9)
        num = np.stack([(response(unpack(x + h * e, G), u, s, 4.0) - response(unpack(x - h * e, G), u, s, 4.0))
                        / (2 * h) for e in np.eye(len(x))], axis=1)
        np.testing.assert_allclose(jacobian(x, G, u, s, 4.0), num, atol=1e-7)


def test_the_compiled_fits_model_what_the_reference_does(rng):
    # extract/chuang_lm.py's residuals and Jacobians against chuang_fit's numpy response and jacobian (the mixture)
    # and the lobes' sum and its derivatives by central differences; then fits from scattered starts
    # finds the planted Gaussians (noise-free: to 1e-4 texels), and the lobes' bounds hold
    from envmatte.extract.chuang_fit import MIN_STD
    from envmatte.extract.chuang_lm import _lobes, _mixture, levenberg_marquardt

    _, u, s = _sweeps(32)
    z = rng.random(len(s))
    truth = np.array([[0.6, 12.0, 14.0, 5.0, 1.0, 3.0], [0.4, 20.0, 9.0, 2.0, -0.5, 4.0]])
    for G in (1, 2):
        x = pack(truth[:G] / [truth[:G, 0].sum(), 1, 1, 1, 1, 1])
        r, J = np.empty(len(s)), np.empty((len(s), len(x)))
        _mixture(x, G, u, s, 4.0, z, MIN_STD, r, J, True)
        np.testing.assert_allclose(r, response(unpack(x, G), u, s, 4.0) - z, atol=1e-12)
        np.testing.assert_allclose(J, jacobian(x, G, u, s, 4.0), atol=1e-12)
        # from 20 starts scattered by 2 texels (centres, log-weight) and 0.5 (log-stds, the factor's off-diagonal)
        # around the truth, the fit finds it from every one (Marquardt's diagonal scaling, tried first, stalled
        # on the clipped log-stds from many of them)
        want = response(unpack(x, G), u, s, 4.0)
        scatter = np.tile([2.0, 2.0, 0.5, 0.5, 0.5], G)
        found = 0
        for _ in range(20):
            x0 = x + rng.normal(0, 1, len(x)) * np.concatenate([scatter, [2.0] * (G - 1)])
            got, fit, _ = levenberg_marquardt(0, x0, np.full(len(x), -np.inf), np.full(len(x), np.inf), G, u, s,
                                              4.0, want, MIN_STD, 100 * len(x), 1e-12, 1e-12)
            found += bool(np.allclose(unpack(got, G)[:, 1:3], truth[:G, 1:3], atol=1e-4))
        assert found == 20, (G, found)
    lobes = np.array([0.5, 10.0, 20.0, 0.3, 22.0, 30.0])
    r, J = np.empty(len(s)), np.empty((len(s), 6))
    _lobes(lobes, s, z, r, J, True)
    h = 1e-6
    num = np.stack([(_res(lobes + h * e, s, z) - _res(lobes - h * e, s, z)) / (2 * h) for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(J, num, atol=1e-7)
    lo = np.tile([0.0, -np.inf, 16.09], 2)
    got, _, _ = levenberg_marquardt(1, lobes + 1.0, lo, np.full(6, np.inf), 0, np.zeros((0, 2)), s, 4.0, -z, MIN_STD,
                                    60, 1e-4, 1e-4)
    assert np.all(got >= lo)  # a response of negative light: the amplitudes stay at their bound, 0
    # a start of NaN ends (its damped systems never factor: each try counts against the budget)
    _, _, used = levenberg_marquardt(1, np.full(3, np.nan), lo[:3], np.full(3, np.inf), 0, np.zeros((0, 2)), s, 4.0,
                                     z, MIN_STD, 30, 1e-4, 1e-4)
    assert used == 30


def _res(x, s, z):
    A, m, t = x.reshape(-1, 3).T
    return (A * np.exp(-((s[:, None] - m) ** 2) / (2 * t))).sum(axis=1) - z


def test_a_needle_gaussian_is_drawn_not_a_singular_matrix():
    # a long off-diagonal Cholesky factor makes Sigma a needle whose narrow variance rounds to zero: here exactly
    # singular (a line r - 500 = c - 300, std 14 along it). np.linalg.inv raised LinAlgError (the whole
    # extraction stopped), and near it gave NaN weights (sweeps/methods.toml's run of 2026-12-21 warned of
    # them); drawn at the fit's MIN_STD across, it is the line's texels
    idx, wts = gaussian_boxes(np.array([[1.0, 500.0, 300.0, 100.0, 100.0, 100.0]]), 1024, 64)
    kept = idx[wts > 0]
    assert np.all(np.isfinite(wts)) and wts.sum() == pytest.approx(1.0) and len(kept) == 64
    dr, dc = (kept[:, 0] + kept[:, 1] - 1) / 2 - 500, (kept[:, 2] + kept[:, 3] - 1) / 2 - 300
    assert np.all(np.abs(dr - dc) <= 1) and np.ptp(dr) >= 20


def test_a_runaway_gaussian_gets_coarse_cells_not_all_the_memory():
    # a fit that diverged to a std of 1e6 texels along rows and 0.5 along columns: texel cells would be ~10^13
    # (a 256 x 256 sphere's extraction was killed at 19.7 GB for such a pixel); capped at MAX_CELLS they are
    # 64 texels tall (the first power of two with (6e6 / f + 2)(3 / f + 2) <= 2^18)
    idx, wts = gaussian_boxes(np.array([[1.0, 500.0, 300.0, 1e12, 0.0, 0.25]]), 1024, 16)
    kept = idx[wts > 0]
    assert wts.sum() == pytest.approx(1.0) and np.all(kept >= 0)
    assert np.all((kept[:, 1] - kept[:, 0]) == 64)
    # an ordinary Gaussian keeps its texel cells (the cap does not touch it)
    idx, wts = gaussian_boxes(np.array([[1.0, 500.0, 300.0, 4.0, 0.0, 4.0]]), 1024, 64)
    assert np.all((idx[wts > 0, 1] - idx[wts > 0, 0]) == 2)
