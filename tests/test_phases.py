"""Phase settings obey the three rules of Section 4.3.3."""

import numpy as np
import pytest

from envmatte.acquisition import phases


@pytest.mark.parametrize("k", [2, 4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drawn_settings_obey_the_rules(k, seed):
    s = phases.draw_phase_settings(k, np.random.default_rng(seed))
    assert s.shape == (k // 2, k)
    assert set(np.unique(s)) <= set(phases.DEGREES.tolist())
    for row in s:
        assert len(set(row)) == k  # rule 2
        assert np.all(np.abs(np.diff(np.cos(np.deg2rad(row)))) > 0.5)  # rule 3
    Q = phases.phase_matrix(s)
    assert Q.shape == (k, k)
    assert abs(np.linalg.det(Q)) > 1e-6  # rule 1
    phases.check_phase_settings(s, k)


def test_phase_matrix_layout_eq7():
    Q = phases.phase_matrix([[0.0, 90.0]])
    np.testing.assert_allclose(Q, [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)


@pytest.mark.parametrize("settings,rule", [
    ([[0.0, 0.0]], "rule 2"),
    ([[0.0, 20.0]], "rule 3"),
    ([[0.0, 180.0]], "rule 1"),  # cos differ by 2, but sin both 0: Q singular
    ([[0.0, 120.0, 0.0, 120.0], [0.0, 120.0, 0.0, 120.0]], "rule 2"),
    ([[0.0, 120.0, 240.0, 0.0]], "phase settings of"),
])
def test_violations_are_named(settings, rule):
    with pytest.raises(ValueError, match=rule):
        phases.check_phase_settings(settings, len(settings[0]))


def test_repeated_settings_make_q_singular():
    # two identical settings give duplicate rows in Q
    row = [0.0, 120.0, 20.0, 180.0]
    with pytest.raises(ValueError, match="rule 1"):
        phases.check_phase_settings([row, row], 4)


def test_k1_has_one_zero_phase():
    assert phases.draw_phase_settings(1, np.random.default_rng(0)).tolist() == [[0.0]]
    assert phases.n_settings(1) == 1 and phases.n_settings(8) == 4


def test_impossible_k_reports_failure():
    with pytest.raises(ValueError, match="distinct phases"):
        phases.draw_phase_settings(20, np.random.default_rng(0))
    # 16 distinct degrees out of 18 with every neighbour step > 0.5 in cosine: (almost) never
    with pytest.raises(RuntimeError, match="no valid phase settings"):
        phases.draw_phase_settings(16, np.random.default_rng(0), max_tries=50)


# Over seeds 0-99 the best of 64 candidates has cond Q at most 1.19 (k = 2), 2.66 (k = 4) and 8.77 (k = 8)
# (medians 1.19 / 1.77 / 5.67), where the paper's single draws have medians 1.73 / 9.1 / 22 and maxima
# 5.7 / 268 / 807 (draw_phase_settings with candidates 64 and 1, seeds 0-99): the bounds sit just above.
@pytest.mark.parametrize("k,bound", [(2, 1.25), (4, 3.0), (8, 9.0)])
def test_best_conditioned_of_the_candidates_is_kept(k, bound):
    conds = []
    for seed in range(5):
        s = phases.draw_phase_settings(k, np.random.default_rng(seed))
        conds.append(np.linalg.cond(phases.phase_matrix(s)))
        single = phases.draw_phase_settings(k, np.random.default_rng(seed), candidates=1)
        # the first valid draw is one of the candidates: keeping the best is never worse
        assert conds[-1] <= np.linalg.cond(phases.phase_matrix(single)) + 1e-9
    assert max(conds) < bound
    with pytest.raises(ValueError, match="candidates"):
        phases.draw_phase_settings(k, np.random.default_rng(0), candidates=0)


def test_a_plans_remembered_draw_is_the_draw():
    # acquisition.plan.drawn_phase_settings remembers each (k, seed, candidates): the same settings as drawing
    # them on the seed's stream, the second plan's too, and a plan's arrays are its own (not the cache's)
    from envmatte.acquisition import plan, seeds

    for k, seed in ((2, 0), (4, 7), (8, 3)):
        fresh = phases.draw_phase_settings(k, np.random.default_rng(seeds.derive(seed, "phases")))
        a, b = (plan.make_plan(64, k, 0.2, seed) for _ in range(2))
        got = [[e["phases_deg"] for e in p.frames if e["family"] == "frequency" and e["axis"] == "row"
                and e["t"] == p.frames[-1]["t"]] for p in (a, b)]
        assert got[0] == got[1] == fresh.tolist()
        a.frames[-1]["phases_deg"][0] = -1.0
        assert plan.make_plan(64, k, 0.2, seed).frames[-1]["phases_deg"] == fresh.tolist()[-1]
