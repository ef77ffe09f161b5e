"""Metrics against ground truth: the oracle is exact where it must be, and the CLI speaks JSON."""

import json

import numpy as np
import pytest

from envmatte import cli
from envmatte.acquisition import store as acq
from envmatte.evaluate.metrics import evaluate, mask_iou, psnr
from envmatte.evaluate.oracle import oracle_matte
from envmatte.extract.pipeline import extract
from envmatte.simulate.pipeline import simulate
from tests.conftest import plan_of, planted_acquisition, tiny


@pytest.fixture(scope="module")
def scene_acq(tmp_path_factory):
    out = tmp_path_factory.mktemp("m") / "sphere"
    scene = tiny("sphere", res=32, n=64, spp=8, truth_spp=8)
    simulate(scene, out, plan=plan_of(scene, k=2, sigma=0.5), progress=False)
    return acq.open_acquisition(out)


def test_oracle_scores_as_its_own_floor(scene_acq):
    o = oracle_matte(scene_acq, threshold=0.0)
    r = evaluate(o, scene_acq)
    assert r["mse"] == pytest.approx(r["oracle_mse"])
    # the marginals' centroids are the transport's centroid, and all its weight is covered
    assert r["source_error_px"] < 1e-6
    assert r["support_coverage"] == pytest.approx(1.0)
    assert r["mask_iou"] == 1.0 and r["rho_error"] < 1e-6


def test_extracted_matte_metrics(scene_acq, tmp_path):
    m = extract(scene_acq, progress=False)
    r = evaluate(m, scene_acq)
    # this fixture's truth is rendered at 8 spp: its own noise floor (0.019-0.020 for seeds 0-3) dominates.
    # Seeds 0-3 gave MSE 0.024-0.030 against the thresholded oracle's 0.029-0.036 (ratio 0.83-0.92): a
    # method as good as its model's ceiling scores at most the oracle, plus a quarter for the draw
    assert 0 < r["mse"] < 1.25 * r["oracle_threshold_mse"], r
    assert r["psnr"] == pytest.approx(psnr(r["mse"]))
    assert r["oracle_mse"] <= r["oracle_threshold_mse"] + 1e-9  # thresholding only removes light
    assert r["m"] == scene_acq.manifest["plan"]["m"] and r["acquisition_minutes"] == pytest.approx(r["m"] / 120)
    assert r["extract_seconds"] > 0 and 0 <= r["support_coverage"] <= 1
    m.save(tmp_path / "m.zarr")
    assert cli.main(["evaluate", str(tmp_path / "m.zarr"), str(scene_acq.path), "--json"]) == 0
    # the run's pictures from the per-pixel values the metrics computed (a sweep's scoring) are the pictures
    # computed afresh, and asking for them changes no metric
    from envmatte.evaluate.images import run_images

    maps = {}
    again = evaluate(m, scene_acq, maps=maps)
    assert json.dumps(again, sort_keys=True) == json.dumps(r, sort_keys=True)
    assert {"source_error_map", "transport_w1_map", "ghost_map"} <= set(maps)
    assert run_images(m, scene_acq, maps=maps) == run_images(m, scene_acq)


def test_cli_json_keys(scene_acq, tmp_path, capsys):
    extract(scene_acq, progress=False).save(tmp_path / "m.zarr")
    assert cli.main(["evaluate", str(tmp_path / "m.zarr"), str(scene_acq.path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("mse", "psnr", "mask_iou", "m", "sigma", "extract_seconds"):
        assert key in out
    # the text form: one line per metric, the same numbers, lists (channel names too) comma-separated
    assert cli.main(["evaluate", str(tmp_path / "m.zarr"), str(scene_acq.path), "--no-oracle"]) == 0
    lines = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
    assert float(lines["mse"]) == pytest.approx(out["mse"], rel=1e-5) and lines["channels"].strip() == "mono"


def test_metrics_need_ground_truth(tmp_path):
    path, _ = planted_acquisition(tmp_path / "a", n=32, k=2, sigma=0.5, h=2, w=2)
    m = extract(path, mask="all", progress=False)
    with pytest.raises(acq.AcquisitionError, match="no ground truth"):
        evaluate(m, path)


def test_mask_iou_and_psnr():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0
    assert psnr(0.01) == pytest.approx(20.0) and psnr(0.0) == float("inf")


def test_cell_oracle_holds_the_true_mass_of_every_cell_and_the_true_marginals(scene_acq):
    from envmatte.evaluate.oracle import cell_oracle_matte

    fg = scene_acq.truth["mask"][:]
    sep = oracle_matte(scene_acq, threshold=0.0)
    assert np.abs(cell_oracle_matte(scene_acq, 1).composite(np.eye(64)) - sep.composite(np.eye(64))).max() < 1e-5
    m = cell_oracle_matte(scene_acq, 3)
    n, P = m.n, len(m.pixels)
    W = m.transport(0).toarray()[m.pixels].reshape(P, n, n)
    T = scene_acq.transport(0).toarray()[m.pixels].reshape(P, n, n)
    np.testing.assert_allclose(W.sum(axis=2), T.sum(axis=2), atol=1e-5)  # the row marginals kept
    np.testing.assert_allclose(W.sum(axis=1), T.sum(axis=1), atol=1e-5)
    cut = 0
    for p in range(P):  # each cell's mass: the truth's
        ok = (m.row_index[p, 0] >= 0) & (m.row_cell[p, 0] >= 0)
        seg_r = np.full(n, -1)
        seg_r[m.row_index[p, 0, ok]] = m.row_cell[p, 0, ok]
        ok = (m.col_index[p, 0] >= 0) & (m.col_cell[p, 0] >= 0)
        seg_c = np.full(n, -1)
        seg_c[m.col_index[p, 0, ok]] = m.col_cell[p, 0, ok]
        for a in range(3):
            for b in range(3):
                cell = np.ix_(seg_r == a, seg_c == b)
                assert W[p][cell].sum() == pytest.approx(T[p][cell].sum(), abs=1e-5)
        cut += len(set(seg_r[seg_r >= 0])) > 1
    assert cut > P // 2  # most pixels really have several segments
    # closer to the capture's own composite than the product, on the truth's checkerboards
    from envmatte.evaluate.separability import _capture_composites

    for B, exact in _capture_composites(scene_acq):
        e_cells = float(((m.composite(B) - exact) ** 2)[fg].mean())
        e_sep = float(((sep.composite(B) - exact) ** 2)[fg].mean())
        assert e_cells < e_sep
