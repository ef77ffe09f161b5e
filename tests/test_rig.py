"""A real camera's imperfections (issue 28): the rig photographer, and ``envmatte import`` under it.

The photographer (:mod:`envmatte.simulate.rig`) adds what ``import`` does not model (lens blur, shake,
vignetting, flicker, a non-uniform monitor, a black level, a display gamma other than the compensated one,
noise, an sRGB camera, JPEG); the tests check that a correct capture under any of them imports, that the
acquisition comes out in the simulator's units whatever the exposure, and that dropped, repeated and swapped
photos are still named.
"""

import shutil
import warnings

import numpy as np
import pytest

from envmatte.acquisition.store import open_acquisition
from envmatte.capture.importer import import_capture
from envmatte.capture.slides import read_capture_manifest, write_backdrops
from envmatte.errors import CaptureError
from envmatte.extract.methods import get_method
from envmatte.simulate import rig
from envmatte.simulate.photograph import photograph
from tests.conftest import sphere_world

PARAMS = {"k": 2, "sigma": 0.2}
GAMMA = 2.2
DISPLAY = {"gamma": GAMMA, "bits": 0, "black_level": 0.0, "precompensate": False}
NOISY = {"shot_noise": True, "read_noise": 5.0, "full_well": 20000.0, "exposure": 1.0, "saturate": True, "bits": 0,
         "seed": 0}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The sphere at 64 x 64 (n = 128): the simulator's acquisition, its transports, the slides."""
    w = sphere_world(tmp_path_factory.mktemp("rig"), 64, PARAMS)
    scene = w["scene"]
    bd = write_backdrops(w["root"] / "bd", get_method("qian"), n=scene.n, seed=scene.render["seed"],
                         display_gamma=GAMMA, bits=8, **PARAMS)
    return {**w, "bd": bd, "slides": read_capture_manifest(bd / "manifest.json")["passes"]}


def shoot(world, name, passes=("object", "reference"), **kw):
    kw = {"display": DISPLAY, "camera_gamma": GAMMA, "bits": 16, "gain": 0.8, **kw}
    out = {}
    for p in passes:
        T = world["T"] if p == "object" else world["T_ref"]
        out[p] = world["root"] / name / p
        photograph(T, world["bd"], [s["file"] for s in world["slides"][p]], out[p], **kw)
    return out


def test_the_rig_does_what_it_says(world):
    h = w = 64
    v = rig.vignette(rig.check_rig({"vignetting": 0.3}), h, w)
    assert v[0, 0] == pytest.approx(0.7) and v[h // 2, w // 2] == pytest.approx(1.0, abs=1e-3)
    f = rig.monitor_field(rig.check_rig({"nonuniformity": 0.1}), 128).reshape(128, 128)
    assert f[0, 0] == pytest.approx(0.9) and f.max() <= 1.0
    r = rig.check_rig({"shake": 0.2, "bump": [5, 3.0, -2.0]})
    off = rig.offsets(r, 10, np.random.default_rng(0))
    assert np.allclose(off[5:].mean(axis=0) - off[:5].mean(axis=0), (3.0, -2.0), atol=0.4)
    # a shift moves the image: a bright dot at (20, 30) moved by (2, -3) lands at (22, 27)
    C = np.zeros((h, w, 1))
    C[20, 30] = 1.0
    moved = rig.lens(C, rig.check_rig({}), (2.0, -3.0), None)
    assert np.unravel_index(moved[..., 0].argmax(), (h, w)) == (22, 27)
    # the blur keeps the light and spreads it as a Gaussian of the given sigma
    b = rig.lens(C, rig.check_rig({"blur": 1.5}), (0.0, 0.0), None)[..., 0]
    assert b.sum() == pytest.approx(1.0, abs=1e-6)
    yy, xx = np.indices((h, w))
    assert np.sqrt((b * (yy - 20) ** 2).sum()) == pytest.approx(1.5, rel=0.05)
    with pytest.raises(ValueError, match="unknown rig field"):
        rig.check_rig({"blurr": 1.0})
    with pytest.raises(ValueError, match="rig.vignetting"):
        rig.check_rig({"vignetting": 1.5})


@pytest.mark.parametrize("gain", [0.4, 0.95])
def test_any_exposure_gives_the_simulators_units(world, gain):
    """The photos divided by the reference pass's white are the simulator's frames, at 0.4 or 0.95 of full scale
    (before: 0.4x and 0.95x them), to the 8-bit slides' codes plus the 16-bit photos' codes over the exposure."""
    p = shoot(world, f"gain-{gain}", gain=gain)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to warn about
        a = open_acquisition(import_capture(p["object"], world["root"] / f"gain-{gain}" / "acq",
                                            world["bd"] / "manifest.json", reference=p["reference"]))
    sim = np.asarray(world["acq"].frames)
    # one 8-bit slide code (gamma 2.2's slope at 1 times half a step), and one 16-bit code each in the photo and
    # in the white it is divided by
    bound = GAMMA * 0.5 / 255 + 2 * GAMMA * 0.5 / 65535 / gain
    assert np.abs(np.asarray(a.frames) - sim).max() <= bound
    # the white is the exposure, to the ramp's fit of the camera's gamma (its 8-bit levels: 2.2 to 1e-3, which
    # moves a linearised 0.4 by 5e-4 of itself)
    assert a.manifest["capture"]["white"]["median"] == pytest.approx(gain, rel=2e-3)
    assert a.manifest["capture"]["order_check"]["object"]["decision"] == "confirmed"


def test_vignetting_and_a_non_uniform_monitor_are_divided_out(world):
    """Vignetting of 30% and a monitor 10% darker at its corners: the reference's white divides both out (each
    pixel sees the same spot of the monitor in both passes only where it sees it directly, so the frames agree
    there; through the object the monitor's fall-off stays, as in any real capture: checked on the background)."""
    p = shoot(world, "vig", rig={"vignetting": 0.3, "nonuniformity": 0.1})
    a = open_acquisition(import_capture(p["object"], world["root"] / "vig" / "acq", world["bd"] / "manifest.json",
                                        reference=p["reference"]))
    sim = np.asarray(world["acq"].frames)
    solid = [e["family"] for e in world["acq"].entries].index("solid")
    ref_solid = [e["family"] for e in world["acq"].manifest["reference"]].index("solid")
    # the background: pixels whose solid frame is the reference's (the object is not in their way)
    background = np.abs(np.asarray(world["acq"].reference)[..., 0, ref_solid] - sim[..., 0, solid]) < 1e-6
    err = np.abs(np.asarray(a.frames) - sim)[background]
    # to the 8-bit slides' codes (gamma 2.2's slope times half a step), but at the monitor's edge, where a pixel
    # that sees it only partly is divided by its own white
    assert background.mean() > 0.3 and np.quantile(err, 0.99) < GAMMA * 0.5 / 255 + 1e-3
    # undivided, the corners would be up to 0.7 x 0.9 of the centre: the white records the fall-off
    white = a.manifest["capture"]["white"]
    assert white["min"] / white["max"] < 0.75
    # no reference pass: the white is a smooth surface through the background's spans, and says so
    b = open_acquisition(import_capture(p["object"], world["root"] / "vig" / "noref", world["bd"] / "manifest.json"))
    assert "no reference pass" in b.manifest["capture"]["white"]["source"]
    assert np.median(np.abs(np.asarray(b.frames) - sim)[background]) < 0.01


def test_flicker_is_measured_and_divided_out(world):
    """2% exposure flicker: each photo's gain measured on the decoded pixels; the frames then within 0.5%."""
    p = shoot(world, "flicker", passes=("object",), rig={"flicker": 0.02})
    a = open_acquisition(import_capture(p["object"], world["root"] / "flicker" / "acq", world["bd"] / "manifest.json"))
    f = a.manifest["capture"]["flicker"]["object"]
    assert f["divided"] and f["std"] == pytest.approx(0.02, rel=0.4)
    # the photographer's own gains (same seed, same stream) against the measured ones
    n_slides = len(world["slides"]["object"])
    from envmatte.acquisition import seeds

    rng = np.random.default_rng(seeds.derive(0, "photograph", p["object"].name))
    truth = rig.gains(rig.check_rig({"flicker": 0.02}), n_slides, rng)  # (no shake: the offsets draw nothing)
    got = np.array([np.nan if g is None else g for g in f["gains"]])
    ok = np.isfinite(got)
    # the solid photos and those whose slide is uniform around enough pixels (here 64 x 64: the ramp, the coarse
    # stripes, the lowest frequencies); the measured gains follow the drawn ones (the camera's gamma, fitted to
    # the flickering ramp itself, tilts them by up to 2% along the ramp)
    assert ok.mean() > 0.3 and np.corrcoef(got[ok], truth[ok])[0, 1] > 0.8


def test_a_blurred_capture_is_scored_through_its_lens(world):
    """Blur of 1 px: the matte composites the truth as that lens photographs it far better than the sharp truth
    (no method composites sharper than its camera), and a lens of 0 changes nothing."""
    from envmatte.evaluate.metrics import evaluate
    from envmatte.extract.pipeline import extract

    p = shoot(world, "blur-1", rig={"blur": 1.0})
    a = open_acquisition(import_capture(p["object"], world["root"] / "blur-1" / "acq", world["bd"] / "manifest.json",
                                        reference=p["reference"]))
    matte = extract(a, method="qian", progress=False)
    r = evaluate(matte, world["acq"], oracle=False, lens=1.0)
    assert r["lens_px"] == 1.0 and r["lens_mse"] < 0.6 * r["mse"]
    sharp = evaluate(extract(world["acq"], method="qian", progress=False), world["acq"], oracle=False, lens=None)
    assert "lens_mse" not in sharp


def test_low_confidence_means_the_same_on_photographs(world, monkeypatch):
    """``qian``'s low-confidence flag on 16-bit photographs of 8-bit slides and on the simulator's exact frames
    of the same scene agree within 5 points, at the same MSE; with the backdrops' quantisation left out of the
    noise floor (as before issue 28's item 7) they do not (84% against 15% here: the solver fits the codes'
    rounding up to the most groups the frames allow)."""
    from envmatte.evaluate.metrics import evaluate
    from envmatte.extract.pipeline import extract

    p = shoot(world, "confidence")
    a = open_acquisition(import_capture(p["object"], world["root"] / "confidence" / "acq",
                                        world["bd"] / "manifest.json", reference=p["reference"]))
    photo, own = (extract(x, method="qian", progress=False) for x in (a, world["acq"]))
    assert photo.meta["noise_model"]["pattern"] > 0.001 and own.meta["noise_model"]["pattern"] == 0
    share = [float(m.low_confidence.mean()) for m in (photo, own)]
    assert abs(share[0] - share[1]) <= 0.05, share
    mse = [evaluate(m, world["acq"], oracle=False)["mse"] for m in (photo, own)]
    assert mse[0] <= 1.05 * mse[1], mse
    from envmatte.extract import params

    monkeypatch.setattr(params, "backdrop_error", lambda manifest: 0.0)
    without = float(extract(a, method="qian", progress=False).low_confidence.mean())
    assert without - share[1] > 0.3, (without, share)


def test_raw_photographs_import_linearly(world):
    """Bayer DNGs (14-bit, black level 512, red and blue at 0.55 and 0.7 of green) decode through rawpy to the
    linear values the camera saw, each 2 x 2 cell of the mosaic one pixel, and import to the simulator's frames."""
    from envmatte.capture import photos
    from envmatte.simulate import raw

    p = shoot(world, "raw", names="{:04d}.dng")
    png = shoot(world, "raw-png", passes=("reference",), camera_gamma=1.0)  # the same light, linear 16-bit
    solid = [s.get("entry", {}).get("family") for s in world["slides"]["reference"]].index("solid")
    codes, bits = photos.read_image(sorted(p["reference"].iterdir())[solid])
    ref = photos.read_image(sorted(png["reference"].iterdir())[solid])[0][..., 0].astype(float)
    # black level and white balance undone: each channel is its own site's light, to the 14-bit steps (scaled by
    # the white balance: 1 / 0.55 of a step on red) and the 16-bit PNG's half step
    step = 65535 / ((raw.WHITE - raw.BLACK) * min(raw.NEUTRAL)) / 2 + 1
    assert bits == 16 and codes.shape == (32, 32, 3)
    for ch, sites in enumerate(([(0, 0)], [(0, 1), (1, 0)], [(1, 1)])):
        want = np.mean([ref[dy::2, dx::2] for dy, dx in sites], axis=0)
        assert np.abs(codes[..., ch] - want).max() <= step
    a = open_acquisition(import_capture(p["object"], world["root"] / "raw" / "acq", world["bd"] / "manifest.json",
                                        reference=p["reference"], channels="mono"))
    info = a.manifest["capture"]["raw"]
    assert info["black_level"] == [raw.BLACK] * 4 and info["white_level"] == raw.WHITE
    assert info["curve"] == "linear" and a.manifest["capture"]["order_check"]["object"]["decision"] == "confirmed"
    # a RAW file is linear: the ramp finds no camera curve
    assert a.manifest["camera"]["gamma"] == pytest.approx(1.0, abs=0.01)
    # the frames are the simulator's at the cells' (red + greens' mean + blue) / 3, to the 8-bit slides' codes,
    # where each pixel's reference white is its frame's (the background)
    sim = np.asarray(world["acq"].frames)[..., 0, :]
    cell = (sim[0::2, 0::2] + (sim[0::2, 1::2] + sim[1::2, 0::2]) / 2 + sim[1::2, 1::2]) / 3
    got = np.asarray(a.frames)[..., 0, :]
    sim_ref = np.asarray(world["acq"].reference)[..., 0, :]
    r_solid = [e["family"] for e in world["acq"].manifest["reference"]].index("solid")
    f_solid = [e["family"] for e in world["acq"].entries].index("solid")
    bg = np.abs(sim_ref[..., r_solid] - sim[..., f_solid]) < 1e-6
    bg = bg[0::2, 0::2] & bg[0::2, 1::2] & bg[1::2, 0::2] & bg[1::2, 1::2]
    err = np.abs(got - cell)[bg]
    assert bg.mean() > 0.3 and np.quantile(err, 0.99) < GAMMA * 0.5 / 255 + 1e-3


def _random_rig(seed):
    g = np.random.default_rng(seed)
    kw = {"rig": {"blur": float(g.uniform(0, 1.0)), "shake": float(g.uniform(0, 0.3)),
                  "vignetting": float(g.uniform(0, 0.4)), "flicker": float(g.uniform(0, 0.02)),
                  "nonuniformity": float(g.uniform(0, 0.15))},
          "display": dict(DISPLAY, gamma=float(g.uniform(2.0, 2.5)), black_level=float(g.uniform(0, 0.005))),
          "sensor": dict(NOISY, full_well=float(g.uniform(5000, 40000))), "gain": float(g.uniform(0.4, 0.95)),
          "bits": 8, "seed": seed}
    if g.random() < 0.5:
        kw.update(camera_gamma="srgb", names="{:04d}.jpg", quality=int(g.integers(85, 96)))
    return kw, g


#: The random rigs in two halves, each half one worker's (tests/conftest.py): together they are most of the suite.
RIGS = [pytest.param(seed, marks=pytest.mark.xdist_group(f"random-rigs-{seed % 2}")) for seed in range(20)]


@pytest.mark.parametrize("seed", RIGS)
def test_no_correct_capture_is_refused_and_faults_are_named(world, tmp_path, seed):
    """Over 20 random rigs (blur to 1 px, shake to 0.3 px, noise, JPEG): the correct capture imports; a photo
    dropped, one repeated, two swapped (among those the check vouches for) are each named, the first two
    refused, the swap in ``--order-check warn``'s warning."""
    kw, g = _random_rig(seed)
    p = shoot(world, f"random-{seed}", passes=("object",), **kw)
    man = world["bd"] / "manifest.json"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to warn of, but (the filter below, put in front of this one)
        # a rig at 0.95 of full scale with shot noise clips a few pixels: the importer says so, which is right
        warnings.filterwarnings("ignore", message=r".*pixels \(.*%\) are clipped in at least one photo")
        a = open_acquisition(import_capture(p["object"], tmp_path / "ok", man))
    check = a.manifest["capture"]["order_check"]["object"]
    assert check["decision"] == "confirmed"
    files = sorted(p["object"].iterdir())
    told = sorted(set(range(len(files))) - set(check["vague"]))
    assert len(told) > 0.4 * len(files)

    def faulty(name, order):
        d = tmp_path / name
        d.mkdir()
        for i, j in enumerate(order):
            shutil.copy(files[j], d / f"{i:04d}{files[j].suffix}")
        return d

    n = len(files)
    mid = [i for i in told if 20 < i < n - 20]
    drop, rep = int(g.choice(mid)), int(g.choice(mid))
    # (a stripe photo swapped away spoils the decoding itself: the check then says it cannot decide, and warns)
    stripes = {k for k, sl in enumerate(world["slides"]["object"]) if sl.get("entry", {}).get("family") == "stripes"}
    i, j = sorted(g.choice([k for k in mid if k not in stripes], 2, replace=False).tolist())
    swapped = list(range(n))
    swapped[i], swapped[j] = j, i
    for name, order, named in (("dropped", [k for k in range(n) if k != drop], ["not photographed"]),
                               ("repeated", list(range(rep + 1)) + list(range(rep, n - 1)), ["too many"])):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the count's warning
            with pytest.raises(CaptureError) as err:
                import_capture(faulty(name, order), tmp_path / name / "acq", man)
        assert all(said in str(err.value) for said in named), (named, str(err.value))
    # the swapped capture under --order-check warn: the warning is strict mode's refusal word for word (both
    # photos named, one message; the refusal itself: test_capture.py's swap), and the capture is imported with
    # what the check found (the strict import is not repeated here: it is the same check, and these imports
    # are most of the suite's time)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        w = open_acquisition(import_capture(faulty("swapped", swapped), tmp_path / "warned", man, order_check="warn"))
    said = [str(m.message) for m in seen if "not the capture manifest's slides in order" in str(m.message)]
    assert len(said) == 1 and f"photo {i} " in said[0] and f"photo {j} " in said[0], [str(m.message) for m in seen]
    assert w.manifest["capture"]["order_check"]["object"]["decision"] == "out of order"
