"""Backdrop formulas against hand-computed values (Eq. (2), Eq. (5), Section 5)."""

import numpy as np
import pytest

from envmatte.acquisition import backdrops


def test_frequencies_start_at_eleven_and_repeat_per_region():
    # n = 8, k = 2: rows 0..3 region 0, rows 4..7 region 1, f = 11..14 in each (Section 5's shift)
    assert backdrops.frequencies(8, 2).tolist() == [11, 12, 13, 14, 11, 12, 13, 14]
    assert backdrops.regions(8, 2).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert backdrops.frequencies(6, 1).tolist() == [11, 12, 13, 14, 15, 16]


def test_period_is_twice_fmax_plus_offset():
    # f_max = 10 + n/k = 522 for n = 1024, k = 2, so N = 2 * 522 + 11
    assert backdrops.period(1024, 2) == 1055
    assert backdrops.period(1024, 1, o=15) == 2 * 1034 + 15


def test_frequency_table_hand_values():
    # n = 4, k = 2, phases (0, 90) deg, N = 30: row 0 has f = 11, row 2 has f = 11 and phase 90
    N = 30
    table = backdrops.frequency_table(4, 2, [0.0, 90.0], [0, 1, 7], N)
    assert table.shape == (4, 3)
    assert table[0, 0] == pytest.approx(1.0)  # cos 0 = 1 -> (1 + 1) / 2
    assert table[2, 0] == pytest.approx(0.5)  # cos 90 = 0
    assert table[0, 1] == pytest.approx(0.5 * (np.cos(2 * np.pi * 11 / 30) + 1))
    assert table[3, 2] == pytest.approx(0.5 * (np.cos(2 * np.pi * 12 * 7 / 30 + np.pi / 2) + 1))
    assert table.min() >= 0 and table.max() <= 1


def test_frequency_table_rejects_wrong_phase_count():
    with pytest.raises(ValueError, match="one phase per region"):
        backdrops.frequency_table(8, 2, [0.0], [0], 30)


@pytest.mark.parametrize("n,k,match", [(8, 3, "1 or even"), (10, 4, "divide"), (8, 0, "positive"), (0, 1, "positive")])
def test_impossible_regions_are_rejected(n, k, match):
    with pytest.raises(ValueError, match=match):
        backdrops.check_regions(n, k)


def test_checkerboard_values():
    c = backdrops.checkerboard(4, 2)
    assert c.tolist() == [[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1]]
    # a one-pixel offset moves the square boundaries: i = (0, 1, 1, 2)
    assert backdrops.checkerboard(4, 2, offset=1).tolist() == [[1, 0, 0, 1], [0, 1, 1, 0], [0, 1, 1, 0], [1, 0, 0, 1]]
    with pytest.raises(ValueError, match="square size"):
        backdrops.checkerboard(4, 0)


def test_stripes_are_a_gray_code():
    n = 64
    L = backdrops.stripe_levels(n)
    assert L == 6 and backdrops.stripe_levels(1024) == backdrops.STRIPE_LEVELS == 10
    codes = np.stack([backdrops.stripe_profile(n, lv) for lv in range(1, L + 1)], axis=1)
    # every monitor pixel gets its own code, and neighbours differ in exactly one stripe level
    assert len({tuple(c) for c in codes}) == n
    assert np.all(np.abs(np.diff(codes, axis=0)).sum(axis=1) == 1)
    # level 1 is the coarsest: two halves
    assert codes[:, 0].tolist() == [0] * 32 + [1] * 32


def test_expand_orientation():
    v = np.arange(3.0)
    assert backdrops.expand(v, "row")[:, 0].tolist() == [0, 1, 2]
    assert backdrops.expand(v, "col")[0].tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="axis"):
        backdrops.expand(v, "diag")


@pytest.mark.parametrize("angle,line", [(0, lambda r, c: r), (90, lambda r, c: c), (45, lambda r, c: (r + c) / np.sqrt(2)),
                                        (135, lambda r, c: (r - c) / np.sqrt(2))])
def test_swept_gaussian_stripes(angle, line):
    # Chuang et al.'s stripe: exp(-(d - s)^2 / 2 w^2) with d the texel's distance along the sweep direction
    from envmatte.acquisition import plan

    n, s, w = 16, 4.2, 1.5
    img = plan.image({"family": "sweep", "angle": angle, "position": s, "width": w}, n)
    r, c = np.indices((n, n))
    np.testing.assert_allclose(img, np.exp(-((line(r, c) - s) ** 2) / (2 * w**2)), atol=1e-12)
    lo, hi = backdrops.sweep_range(n, angle)
    assert lo == pytest.approx(line(r, c).min()) and hi == pytest.approx(line(r, c).max())
    p = plan.make_sweep_plan(n, angles=(angle,), width=w, step=1.0)
    assert p.m == len(np.arange(lo - 3 * w, hi + 3 * w + 1e-9, 1.0))
