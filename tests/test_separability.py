"""Separability from the truth and the flag from row and column weights alone (issue 14, its frame-free part).

Planted pixels on a 64 x 64 backdrop, weights exact: a compact spot (separable), two spots apart on both axes
(the product adds two ghosts: it misplaces 4/9 of the weight for spots of weight 1 and 1/2, derived below),
two spots on one row (two regions, yet an exact product), two spots two texels apart (one region).
"""

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition.plan import make_plan
from envmatte.evaluate.ghosts import ghost_map
from envmatte.evaluate.separability import flag_scores, regions
from envmatte.extract.pipeline import extract
from envmatte.extract.separability import ambiguous, groups
from tests.conftest import composed_acquisition

N = 64
SPOTS = [
    [((10, 10), 1.0), ((10, 11), 1.0), ((11, 10), 1.0), ((11, 11), 1.0)],  # compact
    [((5, 5), 1.0), ((40, 40), 0.5)],  # apart on both axes: ghosts at (5, 40) and (40, 5)
    [((5, 5), 1.0), ((5, 40), 0.5)],  # one row: r (c1 + c2), exact
    [((20, 20), 1.0), ((22, 22), 0.5)],  # two texels apart: one region
    [((30, 8), 1.0), ((50, 60), 0.3)],  # apart, the second weaker
    [((3, 60), 0.6)],  # a single texel
]


def transport(rho=0.8):
    rows, cols, vals = [], [], []
    for p, spots in enumerate(SPOTS):
        total = sum(w for _, w in spots)
        for (r, c), w in spots:
            rows.append(p), cols.append(r * N + c), vals.append(rho * w / total)
    return sp.csr_matrix((vals, (rows, cols)), shape=(len(SPOTS), N * N))


def test_truth_regions():
    """Regions of each planted pixel's transport (texels of at least 10% of its largest, joined within 3
    texels): the compact spot and the pair two texels apart are one region, the other pairs two, with the
    planted weights (times rho = 0.8)."""
    T = transport().tocsr()
    got = [regions(T.data[T.indptr[p]:T.indptr[p + 1]], T.indices[T.indptr[p]:T.indptr[p + 1]], N)
           for p in range(len(SPOTS))]
    assert [len(g) for g in got] == [1, 2, 2, 1, 2, 1]
    np.testing.assert_allclose(got[1], [0.8 * 2 / 3, 0.8 / 3])
    np.testing.assert_allclose(got[4], [0.8 / 1.3, 0.8 * 0.3 / 1.3])


def test_groups_count_separate_runs():
    idx = np.array([[3, 4, 5, -1], [3, 9, 10, -1], [3, 5, 40, 41], [-1, -1, -1, -1]])
    w = np.array([[1, 1, 1, 0], [1, 1, 1, 0], [1, 0.05, 1, 1], [0, 0, 0, 0]], float)
    # a gap of 4 lines (> 3) splits; a weight under 10% of the largest is ignored; nothing is 0 groups
    assert groups(idx, w).tolist() == [1, 2, 2, 0]


def test_flag_finds_the_ghost_pixels_from_extracted_weights(tmp_path):
    N_period = make_plan(N, 2, 0.5).N
    p = make_plan(N, 2, N_period / N, seed=0)  # every frame: the DFT method gives the weights exactly
    T = transport()
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(len(SPOTS), 0.02), width=len(SPOTS))
    m = extract(path, method="dft", mask="all", threshold=0.0, progress=False)
    flag = ambiguous(m)[:, 0]
    assert flag.tolist() == [False, True, False, False, True, False]
    # the truth's non-separable pixels: the exact marginals' product (this matte is the separable oracle)
    # puts more than 0.1 on ghosts at pixels 1 and 4 (4/9 and 2ab, next test); pixel 2 is an exact product and
    # pixel 3's spots share a cell (a smear, not a ghost far away): the flag leaves both too
    r = flag_scores(m, ghost_map(m, T))
    assert r["non_separable"] == pytest.approx(2 / 6)
    assert r["ambiguous_precision"] == 1.0 and r["ambiguous_recall"] == 1.0


def test_ghost_weights_of_exact_weights_and_their_product(tmp_path):
    """The dft matte's rows times columns on the planted pixels: on pixel 1 the product puts ``ab + ba`` on
    the cross terms (5, 40) and (40, 5), cells of 8 texels two and more cells from the lit ones, so its ghost
    weight is ``2ab`` = 4/9 (a = 2/3, b = 1/3); pixel 4 likewise with a = 1/1.3; the one-row pair, the
    two spots two texels apart, the compact spot and the single texel have none. The true transport as
    single-texel boxes (qian-diagonal's form) has none anywhere."""
    from dataclasses import replace

    from envmatte.evaluate.ghosts import _overlap_at, ghost_weights

    N_period = make_plan(N, 2, 0.5).N
    p = make_plan(N, 2, N_period / N, seed=0)
    T = transport()
    path = composed_acquisition(tmp_path / "a", p.frames, N, T, np.full(len(SPOTS), 0.02), width=len(SPOTS))
    m = extract(path, method="dft", mask="all", threshold=0.0, progress=False)
    a, b = 1 / 1.3, 0.3 / 1.3
    np.testing.assert_allclose(ghost_weights(m, T), [0, 4 / 9, 0, 0, 2 * a * b, 0], atol=1e-4)
    Tc = T.tocsr()
    R = int(np.diff(Tc.indptr).max())
    box_index, box_weight = np.full((len(SPOTS), 1, R, 4), -1, np.int32), np.zeros((len(SPOTS), 1, R), np.float32)
    for q in range(len(SPOTS)):
        tex, w = Tc.indices[Tc.indptr[q]:Tc.indptr[q + 1]], Tc.data[Tc.indptr[q]:Tc.indptr[q + 1]]
        r, c = tex // N, tex % N
        box_index[q, 0, :len(tex)] = np.stack([r, r + 1, c, c + 1], axis=1)
        box_weight[q, 0, :len(tex)] = w / w.sum()
    exact = replace(m, row_weight=np.zeros_like(m.row_weight), col_weight=np.zeros_like(m.col_weight),
                    box_index=box_index, box_weight=box_weight)
    np.testing.assert_allclose(ghost_weights(exact, T), 0, atol=1e-6)
    # a box over texels [4, 12) lies half in cell 0 and half in cell 1
    np.testing.assert_allclose(_overlap_at(4, 12, np.arange(3), 8), [0.5, 0.5, 0])


def test_separability_mse_against_a_dense_reference(tmp_path):
    """The separable oracle's composite against the true transport's own, recomputed here with dense
    marginals: each pixel's ``rho r c^T`` from its true row and column sums, against ``T`` itself."""
    from envmatte.acquisition.backdrops import checkerboard
    from envmatte.acquisition.store import open_acquisition
    from envmatte.evaluate.separability import separability_mse
    from envmatte.simulate.pipeline import simulate
    from tests.conftest import plan_of, tiny

    scene = tiny("goblet-on-pan", res=24, n=32, spp=8, truth_spp=4)
    a = open_acquisition(simulate(scene, tmp_path / "a", plan=plan_of(scene, k=2, sigma=0.5), progress=False))
    mask = np.asarray(a.truth["mask"])
    T = a.transport(0).toarray().reshape(-1, 32, 32)
    total = T.sum(axis=(1, 2))
    sep = np.einsum("pr,pc->prc", T.sum(axis=2), T.sum(axis=1)) / np.where(total > 0, total, 1)[:, None, None]
    errs = []
    for e in a.manifest["truth"]["checkerboards"]:
        B = checkerboard(32, e["size"])
        d = np.einsum("prc,rc->p", sep - T, B).reshape(mask.shape)
        errs.append(float((d[mask] ** 2).mean()))
    assert separability_mse(a, mask) == pytest.approx(np.mean(errs), rel=1e-4)
    assert np.mean(errs) > 0  # goblet-on-pan is not separable
    # the capture's own composite against the truth renders, densely: rho T B plus F, minus the render
    from envmatte.evaluate.separability import capture_mse

    F, gt = np.asarray(a.truth["F"])[..., 0].ravel(), np.asarray(a.truth["checker"])[..., 0, :]
    own = [float((((F + np.einsum("prc,rc->p", T, checkerboard(32, e["size"]))).reshape(mask.shape) - gt[..., j])
                  ** 2)[mask].mean()) for j, e in enumerate(a.manifest["truth"]["checkerboards"])]
    assert capture_mse(a, mask) == pytest.approx(np.mean(own), rel=1e-4)
    assert np.mean(own) > 0  # 8 paths against 4: their noise


def test_ghost_weights_of_many_boxes_in_bounded_memory():
    """A Gaussian mixture's matte (``chuang``): hundreds of small boxes per pixel, against a truth that
    lights hundreds of cells. Half of each pixel's boxes lie in the lit patch and half in a dark one, so the
    ghost weight is 0.5 exactly. Pairing every box with every lit cell of its pixel (the first version) took
    16 GB on a 256 x 256 ``chuang`` matte of ``sweeps/methods.toml`` and 2.1 GB here (tracemalloc's peak);
    pairing each box with the cells it covers, 160 MB (most of it the lit cells themselves)."""
    import tracemalloc
    from types import SimpleNamespace

    from envmatte.evaluate.ghosts import ghost_weights

    n, P, R = 1024, 1024, 128
    rng = np.random.default_rng(0)
    # the truth: every pixel lights a random texel of each cell of the patch [0, 128)^2 (16 x 16 cells)
    tex = (8 * np.stack(np.divmod(np.arange(256), 16), axis=-1) + rng.integers(0, 8, (P, 256, 2)))
    T = sp.csr_matrix((np.ones(P * 256), (np.repeat(np.arange(P), 256), (tex[..., 0] * n + tex[..., 1]).ravel())),
                      shape=(P, n * n))
    # R single-texel boxes: half in the patch, half in the dark square [512, 640)^2
    at = rng.integers(0, 128, (P, R, 2)) + np.where(np.arange(R) < R // 2, 0, 512)[None, :, None]
    box = np.stack([at[..., 0], at[..., 0] + 1, at[..., 1], at[..., 1] + 1], axis=-1)[:, None].astype(np.int32)
    empty = np.zeros((P, 1, 0), np.int32)
    matte = SimpleNamespace(n=n, pixels=np.arange(P), row_index=empty, row_weight=empty.astype(np.float32),
                            col_index=empty, col_weight=empty.astype(np.float32),
                            cell_ratio=np.zeros((P, 1, 0, 0), np.float32), box_index=box,
                            box_weight=np.full((P, 1, R), 1 / R, np.float32))
    tracemalloc.start()
    try:
        g = ghost_weights(matte, T)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_allclose(g, 0.5, atol=1e-9)
    assert peak < 250e6, f"{peak / 1e6:.0f} MB"
    # the truth's lit cells found once (evaluate.metrics.truth_lit_cells keeps them per truth) give the same,
    # in chunks of pixels (the second and later chunks read their own slice of the keys), and for pixels
    # out of order; a half-dark truth on the first pixels makes the chunks differ
    from envmatte.evaluate.ghosts import lit_keys

    # the first 300 pixels lit on one texel of the dark square: nearly all ghost (stacked: a LIL matrix's row
    # assignment took 9 of the test's 10 s)
    dark = sp.csr_matrix((np.ones(300), (np.arange(300), np.full(300, 600 * n + 600))), shape=(300, n * n))
    T2 = sp.vstack([dark, T[300:]], format="csr")
    want = ghost_weights(matte, T2, chunk=256)
    assert (want[:300] > 0.9).all() and np.allclose(want[300:], 0.5)  # (not all alike)
    keys = lit_keys(T2, matte.pixels, n)
    np.testing.assert_array_equal(ghost_weights(matte, T2, chunk=256, lit=keys), want)
    order = rng.permutation(P)[:500]
    np.testing.assert_allclose(ghost_weights(matte, T2, which=order, chunk=256, lit=keys), want[order], atol=1e-12)
