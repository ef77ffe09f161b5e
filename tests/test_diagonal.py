"""Diagonal frequency families (issue 14's backdrops): planned, composed exactly, validated, and ignored by the
row-and-column methods."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import backdrops, compose
from envmatte.acquisition.plan import image, make_plan
from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.extract.pipeline import extract
from tests.conftest import composed_acquisition

N = 32


def test_plan_adds_diagonal_families_with_their_own_period():
    p = make_plan(N, 2, 0.5, seed=3, diagonals=("diag", "anti"))
    base = make_plan(N, 2, 0.5, seed=3)
    assert p.frames[:len(base.frames)] == base.frames  # the row and column plan is untouched
    extra = p.frames[len(base.frames):]
    assert {e["axis"] for e in extra} == {"diag", "anti"}
    N_d = backdrops.period(2 * N, 2)  # 2n lines: 2 (f_offset + 2n/k) + o
    assert all(e["N"] == N_d and e["n"] == 2 * N and 0 <= e["t"] < N_d for e in extra)
    assert sum(e["axis"] == "diag" for e in extra) == base.M  # M frame ids per family and phase setting
    # a diagonal pattern is constant along r + c, and Eq. (5) on its line: line 5's value at frame t
    e = next(e for e in extra if e["axis"] == "diag")
    img = image(e, N)
    assert img[2, 3] == img[0, 5] == img[5, 0]
    line = backdrops.frequency_table(2 * N, 2, e["phases_deg"], [e["t"]], e["N"])[5, 0]
    assert img[2, 3] == line
    a = next(e for e in extra if e["axis"] == "anti")
    assert image(a, N)[4, 1] == image(a, N)[7, 4]  # constant along r - c


def test_diagonal_frames_compose_exactly_and_rows_and_columns_ignore_them(tmp_path, rng):
    p = make_plan(N, 2, 0.5, seed=0, diagonals=("diag", "anti"))
    base = make_plan(N, 2, 0.5, seed=0)
    P = 12
    T = sp.random(P, N * N, density=0.01, random_state=1, format="csr") * 0.2
    F = np.full(P, 0.03)
    framed = compose.compose(T, F, compose.group(p.frames, N))
    diag = [j for j, e in enumerate(p.frames) if e.get("axis") in ("diag", "anti")]
    direct = np.stack([F + T @ image(p.frames[j], N).ravel() for j in diag], axis=1)
    np.testing.assert_allclose(framed[:, diag], direct, rtol=1e-5, atol=1e-6)
    a = composed_acquisition(tmp_path / "a", p.frames, N, T, F, width=6)
    b = composed_acquisition(tmp_path / "b", base.frames, N, T, F, width=6)
    assert len(open_acquisition(a).entries) == len(p.frames)  # validated on open
    ma, mb = extract(a, mask="all", progress=False), extract(b, mask="all", progress=False)
    for name in ("row_index", "row_weight", "col_index", "col_weight", "F", "rho"):
        np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name))


def two_spot_transport(P, n, rng, rho=0.7):
    """Each pixel: two single texels, apart by more than the flag's gap on both axes, weights 2/3 and 1/3."""
    rows, cols, vals, spots = [], [], [], []
    for p in range(P):
        while True:
            (r1, c1), (r2, c2) = rng.integers(0, n, (2, 2))
            if abs(r1 - r2) > 4 and abs(c1 - c2) > 4:
                break
        spots.append(((r1, c1), (r2, c2)))
        rows += [p, p]
        cols += [r1 * n + c1, r2 * n + c2]
        vals += [rho * 2 / 3, rho / 3]
    return sp.csr_matrix((vals, (rows, cols)), shape=(P, n * n)), spots


def test_qian_diagonal_recovers_both_spots_where_qian_makes_cross_terms(tmp_path, rng):
    from envmatte.extract.methods import get_method

    method = get_method("qian-diagonal")
    p = method.plan(N, 0, **method.capture_args({"sigma": 0.5}))
    T, _ = two_spot_transport(12, N, rng)
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(12, 0.02), width=6)
    q = extract(path, method="qian", mask="all", threshold=0.1, progress=False)
    truth = T.toarray()
    tq = q.transport().toarray()[q.pixels]
    # qian: the product of the two rows and two columns, 4/9 of the weight on the two ghosts (derived in
    # tests/test_separability.py); qian-diagonal: the truth, to the float32 matte's precision, by cells (the
    # two rows, weights 2/3 and 1/3, fall in segments 1 and 3 of 4, the columns too) and by texels
    ghost = np.abs(tq - truth).sum(axis=1) / (2 * truth.sum(axis=1))
    assert np.median(ghost) == pytest.approx(4 / 9, abs=0.02)
    for refit in ("cells", "texels"):
        d = extract(path, method="qian-diagonal", mask="all", refit=refit, base="qian", progress=False)
        np.testing.assert_allclose(d.transport().toarray()[d.pixels], truth, atol=1e-4)
        assert d.meta["ambiguous"] == 1.0
        assert (d.meta["cut"], d.meta["refitted"]) == ((1.0, 0.0) if refit == "cells" else (0.0, 1.0))
        assert d.meta["refit"] == refit


def test_qian_diagonal_on_coherent_supports(tmp_path, rng):
    from envmatte.extract.methods import get_method

    method = get_method("qian-diagonal")
    p = method.plan(N, 0, **method.capture_args({"sigma": 0.5}))
    T, _ = two_spot_transport(6, N, rng)
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(6, 0.02), width=6)
    # the default base: the configuration docs/methods/qian-diagonal.md measures
    assert method.options()["base"] == "qian-coherent"
    d = extract(path, method="qian-diagonal", mask="all", progress=False)
    assert d.meta["base"] == "qian-coherent"
    np.testing.assert_allclose(d.transport().toarray()[d.pixels], T.toarray(), atol=1e-4)
    with pytest.raises(ValueError, match="base 'duan' gives no row and column weights.*bases: qian"):
        extract(path, method="qian-diagonal", mask="all", base="duan", progress=False)
    # a base is any method with marginals, its own needs checked: dft wants every frame
    with pytest.raises(AcquisitionError, match="method 'dft' needs all N"):
        extract(path, method="qian-diagonal", mask="all", base="dft", progress=False)


def test_a_plug_in_method_serves_as_the_base(tmp_path, rng):
    """``tests/plugins/lstsq_method.py`` declares ``marginals``: qian-diagonal starts from its weights (given
    its Section 4.3.2 T, which it declares by meaning) and resolves the two-spot pixels as from qian's."""
    from envmatte.extract.methods import get_method

    plugin = str(Path(__file__).parent / "plugins" / "lstsq_method.py") + ":METHOD"
    method = get_method("qian-diagonal")
    p = method.plan(N, 0, **method.capture_args({"sigma": 1.0}))
    T, _ = two_spot_transport(6, N, rng)
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(6, 0.02), width=6)
    d = extract(path, method="qian-diagonal", mask="all", base=plugin, progress=False)
    ref = extract(path, method="qian-diagonal", mask="all", base="qian", progress=False)
    assert d.meta["base"] == plugin
    got, want = d.transport().toarray()[d.pixels], ref.transport().toarray()[ref.pixels]
    np.testing.assert_allclose(got, want, atol=1e-4)
    np.testing.assert_allclose(got, T.toarray(), atol=1e-3)


def test_the_frames_profiles_by_family_are_each_frames_own():
    # extract.diagonal's profiles, one frequency_table call per family, against plan.profile frame by frame (the
    # composer's): bit for bit, on every frequency frame of a plan with both diagonal families
    from envmatte.acquisition.plan import profile
    from envmatte.extract.diagonal import _profiles, diagonal_plan

    frames = [e for e in diagonal_plan(256, diagonals="both").frames if e["family"] == "frequency"]
    assert {e["axis"] for e in frames} == {"row", "col", "diag", "anti"}
    for got, e in zip(_profiles(frames, 256), frames, strict=True):
        np.testing.assert_array_equal(got, profile(e, 256)[1])
