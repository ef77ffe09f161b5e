"""The camera-noise estimate (``extract/noise.py``): from the calibration frames and their references only."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from envmatte.acquisition import devices, plan
from envmatte.acquisition import store as acquisition
from envmatte.errors import AcquisitionError
from envmatte.extract.noise import NoiseModel, backdrop_error, estimate_noise, fit_variance
from envmatte.extract.params import sensor_model


def _noisy_capture(path, shot, read, rng, h=40, w=40, n=32, covered=0.3):
    """Calibration frames of a scene where the object covers the top ``covered`` of the image (its frames there
    differ from the references by a dimming), with Poisson-Gaussian noise ``var = shot x + read`` on every capture."""
    entries = plan.calibration_frames(n)
    ref_entries = [dict(e) for e in entries]
    # every pixel sees one backdrop texel straight on: its column's texel of each backdrop, brightness 0.8
    tex = [plan.image(e, n)[np.arange(h) * n // h][:, np.arange(w) * n // w] for e in entries]
    clean = 0.05 + 0.8 * np.stack(tex, axis=-1)[:, :, None, :]
    obj = clean.copy()
    obj[: int(covered * h)] *= 0.4  # the object dims what it covers

    def noisy(x):
        return (x + rng.standard_normal(x.shape) * np.sqrt(shot * x + read)).astype(np.float32)

    return acquisition.write_acquisition(path, noisy(obj), entries, n, reference=noisy(clean),
                                         reference_entries=ref_entries)


@pytest.mark.parametrize(("shot", "read"), [(0.0009, 0.0), (0.0001, 1e-5), (0.0, 4e-4)])
def test_estimate_is_within_20_percent_of_the_planted_noise(tmp_path, rng, shot, read):
    acq = acquisition.open_acquisition(_noisy_capture(tmp_path / "a", shot, read, rng))
    fg = np.zeros((40, 40), bool)
    fg[:14] = True  # the covered rows (and a margin): the estimate must not use them
    m = estimate_noise(acq, fg)
    true = NoiseModel(shot, read, "given")
    for x in (0.05, 0.45, 0.85):  # black, mid, white
        assert m.std(x) == pytest.approx(true.std(x), rel=0.2), x
    # the 26 rows below the mask less its 3-pixel margin, less the few pixels clipped as outliers
    assert m.source == "estimated" and 0.9 * 40 * 23 <= m.pixels <= 40 * 23


def test_estimate_ignores_pixels_the_mask_missed(tmp_path, rng):
    # a mask that leaves 2 covered rows out: their differences are dimming, not noise; the median discards them
    acq = acquisition.open_acquisition(_noisy_capture(tmp_path / "a", 0.0009, 0.0, rng))
    fg = np.zeros((40, 40), bool)
    fg[:10] = True
    assert estimate_noise(acq, fg).std(0.45) == pytest.approx(0.03 * np.sqrt(0.45), rel=0.2)


def test_fit_variance_recovers_a_line(rng):
    x = rng.uniform(0, 1, 200_000)
    z = rng.standard_normal(x.size) * np.sqrt(0.002 * x + 0.0001)
    shot, read = fit_variance(x, z**2)
    assert shot == pytest.approx(0.002, rel=0.05) and read == pytest.approx(0.0001, rel=0.1)


def test_sensor_tables_and_numbers(tmp_path, rng):
    s = {**devices.noise_sensor(0.02, {"shot_noise": False, "full_well": 20000.0, "read_noise": 0.0,
                                       "exposure": 1.0, "bits": 0, "saturate": False, "seed": 0}),
         "read_noise": 30.0}
    m = NoiseModel.from_sensor(s)
    for x in (0.0, 0.3, 1.0):
        assert m.std(x) == pytest.approx(devices.noise_std(x, s), rel=1e-9)
    acq = acquisition.open_acquisition(_noisy_capture(tmp_path / "a", 0.0, 0.0, rng))
    assert sensor_model(acq, 0.01).std(0.7) == pytest.approx(0.01)
    assert sensor_model(acq, None) is None
    # every pixel "object" (mask='all', the caller's choice): nothing to estimate from, no stop (never a
    # made-up level), and nothing to warn of
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = sensor_model(acq, "estimate", np.ones((40, 40), bool))
    assert m.silent and m.source.startswith("none")
    # a mask that leaves too little background by surprise: said, and no stop
    fg = np.ones((40, 40), bool)
    fg[:10, :10] = False
    with pytest.warns(UserWarning, match="no camera noise estimate.*at least 200 pixels"):
        assert sensor_model(acq, "estimate", fg).silent
    with pytest.raises(AcquisitionError, match="at least 200 pixels"):
        estimate_noise(acq, np.ones((40, 40), bool))


def test_the_backdrops_quantisation_error():
    """8-bit codes of a cosine pre-compensated for gamma 2.2, against the linearised rounding: a code's error
    is uniform over half a step either way, scaled by the transfer's slope ``dp/dc = gamma p^(1 - 1/gamma)``, so
    ``rms = sqrt(E[slope^2] / 12) / 255`` over the cosine's values (0.0017); uncompensated codes round the
    value itself (``1 / (255 sqrt 12)``); an unquantised display and black/white frames have none."""
    n = 256
    p = plan.make_plan(n, 2, 0.2, seed=0)
    man = {"n": n, "frames": p.frames, "display": {"gamma": 2.2, "bits": 8, "precompensated": True}}
    v = 0.5 * (1 + np.cos(np.linspace(0, np.pi, 100001)))
    expect = np.sqrt(np.mean((2.2 * v ** (1 - 1 / 2.2)) ** 2) / 12) / 255
    assert backdrop_error(man) == pytest.approx(expect, rel=0.05)
    assert backdrop_error({**man, "display": {"gamma": 2.2, "bits": 16, "precompensated": True}}) == pytest.approx(
        expect / 257, rel=0.1)
    assert backdrop_error({**man, "display": {"gamma": None, "bits": 8, "precompensated": False}}) == pytest.approx(
        1 / (255 * np.sqrt(12)), rel=0.05)
    # the simulator's display table (its own key) and its default: no quantisation
    assert backdrop_error({**man, "display": {"gamma": 1.0, "bits": 0, "black_level": 0.0, "precompensate": False}}) == 0
    assert backdrop_error({**man, "frames": plan.calibration_frames(n)}) == 0
    m = NoiseModel(0.0, 1e-6, "given", pattern=0.002)
    assert m.std(0.5, rho=0.5) == pytest.approx(np.sqrt(1e-6 + 1e-6)) and not NoiseModel(0, 0, "x").std(0.3)
