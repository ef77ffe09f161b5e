"""Cells (issue 14's tilted footprints): segments, marginal-keeping fits, the matte's cell arrays read by every
consumer as the transport they stand for, and ``qian-diagonal`` recovering a planted tilted footprint exactly."""

import numpy as np
import pytest
import scipy.sparse as sp
import zarr

from envmatte.evaluate.ghosts import ghost_weights
from envmatte.extract import cells
from envmatte.extract.matte import EnvironmentMatte, load_matte
from envmatte.extract.pipeline import extract
from tests.conftest import composed_acquisition

N = 32


def test_segments_split_the_weight_evenly_in_line_order():
    assert cells.segments(np.full(8, 1 / 8), 4).tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    lab = cells.segments(np.array([0.0, 0.5, 0.0, 0.25, 0.25]), 2)
    assert lab.tolist() == [-1, 0, -1, 1, 1]  # midpoints 0.25, 0.625, 0.875 of the cumulative weight
    rng = np.random.default_rng(0)
    lab = cells.segments(rng.uniform(size=40), 4)
    assert np.all(np.diff(lab) >= 0) and set(lab.tolist()) == {0, 1, 2, 3}  # contiguous runs, every segment
    # a pixel's slots (unused ones -1, lines out of order): the compiled bookkeeping sorts them, normalises
    # their weights and cuts the same segments as segments() on the sorted lines
    index = np.array([7, -1, 3, 12, 5, -1, 9])
    weight = np.array([0.2, 0.0, 0.1, 0.0, 0.4, 0.3, 0.3])
    order, w, lab, mass = cells._lines(index, weight, 2)
    assert order.tolist() == [2, 4, 0, 6] and np.allclose(w, [0.1, 0.4, 0.2, 0.3])
    assert lab.tolist() == cells.segments(w, 2).tolist() == [0, 0, 1, 1] and np.allclose(mass, [0.5, 0.5])


def test_proportional_fit_meets_both_marginals_and_keeps_zeros():
    rng = np.random.default_rng(1)
    M = rng.uniform(size=(4, 4))
    M[0, 3] = 0.0
    r, c = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.4, 0.3, 0.2, 0.1])
    out = cells.proportional_fit(M, r, c)
    np.testing.assert_allclose(out.sum(axis=1), r, atol=1e-12)
    np.testing.assert_allclose(out.sum(axis=0), c, atol=1e-12)
    assert out[0, 3] == 0.0 and np.all(out >= 0)


def staircase_transport(P, n, rng, rho=0.7):
    """Each pixel: an 8 x 8 footprint tilted along a diagonal (or an anti-diagonal) as four 2 x 2 blocks of
    1/16, so its marginals are flat over 8 lines and its product is the whole 8 x 8 box (1/64 a texel).
    With 4 segments per axis (2 lines each) it is exactly cells of ratio 4 on the (anti-)diagonal."""
    rows, cols, vals = [], [], []
    for p in range(P):
        r0, c0 = rng.integers(0, n - 8, 2)
        anti = p % 2 == 1
        for a in range(4):
            b = 3 - a if anti else a
            for dr in range(2):
                for dc in range(2):
                    rows.append(p)
                    cols.append((r0 + 2 * a + dr) * n + c0 + 2 * b + dc)
                    vals.append(rho / 16)
    return sp.csr_matrix((vals, (rows, cols)), shape=(P, n * n))


def test_qian_diagonal_recovers_a_tilted_footprint_that_qian_smears_into_its_box(tmp_path, rng):
    from envmatte.extract.methods import get_method

    method = get_method("qian-diagonal")
    p = method.plan(N, 0, **method.capture_args({"sigma": 0.5}))
    T = staircase_transport(12, N, rng)
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(12, 0.02), width=6)
    # qian-coherent's marginals are exact here (qian's DGS misses some of 8 flat adjacent lines at this M)
    q = extract(path, method="qian-coherent", mask="all", progress=False)
    d = extract(path, method="qian-diagonal", mask="all", base="qian-coherent", progress=False)
    truth = T.toarray()
    tq, td = q.transport().toarray()[q.pixels], d.transport().toarray()[d.pixels]
    # the product: 1/64 on each of the 64 texels, 1/16 on 16 of them: 3/4 of the weight off the footprint
    off = np.abs(tq - truth).sum(axis=1) / (2 * truth.sum(axis=1))
    np.testing.assert_allclose(off, 3 / 4, atol=1e-3)
    np.testing.assert_allclose(td, truth, atol=1e-4)  # the cells: the truth (float32 matte)
    assert d.meta["cut"] == 1.0 and d.meta["cells"] == 4 and d.meta["refit"] == "cells"
    # the marginals the cells keep are the product's
    np.testing.assert_array_equal(d.row_weight, q.row_weight)
    off = extract(path, method="qian-diagonal", mask="all", base="qian-coherent", cells=1, progress=False)
    np.testing.assert_allclose(off.transport().toarray()[off.pixels], tq, atol=1e-6)  # cells = 1: the product


def _cell_matte(rng, n=16, P=5, L=6, q=3):
    """Random lines and cell ratios (pixel 4 without cells), one channel, 1 x P image."""
    ri = np.stack([rng.choice(n, L, replace=False) for _ in range(P)])[:, None].astype(np.int32)
    ci = np.stack([rng.choice(n, L, replace=False) for _ in range(P)])[:, None].astype(np.int32)
    rw = rng.uniform(0.1, 1, (P, 1, L)).astype(np.float32)
    cw = rng.uniform(0.1, 1, (P, 1, L)).astype(np.float32)
    rw[0, 0, -1], ri[0, 0, -1] = 0.0, -1  # an unused slot
    rl = rng.integers(0, q, (P, 1, L)).astype(np.int8)
    cl = rng.integers(0, q, (P, 1, L)).astype(np.int8)
    rl[4], cl[4] = -1, -1
    ratio = rng.uniform(0, 2, (P, 1, q, q)).astype(np.float32)
    ratio[1, 0, 0, :] = 0.0  # a cell that holds nothing
    return EnvironmentMatte(mask=np.ones((1, P), bool), F=np.full((1, P, 1), 0.05, np.float32),
                            rho=rng.uniform(0.3, 0.9, (1, P, 1)).astype(np.float32), pixels=np.arange(P), n=n,
                            channels=["mono"], row_index=ri, row_weight=rw, col_index=ci, col_weight=cw,
                            row_cell=rl, col_cell=cl, cell_ratio=ratio)


def _dense(m, p, n):
    """Pixel ``p``'s ``W`` written out from the arrays: ``s[a(r), b(c)] W_row(r) W_col(c)`` (1 without cells)."""
    W = np.zeros((n, n))
    has = (m.row_cell[p, 0] >= 0).any()
    for j, r in enumerate(m.row_index[p, 0]):
        for k, c in enumerate(m.col_index[p, 0]):
            if r >= 0 and c >= 0:
                s = m.cell_ratio[p, 0, m.row_cell[p, 0, j], m.col_cell[p, 0, k]] if has else 1.0
                W[r, c] += s * m.row_weight[p, 0, j] * m.col_weight[p, 0, k]
    return W


@pytest.mark.parametrize("n", [16, 8])  # 6 x 6 slots gathered; against 4 n = 32, the dense path by segments
def test_a_matte_with_cells_composites_transports_and_covers_as_its_texels(tmp_path, rng, n):
    m = _cell_matte(rng, n=n)
    P = len(m.pixels)
    W = np.stack([_dense(m, p, n) for p in range(P)])
    B = rng.uniform(size=(n, n))
    ref = m.F.reshape(-1) + m.rho.reshape(-1) * np.einsum("prc,rc->p", W, B)
    np.testing.assert_allclose(m.composite(B).reshape(-1), ref, rtol=1e-5)
    np.testing.assert_allclose(m.transport(0).toarray(), m.rho.reshape(-1)[:, None] * W.reshape(P, -1), rtol=1e-5)
    r, c, wt = m.sources(0, 1)
    got = np.zeros((n, n))
    np.add.at(got, (r, c), wt)
    np.testing.assert_allclose(got, m.rho[0, 1, 0] * W[1], rtol=1e-5)
    pix, row, col = np.nonzero(np.ones((P, n, n), bool))
    np.testing.assert_array_equal(m.covers(0, pix, row, col), (W > 0).ravel())  # ratio-0 cells are dark
    back = load_matte(m.save(tmp_path / "m.zarr"))
    np.testing.assert_array_equal(back.cell_ratio, m.cell_ratio)
    np.testing.assert_allclose(back.composite(B), m.composite(B))


def test_ghost_weight_of_cells_equals_that_of_the_same_texels(rng):
    m = _cell_matte(rng)
    n, P = m.n, len(m.pixels)
    W = np.stack([_dense(m, p, n) for p in range(P)])
    tex = [np.flatnonzero(W[p].ravel() > 0) for p in range(P)]
    R = max(len(t) for t in tex)
    bi, bw = np.full((P, 1, R, 4), -1, np.int32), np.zeros((P, 1, R), np.float32)
    for p, t in enumerate(tex):
        bi[p, 0, :len(t)] = np.stack([t // n, t // n + 1, t % n, t % n + 1], axis=1)
        bw[p, 0, :len(t)] = W[p].ravel()[t]
    as_boxes = EnvironmentMatte(mask=m.mask, F=m.F, rho=m.rho, pixels=m.pixels, n=n, channels=m.channels,
                                box_index=bi, box_weight=bw)
    truth = sp.random(P, n * n, density=0.05, random_state=3, format="csr")
    got, ref = ghost_weights(m, truth, block=2), ghost_weights(as_boxes, truth, block=2)
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    assert np.isfinite(got).all() and not np.allclose(got, got[0])  # a real spread of values, not one


def test_a_version_2_matte_reads_without_cells(tmp_path, rng):
    m = _cell_matte(rng)
    path = m.save(tmp_path / "v2.zarr")
    g = zarr.open_group(str(path), mode="r+")
    for name in ("row_cell", "col_cell", "cell_ratio"):
        del g[name]
    g.attrs["version"] = 2
    old = load_matte(path)
    assert old.cell_ratio.shape == (5, 1, 0, 0)
    B = rng.uniform(size=(16, 16))
    plain = [np.einsum("r,c,rc->", np.where(ri >= 0, rw, 0), cw, B[np.maximum(ri, 0)][:, ci])
             for ri, rw, ci, cw in zip(m.row_index[:, 0], m.row_weight[:, 0], m.col_index[:, 0], m.col_weight[:, 0],
                                      strict=True)]
    np.testing.assert_allclose(old.composite(B).reshape(-1), m.F.reshape(-1) + m.rho.reshape(-1) * plain, rtol=1e-5)


def test_pair_ratios_is_one_without_cells():
    out = cells.pair_ratios(np.full((2, 3), -1, np.int8), np.full((2, 3), -1, np.int8), np.zeros((2, 2, 2)))
    assert out.shape == (2, 3, 3) and np.all(out == 1.0)
    with pytest.raises(IndexError):
        cells.pair_ratios(np.full((1, 2), 5, np.int8), np.zeros((1, 2), np.int8), np.zeros((1, 2, 2)))


@pytest.mark.parametrize("axis", ["diag", "anti"])
def test_design_is_each_cells_mean_pattern_texel_by_texel(axis):
    rng = np.random.default_rng(4)
    n, q = 16, 3
    rows, cols = np.sort(rng.choice(n, 6, replace=False)), np.sort(rng.choice(n, 5, replace=False))
    rw, cw = rng.uniform(0.1, 1, 6), rng.uniform(0.1, 1, 5)
    rw, cw = rw / rw.sum(), cw / cw.sum()
    rlab, clab = cells.segments(rw, q), cells.segments(cw, q)
    profiles = [rng.uniform(size=2 * n) for _ in range(4)]
    X = cells.design(rows, rw, rlab, cols, cw, clab, q, cells.frame_tables([axis] * 4, profiles), n)
    line = (lambda r, c: r + c) if axis == "diag" else (lambda r, c: r - c + n - 1)
    for j, prof in enumerate(profiles):
        for a in range(q):
            for b in range(q):
                w = np.outer(np.where(rlab == a, rw, 0), np.where(clab == b, cw, 0))
                ref = sum(w[i, k] * prof[line(rows[i], cols[k])] for i in range(6) for k in range(5)) / w.sum()
                assert X[j, a * q + b] == pytest.approx(ref, rel=1e-12)


def test_compiled_nnls_reaches_scipys_residual():
    """The cells' compiled NNLS against SciPy's (the reference): random problems with the marginals' heavy
    rows (1e3, as fit_cells weights them), a third with a column that is the sum of two others (rank
    deficient: the normal equations' Cholesky meets a zero pivot there); the same residual, non-negative."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    for t in range(60):
        m = int(rng.integers(20, 110))
        A = rng.normal(size=(m + 8, 16))
        A[m:] = 1e3 * (rng.random((8, 16)) < 0.3)
        if t % 3 == 0:
            A[:, 5] = A[:, 3] + A[:, 4]
        b = rng.normal(size=m + 8)
        x = cells._nnls(A, b, 800)
        assert x.min() >= 0
        ref = np.linalg.norm(A @ nnls(A, b, maxiter=800)[0] - b)
        assert np.linalg.norm(A @ x - b) <= ref * (1 + 1e-9) + 1e-12
