"""The frames' floor (``evaluate/ambiguity.py``): alternatives that reproduce the frames, and how far they lie.

Planted marginals through a plan's own row patterns (``extract.coherent.line_patterns``), noise-free. The
reference distances come from ``scipy.stats.wasserstein_distance``, written independently of the module's
cumulative sums; the limits from compressed sensing's non-negative phase transition (a few rows among
``n = 256`` are determined by the plan's frames, a third of the monitor's rows are not).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import wasserstein_distance

from envmatte.acquisition import plan
from envmatte.evaluate.ambiguity import farthest_marginal, pixel_ambiguity
from envmatte.extract.coherent import line_patterns
from envmatte.extract.families import families

N = 256


@pytest.fixture(scope="module")
def patterns():
    p = plan.make_plan(N, 2, 0.1, seed=0)
    entries = [dict(e, index=i) for i, e in enumerate(p.frames)]
    return {a: line_patterns(families(entries)[a], entries)[1] for a in ("row", "col")}


def planted(rng, K, spread=N):
    v = np.zeros(N)
    v[rng.choice(spread, K, replace=False) + (N - spread) // 2] = rng.uniform(0.5, 1.5, K)
    return v


def test_a_sparse_marginal_has_no_other_explanation(patterns, rng):
    B = patterns["row"]
    for _ in range(3):
        truth = planted(rng, 3)
        world, d = farthest_marginal(B, B @ truth, truth)
        assert d < 1e-3
        np.testing.assert_allclose(world / world.sum(), truth / truth.sum(), atol=1e-4)


def test_a_spread_marginal_has_a_far_twin_the_frames_cannot_tell_apart(patterns, rng):
    B = patterns["row"]
    M = B.shape[0]
    assert M < 40  # the plan's row frames at n = 256, sigma 0.1: far fewer than the rows planted below
    truth = planted(rng, 80, spread=160)
    y = B @ truth
    world, d = farthest_marginal(B, y, truth, tol=1e-9 * np.abs(y).max())
    assert (world >= 0).all()
    # the twin reproduces every frame, and so its mass (the solid frame), to the tolerance
    assert np.abs(B @ world - y).max() <= 1.01e-9 * np.abs(y).max() + 1e-12
    ref = wasserstein_distance(np.arange(N), np.arange(N), truth, world)
    assert d == pytest.approx(ref, rel=1e-6)
    assert d > 2.0
    # the twin's light stays near the truth's own rows
    S = np.flatnonzero(truth > 0)
    assert world[: S[0] - 32].sum() == 0 and world[S[-1] + 33:].sum() == 0


def test_the_ascent_goes_past_the_first_program(patterns, rng):
    B = patterns["row"]
    truth = planted(rng, 80, spread=160)
    _, first = farthest_marginal(B, B @ truth, truth, steps=0)
    _, more = farthest_marginal(B, B @ truth, truth, steps=2)
    assert more >= first > 0


def test_both_axes_add_and_an_empty_truth_is_named(patterns, rng):
    truth = {"row": planted(rng, 80, spread=160), "col": planted(rng, 2)}
    y = {a: patterns[a] @ truth[a] for a in truth}
    out = pixel_ambiguity(patterns, y, truth)
    assert out["support"] == 80
    _, d_row = farthest_marginal(patterns["row"], y["row"], truth["row"])
    assert out["w1"] == pytest.approx(d_row, abs=1e-3)  # the two-row column adds nothing
    assert 0 < out["misplaced"] <= 0.5
    with pytest.raises(ValueError, match="light on some line"):
        farthest_marginal(patterns["row"], y["row"], np.zeros(N))
