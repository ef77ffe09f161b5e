"""Diagonal frequency families (issue 14's backdrops): planned, composed exactly, validated, and ignored by the
row-and-column methods."""

import numpy as np
import scipy.sparse as sp

from envmatte.extract.pipeline import extract
from envmatte.simulate import backdrops, compose
from envmatte.simulate.acquisition import open_acquisition
from envmatte.simulate.plan import image, make_plan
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
