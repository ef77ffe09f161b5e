"""qian-coherent (``extract/coherent.py``): planted transports the paper's recovery misses.

The planted acquisitions are composed exactly by Eq. (1) (``acquisition.compose``) from separable transports:
each 3 x 3 neighbourhood shares a row marginal of three separate runs of rows over the monitor (a bowl's
internal reflections), each pixel shifted by a row or so, as the goblet's pixels are (issue 11).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import compose, plan
from envmatte.acquisition import store as acquisition
from envmatte.acquisition.store import open_acquisition
from envmatte.evaluate.transport_metrics import matte_marginals, wasserstein_1d
from envmatte.extract.coherent import first_batch, fit, line_patterns
from envmatte.extract.families import families
from envmatte.extract.pipeline import extract

N = 128


def spread_acquisition(path, rng, h=9, w=9, sigma=0.3, offset=0.0):
    """Frames of spread, neighbourhood-shared row marginals; ``offset`` is added to the black frame only
    (a wrong ``F``: what the fitted offset must absorb). Returns ``(path, W_row (P, n), W_col (P, n))``."""
    p = plan.make_plan(N, 2, sigma, seed=1)
    P = h * w
    Wr, Wc = np.zeros((P, N)), np.zeros((P, N))
    for by in range(0, h, 3):
        for bx in range(0, w, 3):
            starts = np.sort(rng.choice(np.arange(4, N - 8, 12), 3, replace=False))
            lengths, amps = rng.integers(2, 4, 3), rng.uniform(0.3, 1.0, 3)
            col = rng.integers(8, N - 8)
            for dy in range(3):
                for dx in range(3):
                    i = (by + dy) * w + bx + dx
                    for s0, ln, a in zip(starts + dy, lengths, amps, strict=True):
                        Wr[i, s0:s0 + ln] = a / ln
                    Wc[i, col + dx:col + dx + 2] = 0.5
    Wr /= Wr.sum(1, keepdims=True)
    rho = rng.uniform(0.4, 0.9, P)
    T = sp.csr_matrix(np.einsum("p,pr,pc->prc", rho, Wr, Wc).reshape(P, N * N))
    frames = compose.compose(T, np.full(P, 0.02), compose.group(p.frames, N))
    frames[:, [i for i, e in enumerate(p.frames) if e["family"] == "black"]] += offset
    ref_entries = [e for e in p.frames if e["family"] in acquisition.REFERENCE_FAMILIES]
    ref = compose.compose(sp.identity(N * N, format="csr")[:P], np.zeros(P), compose.group(ref_entries, N))
    acquisition.write_acquisition(path, frames.reshape(h, w, 1, -1), p.frames, N,
                                  reference=ref.reshape(h, w, 1, -1), reference_entries=ref_entries)
    return path, Wr, Wc


def _row_w1(m, Wr):
    rows, _ = matte_marginals(m, 0, np.arange(len(m.pixels)))
    rows = rows / np.maximum(rows.sum(1, keepdims=True), 1e-300)
    return wasserstein_1d(rows, Wr[m.pixels])


def test_recovers_the_spread_rows_qian_misses(tmp_path, rng):
    path, Wr, _ = spread_acquisition(tmp_path / "a", rng)
    coherent = extract(path, method="qian-coherent", mask="all", progress=False)
    paper = extract(path, method="qian", mask="all", progress=False)
    w_coh, w_paper = _row_w1(coherent, Wr), _row_w1(paper, Wr)
    # measured: every pixel exact (W1 < 1e-3 texel) for qian-coherent; the paper's threshold and DGS leave
    # 59% of the pixels more than a texel off (and without the fitted offset, the next test's case, no pixel
    # of qian-coherent is exact: mean W1 0.50 texel)
    assert (w_coh < 1e-3).mean() == 1.0
    assert (w_paper > 1.0).mean() > 0.5


def test_the_fitted_offset_absorbs_a_wrong_black_frame(tmp_path, rng):
    path, Wr, _ = spread_acquisition(tmp_path / "a", rng, offset=0.03)
    coherent = extract(path, method="qian-coherent", mask="all", progress=False)
    assert (_row_w1(coherent, Wr) < 1e-3).mean() == 1.0


def test_float32_frames_give_the_float64_supports(tmp_path, rng):
    path, _, _ = spread_acquisition(tmp_path / "a", rng)
    acq = open_acquisition(path)
    fams = families(acq.entries)
    patterns = {axis: line_patterns(fams[axis], acq.entries) for axis in ("row", "col")}
    from envmatte.extract.stream import ambient_frames

    sig64 = np.asarray(acq.frames[:]).reshape(-1, 1, len(acq.entries)).astype(np.float64)
    sig32 = sig64.astype(np.float32).astype(np.float64) + 1e-7 * rng.standard_normal(sig64.shape)
    a = first_batch(sig64, patterns, ambient_frames(acq.entries), 16, None)
    b = first_batch(sig32, patterns, ambient_frames(acq.entries), 16, None)
    for axis in ("row", "col"):
        sa = [set(i[w > 1e-3]) for i, w in zip(a[f"{axis}_index"][:, 0], a[f"{axis}_weight"][:, 0], strict=True)]
        sb = [set(i[w > 1e-3]) for i, w in zip(b[f"{axis}_index"][:, 0], b[f"{axis}_weight"][:, 0], strict=True)]
        assert sa == sb


def test_forked_workers_give_what_one_thread_gives(tmp_path, rng, monkeypatch):
    # 729 pixels: three batches of 256, solved by two forked processes (the solver holds the GIL) against one
    # thread in this process; both passes (the second reads the first's results through the fork)
    from envmatte.extract import stream

    path, Wr, _ = spread_acquisition(tmp_path / "a", rng, h=27, w=27)
    one = extract(path, method="qian-coherent", mask="all", progress=False, workers=1)
    kinds, executor = [], stream._executor

    def spy(*args):
        pool, forked = executor(*args)
        kinds.append(forked)
        return pool, forked

    monkeypatch.setattr(stream, "_executor", spy)
    two = extract(path, method="qian-coherent", mask="all", progress=False, workers=2)
    assert kinds == [True, True]  # both passes forked
    for key in ("pixels", "row_index", "row_weight", "col_index", "col_weight", "residual"):
        np.testing.assert_array_equal(getattr(two, key), getattr(one, key))
    assert (_row_w1(two, Wr) < 1e-3).mean() == 1.0


def test_the_extended_bic_keeps_camera_noise_out_of_the_marginal(tmp_path, rng):
    # the row system of the planted acquisition (46 frames, 128 candidate rows), each pixel's true marginal
    # plus camera noise of known std: the plain BIC (gamma = 0, price log M) lets the best-correlated of the
    # 128 rows fit the noise, the extended BIC (the default gamma = 1, log M + 2 log J) keeps far less of it.
    # Measured (this draw): misplaced weight (total-variation distance to the truth) at std 0.01 0.071 -> 0.031,
    # at 0.02 0.119 -> 0.060; without noise both exact
    path, Wr, _ = spread_acquisition(tmp_path / "a", rng)
    acq = open_acquisition(path)
    _, tab = line_patterns(families(acq.entries)["row"], acq.entries)

    def misplaced(v, w):
        return 0.5 * np.abs(v / max(v.sum(), 1e-300) - w).sum()

    for std in (0.0, 0.01, 0.02):
        plain, extended = [], []
        for w in Wr:
            y = tab @ (0.6 * w) + std * rng.standard_normal(len(tab))
            plain.append(misplaced(fit(tab, y, std**2, gamma=0.0)[0], w))
            extended.append(misplaced(fit(tab, y, std**2)[0], w))
        if std == 0.0:
            assert max(plain) < 1e-9 and max(extended) < 1e-9
        else:
            assert np.mean(extended) < 0.6 * np.mean(plain)
            assert np.mean(extended) < 0.08


def test_ebic_gamma_is_a_parameter_and_a_bad_one_is_named(tmp_path, rng):
    # ebic_gamma = 0 is the plain BIC (the matte records it); a negative price is refused by name
    path, Wr, _ = spread_acquisition(tmp_path / "a", rng)
    plain = extract(path, method="qian-coherent", mask="all", progress=False, ebic_gamma=0)
    assert plain.meta["ebic_gamma"] == 0.0
    assert (_row_w1(plain, Wr) < 1e-3).mean() == 1.0  # noise-free: the plain BIC is exact here too
    with pytest.raises(ValueError, match="ebic_gamma"):
        extract(path, method="qian-coherent", mask="all", progress=False, ebic_gamma=-1.0)
