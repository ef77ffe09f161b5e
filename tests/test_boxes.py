"""A matte's boxes: compositing by summed-area tables agrees with the texel sum, and version-1 mattes still read."""

import json

import numpy as np
import pytest
import zarr

from envmatte.extract import boxes
from envmatte.extract.matte import EnvironmentMatte, load_matte


def _box_matte(rng, n=16, P=6, R=3, c=1, h=2, w=3):
    idx = np.full((P, c, R, 4), -1, np.int32)
    wgt = np.zeros((P, c, R), np.float32)
    for p in range(P):
        for j in range(R - (p % 2)):  # odd pixels leave a slot unused
            r0, c0 = rng.integers(0, n - 1, 2)
            idx[p, 0, j] = [r0, rng.integers(r0 + 1, n + 1), c0, rng.integers(c0 + 1, n + 1)]
            wgt[p, 0, j] = rng.uniform(0.2, 1.0)
    wgt /= wgt.sum(axis=2, keepdims=True)
    rho = rng.uniform(0.3, 0.9, (h, w, c)).astype(np.float32)
    F = np.full((h, w, c), 0.05, np.float32)
    return EnvironmentMatte(mask=np.ones((h, w), bool), F=F, rho=rho, pixels=np.arange(P), n=n, channels=["mono"],
                            box_index=idx, box_weight=wgt)


def test_boxes_composite_as_their_texels(tmp_path, rng):
    m = _box_matte(rng)
    B = rng.uniform(size=(16, 16))
    # the reference: every box spread over its texels, W B summed texel by texel
    T = m.transport(0).toarray()  # rho W, (h*w, n*n)
    ref = m.F.reshape(-1) + T @ B.ravel()
    np.testing.assert_allclose(m.composite(B).reshape(-1), ref, rtol=1e-5)
    np.testing.assert_allclose(T.sum(axis=1), m.rho.reshape(-1), rtol=1e-5)  # W sums to 1
    back = load_matte(m.save(tmp_path / "m.zarr"))
    np.testing.assert_array_equal(back.box_index, m.box_index)
    np.testing.assert_allclose(back.composite(B), m.composite(B))
    r, c, wt = m.sources(0, 0)
    assert wt.sum() == pytest.approx(float(m.rho[0, 0, 0]), rel=1e-5) and r.min() >= 0 and c.max() < 16


def test_box_centroids_and_cover():
    idx = np.array([[[2, 4, 10, 16], [-1, -1, -1, -1]]], np.int32)  # (P, R, 4): rows 2-3, columns 10-15
    w = np.array([[1.0, 0.0]], np.float32)
    np.testing.assert_allclose(boxes.centroids(idx, w), [[2.5, 12.5]])
    inside = boxes.covers(idx, w, np.zeros(4, int), np.array([2, 3, 4, 2]), np.array([10, 15, 12, 9]))
    assert inside.tolist() == [True, True, False, False]
    S = boxes.summed_area(np.arange(36.0).reshape(6, 6))
    assert boxes.box_sums(S, np.array([1, 3, 2, 5])) == np.arange(36.0).reshape(6, 6)[1:3, 2:5].sum()


def test_a_version_1_matte_still_reads(tmp_path, rng):
    m = _box_matte(rng)
    lines = EnvironmentMatte(mask=m.mask, F=m.F, rho=m.rho, pixels=m.pixels, n=m.n, channels=m.channels,
                             row_index=np.zeros((6, 1, 1), np.int32), row_weight=np.ones((6, 1, 1), np.float32),
                             col_index=np.full((6, 1, 1), 3, np.int32), col_weight=np.ones((6, 1, 1), np.float32))
    path = lines.save(tmp_path / "v1.zarr")
    # what version 1 wrote: no box arrays, version 1
    g = zarr.open_group(str(path), mode="r+")
    for name in ("box_index", "box_weight"):
        del g[name]
    g.attrs["version"] = 1
    old = load_matte(path)
    assert old.box_index.shape == (6, 1, 0, 4)
    B = np.zeros((16, 16))
    B[0, 3] = 1.0
    np.testing.assert_allclose(old.composite(B).reshape(-1), (m.F + m.rho).reshape(-1))  # every pixel sees texel (0, 3)
    g.attrs["version"] = 7
    with pytest.raises(ValueError, match="version 7"):
        load_matte(path)
    assert json.loads((path / "zarr.json").read_text())["attributes"]["format"] == "envmatte-matte"
