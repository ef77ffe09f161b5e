"""The stiff-case battery (issue 13): each case works within a stated error or stops with a clear message,
and no output array holds NaN or Inf.

Scenes are 32 x 32 px, n = 64, k = 2, sigma = 0.5, 16 spp (truth 16 spp). The stated errors are multiples of
the separable oracle's MSE (the best any separable matte does on the same truth, ``evaluate/oracle.py``):
``qian`` at the paper's threshold T = 0.5 within 3x (the threshold alone costs it 2-2.5x the oracle on the
fidelity scenes, docs/methods.md), ``qian-coherent`` within 2x and no worse than ``qian``. Measured when
written: diamond 1.27x / 0.99x, grazing slab 2.2x / 1.02x, broad glossy pan 1.7x / 1.49x, goblet-on-pan
2.2x / 1.73x (qian / qian-coherent).
"""

import tomllib

import numpy as np
import pytest

from envmatte.acquisition import phases
from envmatte.acquisition import store as acq
from envmatte.acquisition.plan import make_plan
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import evaluate
from envmatte.extract.pipeline import extract
from envmatte.simulate.pipeline import simulate
from envmatte.simulate.scene import builtin_dir, from_dict, load_scene
from tests.conftest import custom, plan_of, planted_acquisition


def assert_finite(matte):
    """Every array of a matte is finite (indices included): nothing NaN or Inf slips out silently."""
    for name, value in vars(matte).items():
        if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
            assert np.isfinite(value).all(), name


def _broad_pan():
    d = tomllib.loads((builtin_dir() / "pie-pan.toml").read_text())
    d["objects"][0]["material"]["roughness"] = 0.5  # lobes over a large part of the backdrop: not sparse
    return from_dict(d, name="broad-pan")


SCENES = {
    # IOR 2.42 (diamond): total internal reflection, paths of many bounces
    "diamond": lambda: custom([{"name": "gem", "mesh": {"generator": "icosphere", "radius": 1.0, "subdivisions": 4},
                                "material": {"type": "dielectric", "ior": 2.42}}], render={"max_depth": 32}),
    # a slab turned 80 degrees: rays graze its faces
    "grazing": lambda: custom([{"name": "slab", "mesh": {"generator": "box", "extents": [2.5, 2.5, 0.3]},
                                "material": {"type": "dielectric", "ior": 1.5},
                                "transform": {"rotate": [[0, 1, 0, 80]]}}]),
    "broad-pan": _broad_pan,
    "goblet-on-pan": lambda: load_scene("goblet-on-pan"),  # two separate regions per pixel
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def stiff(request, tmp_path_factory):
    scene = SCENES[request.param]().override(resolution=32, backdrop_res=64, spp=16, truth_spp=16)
    return simulate(scene, tmp_path_factory.mktemp(request.param) / "acq", plan=plan_of(scene, sigma=0.5),
                    progress=False)


def test_stiff_scenes_within_the_stated_error(stiff):
    q, c = extract(stiff, progress=False), extract(stiff, method="qian-coherent", progress=False)
    for m in (q, c):
        assert_finite(m)
    rq, rc = evaluate(q, stiff), evaluate(c, stiff)
    # every number finite, except a precision or recall whose denominator is empty (nothing flagged, or no
    # non-separable pixel in the truth): undefined, and reported as NaN rather than a made-up 0 or 1
    undefined = {"ambiguous_precision": "ambiguous", "ambiguous_recall": "non_separable"}
    for r in (rq, rc):
        bad = [k for k, v in r.items() if isinstance(v, float) and not np.isfinite(v)
               and not (k in undefined and r[undefined[k]] == 0)]
        assert not bad, (bad, r)
    assert rq["mse"] <= 3 * rq["oracle_mse"], rq
    assert rc["mse"] <= 2 * rc["oracle_mse"] and rc["mse"] <= rq["mse"] * 1.02, (rc, rq)


def test_a_mirror_ball_that_absorbs_every_path_is_traced(tmp_path):
    """A smooth conductor ball: its reflections never reach the backdrop and the wavefront empties (it used to
    crash Dr.Jit: 'jit_var(r0): unknown variable', killing the process)."""
    scene = custom([{"name": "ball", "mesh": {"generator": "icosphere", "radius": 1.0, "subdivisions": 4},
                     "material": {"type": "conductor"}}]).override(resolution=16, backdrop_res=32, spp=4, truth_spp=4)
    a = acq.open_acquisition(simulate(scene, tmp_path / "a", plan=plan_of(scene), progress=False))
    # 16 x 16 px with the ball in the middle: too little background to estimate the camera's noise, and said
    with pytest.warns(UserWarning, match="no camera noise estimate.*at least 200 pixels"):
        m = extract(a, progress=False)
    assert_finite(m)
    # the ball shows no backdrop: its pixels' rho is the stray light the mirror sends there, ~0
    assert np.isfinite(np.asarray(a.frames)).all()


def test_rho_near_zero_and_saturated_pixels(tmp_path):
    path, truth = planted_acquisition(tmp_path / "p", n=32, k=2, sigma=0.5, h=4, w=4)
    a = acq.open_acquisition(path)
    frames = np.asarray(a.frames).copy()
    black = [i for i, e in enumerate(a.entries) if e["family"] == "black"][0]
    frames[0, 0] = frames[0, 0, :, black:black + 1] + 1e-9 * (frames[0, 0] - frames[0, 0, :, black:black + 1])
    frames[0, 1] = np.minimum(frames[0, 1] * 4.0, 1.0)  # overexposed: clipped at full scale
    out = acq.write_acquisition(tmp_path / "q", frames, a.entries, 32, reference=np.asarray(a.reference),
                                reference_entries=a.manifest["reference"])
    m = extract(out, mask="all", progress=False)
    assert_finite(m)
    assert m.rho.reshape(-1)[0] < 1e-6  # no light from the backdrop: rho ~ 0, and its weights finite
    # the untouched pixels are still recovered exactly (the planted model holds there)
    good = np.arange(2, 16)
    assert np.abs(m.rho.reshape(-1)[good] - truth["rho"][good]).max() < 1e-3


def test_sigma_below_the_sparsity_is_flagged_not_invented(tmp_path):
    # each pixel spreads over up to 3 x 3 texels; M = 2 frames per family cannot determine that
    path, _ = planted_acquisition(tmp_path / "p", n=32, k=2, sigma=2 / 32, h=4, w=4, blocks=(3, 3))
    m = extract(path, mask="all", progress=False)
    assert_finite(m)
    assert m.low_confidence.mean() > 0.5


@pytest.mark.parametrize("k", [8, 16])
def test_many_phase_regions_with_few_frequencies(tmp_path, k):
    # n = 64: k = 16 leaves 4 rows per region; with every frame the planted marginals come back exactly. (The
    # first valid phase draw, not the best-conditioned of 64: at k = 16 the rejection sampling of 64 sets takes
    # 11 s; noise-free, any valid setting serves.)
    path, truth = planted_acquisition(tmp_path / "p", n=64, k=k, sigma=1.0, h=3, w=3, rows=[5, 22, 47],
                                      phase_candidates=1)
    m = extract(path, mask="all", threshold=0.0, progress=False)
    assert_finite(m)
    row = np.zeros((9, 64))
    np.put_along_axis(row, m.row_index[:, 0].astype(int), m.row_weight[:, 0], axis=1)
    np.testing.assert_allclose(row, truth["W_row"], atol=1e-3)


def test_near_singular_phase_settings(tmp_path):
    rng = np.random.default_rng(1)
    worst, best_cond = None, 0.0
    for _ in range(3000):  # the worst-conditioned valid setting of many random draws
        s = phases.draw_phase_settings(4, rng, candidates=1)
        cond = np.linalg.cond(phases.phase_matrix(s))
        if cond > best_cond:
            worst, best_cond = s, cond
    assert best_cond > 5  # ill-conditioned, yet within the rules
    path, truth = planted_acquisition(tmp_path / "p", n=32, k=4, sigma=1.0, h=3, w=3, rows=[3, 12, 27],
                                      phase_settings=worst)
    m = extract(path, mask="all", threshold=0.0, progress=False)
    assert_finite(m)
    assert np.abs(m.rho.reshape(-1) - truth["rho"]).max() < 1e-3
    singular = np.array([[0.0, 90.0, 180.0, 270.0], [0.0, 90.0, 180.0, 270.0]])
    with pytest.raises(ValueError, match="singular Q"):
        make_plan(32, 4, 0.5, phase_settings=singular)


def test_n_2048_streamed_in_tiles(tmp_path):
    path, truth = planted_acquisition(tmp_path / "p", n=2048, k=2, sigma=0.02, h=2, w=3, rows=[100, 1500, 2000])
    m = extract(path, mask="all", progress=False, batch=2)
    assert_finite(m)
    top = m.row_index[:, 0, 0].astype(int)
    assert (top == np.argmax(truth["W_row"], axis=1)).all()


def test_float32_everywhere(tmp_path):
    path, _ = planted_acquisition(tmp_path / "p", n=32, k=2, sigma=0.5, h=3, w=3)
    a = acq.open_acquisition(path)
    assert a.frames.dtype == np.float32 and a.reference.dtype == np.float32
    m = extract(a, mask="all", progress=False)
    assert_finite(m)
    for name in ("F", "rho", "row_weight", "col_weight"):
        assert getattr(m, name).dtype == np.float32, name


def test_impossible_frames_stop_with_a_clear_message(tmp_path):
    path, _ = planted_acquisition(tmp_path / "p", n=32, k=2, sigma=0.5, h=3, w=3)
    a = acq.open_acquisition(path)
    frames = np.asarray(a.frames).copy()
    frames[1, 2, 0, 5] = np.inf
    with pytest.raises(AcquisitionError, match="NaN or Inf"):
        acq.write_acquisition(tmp_path / "bad", frames, a.entries, 32)
