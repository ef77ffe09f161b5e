"""Chuang et al.'s single-image mode: exact on its own model, refused where the model fails.

The planted acquisitions are composed by Eq. (1) in three channels, each the display primary it is named
after (``acquisition.compose`` with the identity mix); the scene tests use the simulator's colour capture.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import backdrops, compose, plan
from envmatte.acquisition import store as acquisition
from envmatte.errors import AcquisitionError, AssumptionError
from envmatte.extract.chuang_single import decode
from envmatte.extract.pipeline import extract
from envmatte.simulate.pipeline import simulate

from .conftest import tiny

N = 64


def colour_acquisition(path, T_by_channel, F=0.02, width=6):
    """Frames of the single-image plan composed exactly from one transport per channel (primaries red, green,
    blue); the reference sees the monitor straight on."""
    p = plan.make_ramp_plan(N)
    P = T_by_channel[0].shape[0]
    b = compose.group(p.frames, N)
    frames = np.stack([compose.compose(T, np.full(P, F), b, mix=np.eye(3)[c]) for c, T in enumerate(T_by_channel)],
                      axis=1)
    ref_entries = [e for e in p.frames if e["family"] in acquisition.REFERENCE_FAMILIES]
    eye = sp.identity(N * N, format="csr")[:P]
    ref = np.stack([compose.compose(eye, np.zeros(P), compose.group(ref_entries, N))] * 3, axis=1)
    h = P // width
    return acquisition.write_acquisition(path, frames.reshape(h, width, 3, -1), p.frames, N,
                                         channels=("red", "green", "blue"),
                                         reference=ref.reshape(h, width, 3, -1), reference_entries=ref_entries)


def point_transport(texels, rho):
    """One texel per pixel, weight ``rho``."""
    P = len(texels)
    return sp.csr_matrix((rho, (np.arange(P), texels)), shape=(P, N * N))


def test_decode_inverts_the_ramp():
    # the backdrop's colour at every texel, scaled by rho, decodes to that texel's centre and rho
    B = backdrops.colour_ramp(N).reshape(-1, 3)
    rho = np.linspace(0.2, 1.0, len(B))
    r, x, y = decode(rho[:, None] * B)
    tex = np.arange(N * N)
    np.testing.assert_allclose(r, rho, rtol=1e-12)
    np.testing.assert_allclose(x, (tex % N + 0.5) / N, atol=1e-12)
    np.testing.assert_allclose(y, (tex // N + 0.5) / N, atol=1e-12)


def test_planted_points_are_recovered_exactly(tmp_path, rng):
    P = 60
    texels = rng.choice(N * N, P, replace=False)
    rho = rng.uniform(0.3, 0.9, P)
    T = point_transport(texels, rho)
    m = extract(colour_acquisition(tmp_path / "a", [T, T, T]), method="chuang-single", mask="all", progress=False)
    idx = m.box_index[:, :, 0]
    np.testing.assert_array_equal(idx[:, 0, 0], texels // N)  # rows
    np.testing.assert_array_equal(idx[:, 0, 2], texels % N)  # columns
    assert (idx[:, :, 1] == idx[:, :, 0] + 1).all() and (idx[:, :, 3] == idx[:, :, 2] + 1).all()
    # rho from the one image, in every channel (F = 0.02 removed by the black frame)
    np.testing.assert_allclose(m.rho.reshape(P, 3), np.repeat(rho[:, None], 3, axis=1), rtol=1e-5)
    assert m.meta["assumption_failures"]["are tinted (their channels' rho differ)"] == 0


def test_glossy_and_tinted_objects_are_refused(tmp_path, rng):
    P = 60
    # glossy: each pixel averages a 16 x 16 texel patch; the colour gives its mean, the stripes no clear bits
    dense = np.zeros((P, N, N))
    for i in range(P):
        r, c = rng.integers(0, N - 16, 2)
        dense[i, r:r + 16, c:c + 16] = 0.6 / 256
    T = sp.csr_matrix(dense.reshape(P, -1))
    with pytest.raises(AssumptionError, match=r"colourless, purely specular.*glossy"):
        extract(colour_acquisition(tmp_path / "g", [T, T, T]), method="chuang-single", mask="all", progress=False)
    # tinted: points, but the channels attenuate differently (a red glass)
    texels = rng.choice(N * N, P, replace=False)
    Ts = [point_transport(texels, np.full(P, a)) for a in (0.9, 0.5, 0.3)]
    with pytest.raises(AssumptionError, match="tinted"):
        extract(colour_acquisition(tmp_path / "t", Ts), method="chuang-single", mask="all", progress=False)
    # a tolerance of 1 accepts anything: the data are the same, only the refusal goes
    m = extract(tmp_path / "t", method="chuang-single", mask="all", progress=False, tolerance=1.0)
    assert m.meta["assumption_failures"]["are tinted (their channels' rho differ)"] == 1.0


def test_needs_a_colour_capture(tmp_path):
    scene = tiny("sphere", res=16, n=32, spp=4, truth_spp=2)
    out = simulate(scene, tmp_path / "mono", progress=False, plan=plan.make_ramp_plan(32))
    with pytest.raises(AcquisitionError, match=r"one camera channel per display primary.*--channels rgb"):
        extract(out, method="chuang-single", progress=False)
    out = simulate(scene, tmp_path / "plain", progress=False, plan=plan.make_stripe_plan(32))
    with pytest.raises(AcquisitionError, match="family 'ramp'"):
        extract(out, method="chuang-single", progress=False)


def test_scenes_where_the_assumptions_hold_and_fail(tmp_path):
    """sphere (clear glass) passes the check; pie-pan (rough aluminium) is refused.

    Fractions failing the check, measured with this test's settings (64 x 64 px, n = 256, 16 spp, default
    agree = n / 64): sphere 17%, pie-pan 76% (goblet 49%); the default tolerance is 25%.
    """
    kw = dict(res=64, n=256, spp=16, truth_spp=16, channels="rgb")
    sphere = simulate(tiny("sphere", **kw), tmp_path / "s", progress=False, plan=plan.make_ramp_plan(256))
    m = extract(sphere, method="chuang-single", progress=False)
    assert sum(m.meta["assumption_failures"].values()) < 0.25
    assert np.asarray(acquisition.open_acquisition(sphere).frames).shape[2] == 3
    pan = simulate(tiny("pie-pan", **kw), tmp_path / "p", progress=False, plan=plan.make_ramp_plan(256))
    with pytest.raises(AssumptionError, match="glossy"):
        extract(pan, method="chuang-single", progress=False)


def test_single_image_sweep_records_refusals(tmp_path):
    """The shipped sweep's test grid: sphere extracts, pie-pan is refused (an outcome, not an error), and the
    report says so; the Gray-code correspondence runs on both."""
    from pathlib import Path

    from envmatte.cli import main
    from envmatte.evaluate.results import read_results

    sweep = Path(__file__).parents[1] / "sweeps" / "single-image.toml"
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "s"), "--test", "-q"]) == 0
    rows = {(r["scene"], r["method"]): r for r in read_results(tmp_path / "s")}
    assert rows["sphere", "chuang-single"]["status"] == "ok"
    assert rows["pie-pan", "chuang-single"]["status"] == "refused"
    assert "glossy" in rows["pie-pan", "chuang-single"]["reason"]
    assert rows["sphere", "graycode"]["status"] == rows["pie-pan", "graycode"]["status"] == "ok"
    html = (tmp_path / "s" / "index.html").read_text()
    assert "1 refused by their method" in html and "purely specular" in html
