"""Chuang et al.'s compiled helpers (``extract/chuang_pairs.py``, ``extract/chuang.py``'s boxes) against the numpy
code they replaced (commit 39645ea's ``candidates`` and ``gaussian_boxes``, kept here as the reference)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from envmatte.extract.chuang import MAX_CELLS, gaussian_boxes
from envmatte.extract.chuang_fit import DIRECTIONS, MIN_STD, candidates, nearest_pd, response
from envmatte.extract.chuang_pairs import nearest_pd as nearest_pd_compiled
from envmatte.extract.chuang_pairs import responses


def _candidates_numpy(lobes, w):
    dirs = [d for d in lobes if len(lobes[d])]
    out = []
    for di, dj in itertools.combinations(dirs, 2):
        U = np.array([di, dj])
        if abs(np.linalg.det(U)) < 0.5:
            continue
        for p, q in itertools.product(lobes[di], lobes[dj]):
            mu = np.linalg.solve(U, [p[1], q[1]])
            rows = [[d[0] ** 2, 2 * d[0] * d[1], d[1] ** 2] for d in (di, dj)]
            rhs = [p[2] - w**2, q[2] - w**2]
            for dk in dirs:
                if dk in (di, dj):
                    continue
                mk = np.dot(dk, mu)
                near = lobes[dk][np.argmin(np.abs(lobes[dk][:, 1] - mk))]
                if abs(near[1] - mk) <= 2 * np.sqrt(near[2]):
                    rows.append([dk[0] ** 2, 2 * dk[0] * dk[1], dk[1] ** 2])
                    rhs.append(near[2] - w**2)
            srr, src, scc = np.linalg.lstsq(np.array(rows), np.maximum(rhs, MIN_STD**2), rcond=None)[0]
            S = nearest_pd(np.array([[srr, src], [src, scc]]))
            if all(np.hypot(*(c[1:3] - mu)) > 0.5 for c in out):
                out.append(np.array([1.0, mu[0], mu[1], S[0, 0], S[0, 1], S[1, 1]]))
    return out


def _boxes_numpy(params, n, R):
    idx, wts = [], []
    for a, mr, mc, srr, src, scc in params:
        lam, V = np.linalg.eigh(np.array([[srr, src], [src, scc]]))
        lam = np.maximum(lam, MIN_STD**2)
        f = int(2 ** np.floor(np.log2(max(1.0, np.sqrt(lam[0])))))
        hr, hc = 3 * np.sqrt(srr), 3 * np.sqrt(scc)
        while (2 * hr / f + 2) * (2 * hc / f + 2) > MAX_CELLS:
            f *= 2
        r0s = np.arange(np.floor((mr - hr) / f), np.floor((mr + hr) / f) + 1) * f
        c0s = np.arange(np.floor((mc - hc) / f), np.floor((mc + hc) / f) + 1) * f
        R0, C0 = np.meshgrid(r0s, c0s, indexing="ij")
        d = np.stack([R0 + (f - 1) / 2 - mr, C0 + (f - 1) / 2 - mc], axis=-1)
        q = ((d @ V) ** 2 / lam).sum(axis=-1)
        mass = np.exp(-q / 2) * f * f
        R1, C1 = np.minimum(R0 + f, n), np.minimum(C0 + f, n)
        R0, C0 = np.maximum(R0, 0), np.maximum(C0, 0)
        ok = (R1 > R0) & (C1 > C0)
        total = np.exp(-q / 2).sum() * f * f
        idx.append(np.stack([R0, R1, C0, C1], axis=-1)[ok])
        wts.append(a * mass[ok] / max(total, 1e-300))
    idx, wts = np.concatenate(idx), np.concatenate(wts)
    keep = np.argsort(-wts, kind="stable")[:R]
    return idx[keep].astype(np.int32), wts[keep] / max(wts[keep].sum(), 1e-300)


def test_the_compiled_pairing_is_the_numpy_one(rng):
    # random lobes on three and four sweep directions, some lobes narrower than the stripe (the floor), some
    # sweeps empty: the same candidates in the same order, to rounding (the small systems in closed form)
    w, checked = 4.0, 0
    for trial in range(300):
        dirs = [DIRECTIONS[a] for a in ((0, 90, 45) if trial % 2 else (0, 90, 45, 135))]
        lobes = {}
        for d in dirs:
            k = rng.integers(0, 4)
            lobes[d] = np.column_stack([rng.uniform(0.1, 1, k), rng.uniform(0, 100, k),
                                        rng.uniform(w**2 + MIN_STD**2, 400, k) * rng.choice([0.1, 1.0], k)])
        want, got = _candidates_numpy(lobes, w), candidates(lobes, w)
        assert len(got) == len(want)
        if want:
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-9, atol=1e-9)
            checked += len(want)
    assert checked > 500


def test_the_nearest_positive_covariance_is_numpys(rng):
    # nearest_pd in closed form against numpy's eigendecomposition: ordinary, indefinite, isotropic, diagonal
    # and needle matrices (a needle's small eigenvalue is the determinant over the large one: exact here)
    cases = [rng.normal(0, 3, 3) for _ in range(200)]
    cases += [np.array([0.01, 0.0, 0.01]), np.array([2.0, 0.0, 2.0]), np.array([5.0, 0.0, 0.02]),
              np.array([100.0, 100.0, 100.0]), np.array([1e12, 0.0, 0.25]), np.array([-1.0, 0.0, -1.0])]
    for srr, src, scc in cases:
        want = nearest_pd(np.array([[srr, src], [src, scc]]))
        got = nearest_pd_compiled(srr, src, scc, MIN_STD**2)
        np.testing.assert_allclose(got, [want[0, 0], want[0, 1], want[1, 1]], rtol=1e-9,
                                   atol=1e-9 * max(1.0, abs(srr), abs(scc)))


def test_the_compiled_boxes_are_the_numpy_ones(rng):
    # one to three Gaussians, round and needle-like, some hanging off the monitor's edges, one runaway (coarse
    # cells): the same boxes in the same order and the same weights
    n = 256
    for trial in range(60):
        G = 1 + trial % 3
        params = []
        for _ in range(G):
            th, std = rng.uniform(0, np.pi), rng.uniform(0.2, 12, 2)
            V = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            S = V @ np.diag(std**2) @ V.T
            params.append([rng.uniform(0.1, 1), *rng.uniform(-10, n + 10, 2), S[0, 0], S[0, 1], S[1, 1]])
        params = np.array(params)
        params[:, 0] /= params[:, 0].sum()
        if trial == 7:
            params[0, 3:] = [1e12, 0.0, 0.25]
        want_i, want_w = _boxes_numpy(params, n, 32)
        got_i, got_w = gaussian_boxes(params, n, 32)
        used = got_w > 0
        assert used.sum() == len(want_w)
        np.testing.assert_array_equal(got_i[used], want_i)
        np.testing.assert_allclose(got_w[used], want_w, rtol=1e-5, atol=1e-7)


def test_the_compiled_responses_are_the_models():
    u = np.array([DIRECTIONS[a] for a in (0, 90, 45)] * 40)
    s = np.linspace(-20, 140, len(u))
    params = np.array([[0.6, 30.0, 70.0, 9.0, 2.0, 4.0], [0.4, 80.0, 10.0, 1.0, -0.5, 25.0]])
    got = responses(params, u, s, 4.0)
    for g in range(2):
        np.testing.assert_allclose(got[:, g], response(params[g:g + 1], u, s, 4.0), rtol=1e-12, atol=1e-15)
    assert got.shape == (len(s), 2) and got.max() > 0.01  # (not a zero model)
    with pytest.raises(AssertionError):  # (the comparison can fail: another width is another model)
        np.testing.assert_allclose(responses(params, u, s, 5.0)[:, 0], response(params[:1], u, s, 4.0))
