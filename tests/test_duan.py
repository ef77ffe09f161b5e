"""Duan et al.'s spatial-domain compressive matting: exact on its own model, near its block ceiling on scenes."""

import numpy as np
import pytest

from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import composite_errors
from envmatte.evaluate.oracle import block_oracle_matte
from envmatte.extract.methods import get_method
from envmatte.extract.pipeline import extract

from .conftest import planted_acquisition, planted_block_acquisition, tiny


def test_its_own_model_is_recovered_exactly(tmp_path, rng):
    # every pixel's light on 1-3 adjacent whole fine blocks, frames composed exactly: noise-free, the coarse and
    # fine fits must reach AdaDGS's tolerance (relative residual 1e-5), so every weight to about that
    path, truth = planted_block_acquisition(tmp_path / "a", n=32, coarse=4, fine=4, coarse_images=16, fine_images=64)
    m = extract(path, method="duan", mask="all", progress=False, threshold=0.0)
    B = rng.uniform(size=(32, 32))
    ref = truth["F"] + truth["T"] @ B.ravel()
    np.testing.assert_allclose(m.composite(B).reshape(-1), ref, atol=1e-5)
    s = 32 // 16
    for p, planted in enumerate(truth["blocks"]):
        got = {(int(b[0]) // s, int(b[2]) // s): float(w) for b, w in zip(m.box_index[p, 0], m.box_weight[p, 0],
                                                                        strict=True) if b[0] >= 0}
        assert got == pytest.approx({(r, c): w for r, c, w in planted}, abs=1e-4), (p, got, planted)
    assert m.meta["m"] == 16 + 64 and not m.low_confidence.any()


def test_noise_stops_the_fit_at_the_noise(tmp_path):
    # with camera noise (std 0.01, read noise of that size) the model no longer holds exactly: told the noise,
    # DGS stops where it alone is left, so without a threshold it keeps fewer blocks (measured: 2.9 against 4.0
    # per pixel) at no cost in accuracy
    path, truth = planted_block_acquisition(tmp_path / "a", n=32, coarse=4, fine=4, coarse_images=16,
                                            fine_images=64, noise=0.01)
    sensor = {"shot_noise": False, "full_well": 20000.0, "read_noise": 0.01 * 20000.0, "exposure": 1.0, "bits": 0,
              "saturate": False, "seed": 0}
    aware = extract(path, method="duan", mask="all", progress=False, noise_model=sensor, threshold=0.0)
    plain = extract(path, method="duan", mask="all", progress=False, noise_model=None, threshold=0.0)
    used = lambda m: (m.box_weight[:, 0] > 0).sum(axis=1).mean()  # noqa: E731
    assert used(aware) < used(plain)  # fewer spurious blocks fitted to noise
    B = np.random.default_rng(3).uniform(size=(32, 32))
    ref = truth["F"] + truth["T"] @ B.ravel()
    err = lambda m: np.mean((m.composite(B).reshape(-1) - ref) ** 2)  # noqa: E731
    assert err(aware) < 1.2 * err(plain)


def test_it_needs_its_block_frames(tmp_path):
    path, _ = planted_acquisition(tmp_path / "a", n=32, k=2, sigma=0.5)
    with pytest.raises(AcquisitionError, match="method 'duan' needs coarse block frames"):
        extract(path, method="duan", mask="all", progress=False)
    with pytest.raises(ValueError, match="does not tile an n = 48 monitor"):
        get_method("duan").make_plan(48, 0, coarse=16, fine=8)


@pytest.mark.parametrize("name,ratio", [("sphere", 1.3), ("goblet-on-pan", 1.7)])
def test_scenes_come_near_the_block_ceiling(tmp_path, name, ratio):
    # 48 px, n = 64, an 8 x 8 coarse grid refined to 32 x 32 (2-texel blocks), 40 + 300 patterns (the paper's
    # counts). Against the block oracle (the true transport averaged over the fine blocks: what perfect block
    # weights composite), seeds 0-1 gave 1.05 / 1.06 (sphere) and 1.43 / 1.46 (goblet-on-pan: the pan's broad
    # glossy lobe spreads over more coarse blocks than the 4 refined); a block method cannot beat the ceiling
    # except by noise
    from envmatte.simulate.pipeline import simulate

    scene = tiny(name, res=48, n=64, spp=16, truth_spp=32)
    plan = get_method("duan").make_plan(64, 0, coarse=8, fine=4)
    a = open_acquisition(simulate(scene, tmp_path / name, progress=False, plan=plan))
    mask = a.truth["mask"][:]
    m = extract(a, method="duan", progress=False)
    mse = float(np.mean(composite_errors(m, a, mask)))
    ceiling = float(np.mean(composite_errors(block_oracle_matte(a, 32), a, mask)))
    assert 0.95 * ceiling < mse < ratio * ceiling, (mse, ceiling)
