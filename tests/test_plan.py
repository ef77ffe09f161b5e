"""The acquisition plan: frame counts from sigma, frame ids, validation."""

import numpy as np
import pytest

from envmatte.acquisition import plan


@pytest.mark.parametrize("n,k,sigma", [(64, 1, 0.1), (64, 2, 0.25), (64, 4, 0.5), (128, 8, 0.3), (32, 2, 1.0)])
def test_sigma_sets_the_number_of_frames(n, k, sigma):
    p = plan.make_plan(n, k, sigma, seed=3)
    S = max(1, k // 2)
    # m = 2 families x S settings x M frames, sigma = m / 2n (Section 5.1)
    assert p.M == round(sigma * n / S)
    assert p.m == 2 * S * p.M
    assert p.sigma == pytest.approx(p.m / (2 * n))
    assert abs(p.sigma - sigma) <= S / (2 * n)
    assert len(np.unique(p.omega)) == p.M and p.omega.min() >= 0 and p.omega.max() < p.N
    freq = [f for f in p.frames if f["family"] == "frequency"]
    assert {(f["axis"], f["phase_setting"]) for f in freq} == {(a, q) for a in ("row", "col") for q in range(S)}
    assert all(f["N"] == p.N and f["k"] == k for f in freq)


def test_plan_is_deterministic_per_seed():
    a, b, c = plan.make_plan(64, 2, 0.2, seed=5), plan.make_plan(64, 2, 0.2, seed=5), plan.make_plan(64, 2, 0.2, seed=6)
    assert a.frames == b.frames
    assert a.omega.tolist() != c.omega.tolist()


def test_full_sampling_takes_every_frame():
    N = 2 * (10 + 16) + 11  # n = 32, k = 2
    p = plan.make_plan(32, 2, sigma=N / 32)
    assert p.N == N and p.M == N and p.omega.tolist() == list(range(N))


def test_mask_and_calibration_frames_come_first():
    p = plan.make_plan(1024, 2, 0.1)
    fams = [f["family"] for f in p.frames]
    assert fams[:2] == ["black", "solid"]
    assert fams.count("stripes") == 20  # Zongker et al.'s 20 coarse-to-fine backdrops


@pytest.mark.parametrize("kw,match", [
    ({"sigma": 0.0}, "positive"),
    ({"sigma": float("nan")}, "positive"),
    ({"sigma": 0.001}, "no frames"),
    ({"sigma": 50.0}, "sigma <="),
    ({"k": 3}, "1 or even"),
    ({"k": 6}, "divide"),
    ({"o": 3}, "offset o"),
])
def test_impossible_settings_are_rejected(kw, match):
    args = {"n": 64, "k": 2, "sigma": 0.1, **kw}
    with pytest.raises(ValueError, match=match):
        plan.make_plan(**args)


def test_given_phase_settings_are_checked():
    with pytest.raises(ValueError, match="rule 3"):
        plan.make_plan(64, 2, 0.1, phase_settings=[[0.0, 20.0]])
    p = plan.make_plan(64, 2, 0.1, phase_settings=[[0.0, 120.0]])
    assert p.frames[-1]["phases_deg"] == [0.0, 120.0]


def test_frame_images_match_profiles():
    p = plan.make_plan(16, 2, 0.5, seed=1)
    e = next(f for f in p.frames if f["family"] == "frequency" and f["axis"] == "col")
    img = plan.image(e, 16)
    assert np.allclose(img, img[0:1, :])  # column patterns vary along columns only
    with pytest.raises(ValueError, match="unknown backdrop family"):
        plan.profile({"family": "plaid"}, 16)


def test_phase_draw_and_frame_ids_are_separate_streams():
    # changing how the phases are drawn must not move the frame ids (issue 11); the seed moves both
    a = plan.make_plan(256, k=4, sigma=0.2, seed=3, phase_candidates=1)
    b = plan.make_plan(256, k=4, sigma=0.2, seed=3, phase_candidates=64)
    c = plan.make_plan(256, k=4, sigma=0.2, seed=4, phase_candidates=64)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert not np.array_equal(a.phase_settings, b.phase_settings)
    assert not np.array_equal(b.omega, c.omega)
