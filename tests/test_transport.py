"""The transport tracer against Mitsuba's path integrator and closed forms.

Agreement is statistical (Mitsuba's test_renders.py): K independent renders
per mode, a per-pixel Z-test, Sidak-corrected. On failure the two images and
the error image are written to tests/output/ for a person to look at.
"""


import numpy as np
import pytest

from envmatte.acquisition import backdrops, plan
from envmatte.simulate import mitsuba_scene, modes, transport
from envmatte.simulate.stats import mean_test
from tests.conftest import custom, save_failure, tiny

K = 16


def _trace(scene, seed=0, with_objects=True, spp=None):
    return modes.trace_channels(scene, with_objects, seed=seed, spp=spp)[0]


def _backdrop_set(n):
    rng = np.random.default_rng(7)
    p = plan.make_plan(n, 2, 0.5, seed=2)
    freq = next(f for f in p.frames if f["family"] == "frequency" and f["axis"] == "col" and f["t"] > 3)
    return {
        "checker": backdrops.checkerboard(n, 4),
        "stripes": plan.image({"family": "stripes", "axis": "row", "level": 3}, n),
        "frequency": plan.image(freq, n),
        "noise": rng.random((n, n)),
    }


@pytest.mark.parametrize("name", ["sphere", "pie-pan", "goblet-on-pan"])
def test_direct_and_transport_agree(name):
    scene = tiny(name, res=24, n=32)
    h, w = 24, 24
    direct = modes.DirectMode(scene, spp=64)
    # the tracer samples BSDFs only (no emitter sampling), so a glossy pixel's estimate has
    # rare bright outliers: more samples per estimate keep the t statistic near normal
    traced = [_trace(scene, seed=100 + i, spp=256) for i in range(K)]
    for label, B in _backdrop_set(32).items():
        a = np.stack([direct.render(B, seed=i)[..., 0] for i in range(K)])
        b = np.stack([(t.F + t.T @ B.ravel()).reshape(h, w) for t in traced])
        ok, p, thr = mean_test(a, b, alpha=0.01)
        if not ok:
            path = save_failure(f"agree-{name}-{label}", a.mean(0), b.mean(0))
            pytest.fail(f"{name}/{label}: min p = {p.min():.3g} < {thr:.3g}; images in {path}")


def test_transport_is_deterministic_for_a_seed():
    scene = tiny("sphere", res=16, n=16, spp=4)
    a, b, c = _trace(scene, seed=3), _trace(scene, seed=3), _trace(scene, seed=4)
    assert (a.T != b.T).nnz == 0 and np.array_equal(a.F, b.F)
    assert (a.T != c.T).nnz > 0


def _slab(ior, tilt_deg, d=0.5, n=1024):
    return custom(
        [{"name": "slab", "mesh": {"generator": "box", "extents": [3.0, 3.0, d], "smooth": False},
          "material": {"type": "dielectric", "ior": ior},
          "transform": {"rotate": [[0.0, 1.0, 0.0, tilt_deg]]}}],
        camera={"origin": [0.0, 0.0, 40.0], "fov": 0.2, "resolution": [5, 5]},
        backdrop={"center": [0.0, 0.0, -2.0], "size": [2.0, 2.0], "resolution": n},
        render={"spp": 64, "max_depth": 16, "seed": 0, "truth_spp": 4},
    )


def _main_texel(t, pixel, n, window=24):
    """Weighted centroid (row, col) of the brightest lobe of a pixel's transport.

    A pixel covers about 15 x 15 texels here; light reflected inside the slab
    lands two displacements away, outside the window, and is ignored.
    """
    w = np.asarray(t.T[pixel].todense()).reshape(n, n)
    r0, c0 = divmod(int(np.argmax(w)), n)
    rs, cs = slice(max(0, r0 - window), r0 + window + 1), slice(max(0, c0 - window), c0 + window + 1)
    lobe = w[rs, cs]
    rr, cc = np.mgrid[rs, cs]
    return np.array([(rr * lobe).sum(), (cc * lobe).sum()]) / lobe.sum(), w


@pytest.mark.parametrize("ior", [1.2, 1.5, 2.42])
@pytest.mark.parametrize("tilt", [25.0, 50.0])
def test_tilted_slab_shifts_by_snell_displacement(ior, tilt):
    # a ray through a slab of thickness d at incidence theta leaves parallel, shifted by
    # d sin(theta - theta_t) / cos(theta_t), with sin(theta) = ior sin(theta_t) (Snell)
    n, size, d = 1024, 2.0, 0.5
    scene = _slab(ior, tilt, d, n)
    centre = 2 * 5 + 2
    with_slab, _ = _main_texel(_trace(scene), centre, n)
    without, _ = _main_texel(_trace(scene, with_objects=False), centre, n)
    th = np.deg2rad(tilt)
    tt = np.arcsin(np.sin(th) / ior)
    expected = d * np.sin(th - tt) / np.cos(tt) / (size / n)  # in texels
    shift = with_slab - without
    assert abs(shift[0]) <= 1  # no vertical shift
    assert abs(abs(shift[1]) - expected) <= 1.5, (shift, expected)


def test_ior_one_is_invisible():
    scene = tiny("sphere", res=24, n=32, spp=8)
    scene.objects[0]["material"] = {"type": "dielectric", "ior": 1.0}
    a, b = _trace(scene, seed=1), _trace(scene, seed=1, with_objects=False)
    assert abs(a.T - b.T).max() < 1e-5
    np.testing.assert_allclose(a.rho, 1.0, atol=1e-5)


@pytest.mark.parametrize("ior", [1.0001, 1.33, 1.5, 2.42])
def test_energy_is_conserved_through_glass(ior):
    # a lossless dielectric only redirects light: every sample ends on the backdrop,
    # in the ambient light, or cut; rho + F / ambient + cut = 1 per pixel, and rho <= 1
    scene = tiny("sphere", res=24, n=32, spp=16, max_depth=64)
    scene.objects[0]["material"] = {"type": "dielectric", "ior": ior}
    scene.backdrop["size"] = [4.0, 4.0]  # some refracted light misses the backdrop
    t = _trace(scene)
    amb = scene.ambient["radiance"]
    assert np.all(np.isfinite(t.T.data)) and np.all(t.T.data >= 0)
    np.testing.assert_allclose(t.rho + t.F / amb + t.cut_energy, 1.0, atol=1e-4)
    assert t.rho.max() <= 1 + 1e-5


def test_diamond_total_internal_reflection_is_followed():
    scene = tiny("sphere", res=24, n=32, spp=16, max_depth=2)
    scene.objects[0]["material"] = {"type": "dielectric", "ior": 2.42}
    shallow = _trace(scene)
    deep = _trace(scene.override(max_depth=64))
    # with only 2 interactions, internally reflected paths are cut and reported
    assert shallow.cut_fraction.max() > 0.05
    assert deep.cut_fraction.mean() < shallow.cut_fraction.mean() / 10
    assert np.all(np.isfinite(deep.F)) and deep.rho.max() <= 1 + 1e-5


def test_pixels_that_miss_the_object_see_the_backdrop_directly():
    scene = tiny("sphere", res=32, n=32, spp=8)
    t = _trace(scene)
    miss = t.coverage == 0
    assert miss.sum() > 100
    np.testing.assert_allclose(t.rho[miss], 1.0, atol=1e-6)
    assert np.all(t.F[miss] == 0)


def test_pixels_that_see_no_backdrop_have_rho_zero():
    scene = tiny("sphere", res=32, n=32, spp=8)
    scene.backdrop["size"] = [1.0, 1.0]  # the camera sees far past the monitor's edges
    t = _trace(scene)
    corner = 0  # top-left pixel: past the monitor, misses the ball
    assert t.rho[corner] == 0.0
    assert t.F[corner] == pytest.approx(scene.ambient["radiance"])


def test_grazing_silhouette_pixels_are_finite():
    scene = tiny("sphere", res=64, n=32, spp=32)
    t = _trace(scene)
    edge = (t.coverage > 0) & (t.coverage < 1)
    assert edge.sum() > 20
    assert np.all(np.isfinite(t.rho[edge])) and np.all(np.isfinite(t.F[edge]))
    assert t.rho[edge].max() <= 1 + 1e-5


def test_thin_shell_is_nearly_transparent():
    scene = custom([{"name": "bubble", "mesh": {"generator": "shell", "radius": 1.0, "thickness": 0.02},
                     "material": {"type": "dielectric", "ior": 1.5}}],
                   camera={"resolution": [32, 32]}, backdrop={"resolution": 32},
                   render={"spp": 16, "max_depth": 32, "seed": 0, "truth_spp": 4})
    t = _trace(scene)
    inside = t.coverage == 1
    # a thin shell displaces rays only slightly: most light still reaches the backdrop
    assert inside.sum() > 50
    assert np.median(t.rho[inside]) > 0.8
    np.testing.assert_allclose(t.rho + t.F / 0.05 + t.cut_energy, 1.0, atol=1e-4)


def test_marginals_sum_the_transport():
    scene = tiny("sphere", res=16, n=16, spp=4)
    t = _trace(scene)
    Tr, Tc = t.marginals()
    dense = np.asarray(t.T.todense()).reshape(-1, 16, 16)
    np.testing.assert_allclose(Tr.toarray(), dense.sum(2), atol=1e-12)
    np.testing.assert_allclose(Tc.toarray(), dense.sum(1), atol=1e-12)


def test_texture_orientation_round_trip():
    # the monitor's top row is stored last in Mitsuba's texture (v = 0 at the bottom)
    img = np.zeros((4, 4))
    img[0, 3] = 1.0
    tex = mitsuba_scene.to_texture(img)
    assert tex[3, 3, 0] == 1.0
    # texel hit at the top-right of the rectangle (u, v near 1) is row 0, column 3
    assert mitsuba_scene.texel_index(np.array([0.99]), np.array([0.99]), 4)[0] == 3


def test_wavefront_passes_split_samples(monkeypatch):
    scene = tiny("sphere", res=16, n=16, spp=8)
    monkeypatch.setattr(transport, "WAVEFRONT", 16 * 16 * 3)  # 3 spp per pass: passes of 3, 3, 2
    t = _trace(scene)
    np.testing.assert_allclose(t.rho + t.F / 0.05 + t.cut_energy, 1.0, atol=1e-4)
