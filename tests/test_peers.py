"""Peers & Dutre's importance queue: wavelets in order of importance, within the budget, down to single texels."""

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import plan
from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import composite_errors
from envmatte.evaluate.oracle import block_oracle_matte
from envmatte.extract.methods import get_method
from envmatte.extract.peers_queue import ROUNDS, refine
from envmatte.extract.pipeline import extract
from envmatte.extract.stream import compute_mask
from envmatte.simulate.adaptive import MAX_ROUNDS, capture

from .conftest import composed_acquisition, tiny

KINDS = ("h", "v", "d")


def wavelet(lv, r, c, k):
    return {"family": "haar", "level": lv, "row": r, "col": c, "kind": k}


def cell_wavelets(lv, r, c):
    return [wavelet(lv, r, c, k) for k in KINDS]


def feedback_loop(tmp_path, first, n, T, F, rounds=MAX_ROUNDS):
    """The simulator's loop with an exact camera: compose every round's frames from ``T``, ask ``refine``."""
    entries = first.frames
    for r in range(rounds):
        path = composed_acquisition(tmp_path / f"round{r}", entries, n, T, F, plan=first.params())
        more = refine(open_acquisition(path))
        if not more:
            return path, entries, r
        entries = entries + more
    return path, entries, rounds


def texel_transport(P, n, texels, rho):
    """``T`` with pixel ``i``'s light ``rho[i]`` all on texel ``texels[i]`` (flat index)."""
    return sp.csr_matrix((rho, (np.arange(P), texels)), shape=(P, n * n))


def test_the_queue_shows_the_most_important_wavelets_first(tmp_path, rng):
    # recorded so far: the first round, every level-1 wavelet and the level-2 ones under cell (1, 0, 0);
    # the candidates are then level-2 wavelets (parents on level 1) and level-3 ones (parents on level 2),
    # so both the order within a level and Eq. (5)'s weighting across levels decide the next round
    n, P = 32, 24
    T = np.zeros((P, n, n))
    for i in range(P):  # 1-3 blobs of 2 x 2 texels, a third of the pixels in each quarter but the bottom right
        for _ in range(rng.integers(1, 4)):
            r, c = rng.integers(0, n // 4, 2) * 2 + (n // 2) * np.array([i % 3 == 1, i % 3 == 2])
            T[i, r:r + 2, c:c + 2] += rng.uniform(0.2, 1.0)
    T = sp.csr_matrix(T.reshape(P, -1) / T.reshape(P, -1).sum(1, keepdims=True) * rng.uniform(0.4, 0.9, P)[:, None])
    shown = [wavelet(0, 0, 0, k) for k in KINDS] + [w for r in (0, 1) for c in (0, 1) for w in cell_wavelets(1, r, c)]
    shown += [w for r in (0, 1) for c in (0, 1) for w in cell_wavelets(2, r, c)]
    # budget 318 at n = 32 allows 318 * log2(32) / 10 = 159 images, 144 after the first round's 15: 6 a round
    per_round = -(-(159 - 15) // ROUNDS)
    assert per_round == 6
    tops = {}
    for s in (0.0, 1.0):
        first = plan.make_haar_plan(n, budget=318, s=s)
        entries = first.frames[:-3] + shown
        path = composed_acquisition(tmp_path / f"s{s}", entries, n, T, np.full(P, 0.02), plan=first.params())
        acq = open_acquisition(path)
        assert compute_mask(acq).all()  # every planted pixel is the object's: the importance sums over all
        # the reference importance, from the planted transport itself: Eq. (5)'s weight 2^((1 - s) level) times
        # the L2 norm over the pixels of <T, psi>, psi = 2 (the backdrop shown) - 1
        imp = {}
        for e in shown:
            psi = 2 * plan.image(e, n).ravel() - 1
            imp[(e["level"], e["row"], e["col"], e["kind"])] = 2.0 ** ((1 - s) * e["level"]) * np.linalg.norm(T @ psi)
        # the error tree: a recorded wavelet's children are the wavelets of its cell's four quadrants
        cand = {}
        for (lv, r, c, _), value in imp.items():
            for dr in (0, 1):
                for dc in (0, 1):
                    for k in KINDS:
                        child = (lv + 1, 2 * r + dr, 2 * c + dc, k)
                        if child not in imp and value > 0.02:
                            cand[child] = max(cand.get(child, 0.0), value)
        order = sorted(cand, key=lambda w: (-cand[w], w[0], w[1], w[2], KINDS.index(w[3])))
        assert not any(w[0] == 2 and w[1] >= 2 and w[2] >= 2 for w in cand)  # the dark quarter: no child
        want = [wavelet(*w) for w in order[:per_round]]
        assert refine(acq) == want
        raster = [wavelet(*w) for w in sorted(cand, key=lambda w: (w[0], w[1], w[2], KINDS.index(w[3])))]
        assert want != raster[:per_round]  # the test tells importance order from mere position
        tops[s] = want
    # s = 0 puts the level-2 photographs' children first, s = 1 the level-1 ones' (computed above, not assumed)
    assert {w["level"] for w in tops[0.0]} == {3} and {w["level"] for w in tops[1.0]} == {2}


def test_a_single_texel_is_found_at_texel_depth(tmp_path, rng):
    # each pixel's light all on one texel (a mirror): every cell on its path answers +-rho in all three
    # wavelets, every other cell 0, so the queue follows the texels alone down to the 2-texel cells of level
    # log2(32) - 1 = 4, whose quadrants are single texels, and records 12 wavelets below each lit cell
    n, P = 32, 6
    texels = rng.choice(n * n, P, replace=False)
    rho = rng.uniform(0.4, 0.9, P)
    T = texel_transport(P, n, texels, rho)
    path, entries, rounds = feedback_loop(tmp_path, plan.make_haar_plan(n), n, T, np.full(P, 0.02))
    haar = [(e["level"], e["row"], e["col"]) for e in entries if e["family"] == "haar"]
    lit = {(lv, int(t // n) >> (5 - lv), int(t % n) >> (5 - lv)) for t in texels for lv in range(4)}
    assert len(haar) == 3 + 12 * len(lit)  # of the full basis's 1023: unlit cells get no children
    assert {(4, int(t // n) >> 1, int(t % n) >> 1) for t in texels} <= set(haar)
    m = extract(path, method="peers", mask="all", progress=False)
    assert m.meta["levels"] == 5
    rows, cols = texels // n, texels % n
    np.testing.assert_array_equal(m.box_index[:, 0, 0], np.stack([rows, rows + 1, cols, cols + 1], axis=1))
    np.testing.assert_allclose(m.box_weight[:, 0, 0], 1.0, atol=1e-6)  # all its light on that one texel
    B = rng.uniform(size=(n, n))
    np.testing.assert_allclose(m.composite(B).reshape(-1), 0.02 + T @ B.ravel(), atol=1e-5)


def test_its_own_model_is_recovered_and_the_budget_is_kept(tmp_path, rng):
    # each pixel's light evenly on 1-3 cells of the 8 x 8 grid (4-texel squares, level 3), all in the monitor's
    # top-left quarter: level 2's wavelets resolve it exactly, and level 3's (children of the lit level-2
    # cells) answer 0, so the queue stops there: 3 + 12 (level 1) + 12 (the quarter's level 2) + 12 per
    # level-2 cell with structure
    n, P, cells = 32, 30, 4
    T = np.zeros((P, n, n))
    for i in range(P):
        for _ in range(rng.integers(1, 4)):
            r, c = rng.integers(0, cells, 2)
            T[i, r * 4:(r + 1) * 4, c * 4:(c + 1) * 4] += rng.uniform(0.3, 1.0) / 16
    T /= T.sum(axis=(1, 2), keepdims=True)
    T = sp.csr_matrix(T.reshape(P, -1) * rng.uniform(0.4, 0.9, P)[:, None])
    path, entries, rounds = feedback_loop(tmp_path / "all", plan.make_haar_plan(n), n, T, np.full(P, 0.02))
    haar = [e for e in entries if e["family"] == "haar"]
    q = T.toarray().reshape(P, 8, 4, 8, 4).sum(axis=(2, 4))  # each pixel's light on the level-3 grid
    structured = set()
    for r in range(2):
        for c in range(2):
            tl, tr, bl, br = q[:, 2 * r, 2 * c], q[:, 2 * r, 2 * c + 1], q[:, 2 * r + 1, 2 * c], q[:, 2 * r + 1, 2 * c + 1]
            if max(np.linalg.norm(x) for x in (tl + tr - bl - br, tl - tr + bl - br, tl - tr - bl + br)) > 0.02:
                structured.add((r, c))  # one of its wavelets' photographs is important: its children are shown
    assert structured and len(haar) == 3 + 12 + 12 + 12 * len(structured)
    m = extract(path, method="peers", mask="all", progress=False)
    B = rng.uniform(size=(n, n))
    np.testing.assert_allclose(m.composite(B).reshape(-1), 0.02 + T @ B.ravel(), atol=1e-5)
    assert m.meta["m"] == len(haar)
    # a budget of 64 at n = 32 allows 64 * 5 / 10 = 32 images: the first round's 15 and 17 wavelets, no more
    small = plan.make_haar_plan(n, budget=64)
    assert small.params()["images"] == 32
    path, entries, rounds = feedback_loop(tmp_path / "small", small, n, T, np.full(P, 0.02))
    assert len(entries) == 32 and rounds <= MAX_ROUNDS
    assert not refine(open_acquisition(path))  # spent: nothing more is asked for


def test_the_matte_does_not_descend_into_the_cameras_noise(tmp_path, rng):
    # the level-3-cell transports above, photographed with noise of std 0.01: every photograph's energy then
    # passes the threshold, so the queue records the whole basis (1023 wavelets at n = 32, the budget allows
    # it); a pixel that descends wherever its noisy coefficients reach leaf_threshold (0.02) spreads its light
    # over the monitor, one told the noise (3 standard deviations of its coefficients) keeps it on its cells:
    # measured mean misplaced weight 0.78 without the model, 0.067 with it
    n, P = 32, 30
    T = np.zeros((P, n, n))
    for i in range(P):
        for _ in range(rng.integers(1, 4)):
            r, c = rng.integers(0, 4, 2)
            T[i, r * 4:(r + 1) * 4, c * 4:(c + 1) * 4] += rng.uniform(0.3, 1.0) / 16
    T = T.reshape(P, -1) / T.reshape(P, -1).sum(1, keepdims=True) * rng.uniform(0.4, 0.9, P)[:, None]
    first, entries = plan.make_haar_plan(n), plan.make_haar_plan(n).frames
    for r in range(MAX_ROUNDS):
        path = composed_acquisition(tmp_path / f"round{r}", entries, n, sp.csr_matrix(T), np.full(P, 0.02), noise=0.01,
                                    rng=np.random.default_rng(r), plan=first.params())
        more = refine(open_acquisition(path))
        if not more:
            break
        entries = entries + more
    assert sum(e["family"] == "haar" for e in entries) == 1023
    misplaced = {}
    for model in (None, 0.01):
        m = extract(path, method="peers", mask="all", progress=False, noise_model=model)
        ix, w = m.box_index[:, 0], m.box_weight[:, 0]
        on = np.array([[T[p].reshape(n, n)[r0:r1, c0:c1].all() if r0 >= 0 else True for r0, r1, c0, c1 in ix[p]]
                       for p in range(P)])
        misplaced[model] = float((w * ~on).sum(axis=1).mean())
    assert misplaced[0.01] < 0.1 < 0.5 < misplaced[None], misplaced


def test_the_budget_is_table_2s_at_the_papers_n():
    # Qian et al.'s Table 2 gives the wavelet method 2400 images at n = 1024; the budget counts every image,
    # the calibration's 22 included, and scales with the tree's depth log2(n) (ours)
    assert plan.make_haar_plan(1024).params()["images"] == 2400
    assert get_method("peers").make_plan(1024).params()["images"] == 2400  # the registry's defaults
    assert plan.haar_images(256) == 1920  # 2400 * 8 / 10
    assert plan.haar_images(32) == 12 + 1023  # capped: the calibration and the whole basis
    with pytest.raises(ValueError, match="room for the first round's 25 images"):
        plan.make_haar_plan(1024, budget=20)
    with pytest.raises(ValueError, match="s must be a finite number >= 0"):
        plan.make_haar_plan(64, s=-1)


def test_an_acquisition_grows_from_its_transport(tmp_path):
    from envmatte.simulate.extend import extend
    from envmatte.simulate.pipeline import simulate

    scene = tiny("sphere", res=16, n=16, spp=8, truth_spp=2)
    first = plan.make_haar_plan(16)
    more = cell_wavelets(1, 1, 0)
    grown = extend(scene, simulate(scene, tmp_path / "a", progress=False, plan=first), more, stream="round-1")
    both = plan.PatternPlan(first.frames + more, "haar", first.settings)
    whole = simulate(scene, tmp_path / "b", progress=False, plan=both)
    a, b = open_acquisition(grown), open_acquisition(whole)
    assert a.entries == b.entries
    np.testing.assert_allclose(a.frames[:], b.frames[:], atol=1e-6)  # an ideal camera: the same frames
    direct = simulate(scene, tmp_path / "c", mode="direct", progress=False, plan=first)
    with pytest.raises(AcquisitionError, match="only a transport-mode simulation"):
        extend(scene, direct, more, stream="round-1")


@pytest.mark.parametrize("name,ratio", [("sphere", 1.05), ("goblet-on-pan", 1.45)])
def test_scenes_come_near_their_cell_ceiling(tmp_path, name, ratio):
    # 48 px, n = 64, the default budget (2400 * 6 / 10 = 1440 images, 1423 of the 4095 wavelets): against the
    # block oracle on the 32 x 32 grid, measured 1.00 (sphere) and 1.29 (goblet-on-pan) on 2026-12-21
    scene = tiny(name, res=48, n=64, spp=16, truth_spp=32)
    m = get_method("peers")
    a = open_acquisition(capture(scene, tmp_path / name, m.make_plan(64), method=m.name, refine=m.refine,
                                 progress=False))
    assert len(a.entries) == 1440
    mask = a.truth["mask"][:]
    mse = float(np.mean(composite_errors(extract(a, method="peers", progress=False), a, mask)))
    ceiling = float(np.mean(composite_errors(block_oracle_matte(a, 32), a, mask)))
    assert 0.95 * ceiling < mse < ratio * ceiling, (mse, ceiling)


def test_the_mask_is_computed_once_per_capture_not_per_path(tmp_path, monkeypatch):
    # extract/peers_queue.py keeps the last capture's mask (every round has the same stripes): a round's
    # rewrite keeps it, another acquisition written at the same path (other transport, the same entries and
    # no provenance) gets its own
    from envmatte.extract import peers_queue

    n = 16
    entries = plan.make_haar_plan(n, 64).frames
    masks = []
    for lit in (range(0, 18), range(18, 36)):  # two objects (the top and the bottom half): the dimmed pixels
        T = sp.lil_matrix((36, n * n))
        for p in range(36):
            T[p, p] = 0.3 if p in lit else 1.0
        path = composed_acquisition(tmp_path / "same", entries, n, T.tocsr(), np.zeros(36), width=6,
                                    overwrite=True)
        a = open_acquisition(path)
        masks.append(peers_queue._mask(a))
        assert np.array_equal(masks[-1], compute_mask(a))
    assert not np.array_equal(masks[0], masks[1])
    calls = []
    monkeypatch.setattr(peers_queue, "compute_mask", lambda acq: calls.append(acq) or masks[1])
    peers_queue._mask(open_acquisition(path))  # the same acquisition again: not recomputed
    assert calls == []
