"""Camera shake (issue 28): each photo's offset measured on the background and undone, a bumped tripod named.

The rig photographer (:mod:`envmatte.simulate.rig`) moves each photo's image with a cubic spline at the
camera's pixels; the registration (:mod:`envmatte.capture.register`) predicts the background from the slides
through a projective map and a Gaussian blur, a model of its own. The spline moves detail near the pixel scale
imperfectly (it is the sampled image that moves, not the monitor), which is part of what the bounds allow.
"""

import warnings

import numpy as np
import pytest
from scipy import ndimage

from envmatte.acquisition import seeds
from envmatte.acquisition.store import open_acquisition
from envmatte.capture import shift
from envmatte.capture.importer import import_capture
from envmatte.errors import CaptureError
from envmatte.simulate import rig
from tests.test_rig import shoot, world  # noqa: F401, F811  (the fixture)


def _truth(world, kw, name="object"):
    """The photographer's own offsets for the pass (same seed, same stream: offsets are drawn first)."""
    n = len(world["slides"][name])
    rng = np.random.default_rng(seeds.derive(kw.get("seed", 0), "photograph", name))
    return rig.offsets(rig.check_rig(kw["rig"]), n, rng)


def _measured(reg):
    return np.array([[np.nan if v is None else v for v in o] for o in reg["offsets"]])


def test_shift_fit_on_an_image_it_did_not_make():
    """A smooth random image moved by a Fourier shift (not the spline the fit uses): the offset to 0.01 px; a
    periodic pattern's offset is ambiguous and refused."""
    g = np.random.default_rng(3)
    img = ndimage.gaussian_filter(g.normal(size=(64, 64)), 2.0)
    moved = np.fft.ifft2(ndimage.fourier_shift(np.fft.fft2(img), (0.37, -0.81))).real
    got = shift.image_offset(img, moved + g.normal(0, 1e-3, img.shape))
    assert got == pytest.approx([0.37, -0.81], abs=0.01)
    # a cosine of period 2.5 px: a minimum every 2.5 px within the search
    yy, xx = np.mgrid[0:64, 0:64].astype(float)
    yx = np.column_stack([yy.ravel(), xx.ravel()])[::7]

    def model(p):
        return np.cos(2 * np.pi * p[:, 1] / 2.5)

    z = model(yx - [0.0, 0.3])
    assert shift.fit_shift(model, z, yx, (1,), grid=shift.GRID_SPAN) is None
    # with a second, slower cosine the pattern repeats no more within the search: the offset is found
    z2 = model(yx - [0.0, 0.3]) + np.cos(2 * np.pi * (yx[:, 1] - 0.3) / 23.0)
    got = shift.fit_shift(lambda p: model(p) + np.cos(2 * np.pi * p[:, 1] / 23.0), z2, yx, (1,),
                             grid=shift.GRID_SPAN)
    assert got[1] == pytest.approx(0.3, abs=1e-3) and np.isnan(got[0])


def test_find_bump_names_the_step():
    off = np.random.default_rng(0).normal(0, 0.1, (40, 2))
    off[25:] += (3.0, -2.0)
    off[[3, 26, 27], 1] = np.nan
    before, after, dy, dx = shift.find_bump(off)
    assert (before, after) == (24, 25) and dy == pytest.approx(3.0, abs=0.15) and dx == pytest.approx(-2.0, abs=0.15)
    assert shift.find_bump(off[:25]) is None  # shake alone is no bump


def test_shake_is_measured_and_undone(world):
    """Shake of 0.5 px (and blur 0.5 px): each pattern photo's offset, and each solid photo's among themselves,
    within 0.05 px rms of the drawn ones (up to the common frame each group is measured in); the two groups'
    frames tied to 0.15 px; the frames then nearer the simulator's on the background than left unregistered."""
    kw = {"rig": {"shake": 0.5, "blur": 0.5}}
    p = shoot(world, "shake-0.5", passes=("object",), **kw)
    man = world["bd"] / "manifest.json"
    a = open_acquisition(import_capture(p["object"], world["root"] / "shake-0.5" / "acq", man))
    reg = a.manifest["capture"]["order_check"]["object"]["registration"]
    assert reg["applied"] and not reg["still"] and "bump" not in reg
    got, truth = _measured(reg), _truth(world, kw)
    err = got - truth
    solid = np.array([s["role"] == "response" or s.get("entry", {}).get("family") in ("solid", "black")
                      for s in world["slides"]["object"]])
    for group in (solid, ~solid):
        e = err[group] - np.nanmedian(err[group], axis=0)
        assert np.isfinite(e).sum(axis=0).min() >= 10
        assert np.sqrt(np.nanmean(e**2, axis=0)).max() < 0.05
    e = err - np.nanmedian(err, axis=0)
    assert np.sqrt(np.nanmean(e**2, axis=0)).max() < 0.15  # the tie between the groups included
    # the frames of the photos measured, on the background (where a row or column slide's photo depends on the
    # offset along its axis alone): registered against left as shot (no check, so no registration)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = open_acquisition(import_capture(p["object"], world["root"] / "shake-0.5" / "off", man,
                                            order_check="off"))
    # (the simulator's frames through the same lens: the blur is not what is compared)
    sim = ndimage.gaussian_filter(np.asarray(world["acq"].frames), (0.5, 0.5, 0, 0), mode="nearest")
    ref = np.asarray(world["acq"].reference)
    fams = [e["family"] for e in world["acq"].entries]
    bg = np.abs(np.asarray(world["acq"].frames)[..., 0, fams.index("solid")]
                - ref[..., 0, [e["family"] for e in world["acq"].manifest["reference"]].index("solid")]) < 1e-6
    bg = ndimage.binary_erosion(bg, iterations=4)  # (a move of 0.5 px brings no object pixel into it)
    slides = [j for j, s in enumerate(world["slides"]["object"]) if s["role"] == "frame"]
    axis = {"row": 0, "col": 1}
    used = [k for k, j in enumerate(slides) if world["acq"].entries[k].get("axis") in axis
            and np.isfinite(got[j, axis[world["acq"].entries[k]["axis"]]])]
    assert bg.mean() > 0.2 and len(used) >= 10
    reg_err = np.abs(np.asarray(a.frames)[..., 0, used] - sim[..., 0, used])[bg].mean()
    raw_err = np.abs(np.asarray(b.frames)[..., 0, used] - sim[..., 0, used])[bg].mean()
    assert reg_err < 0.3 * raw_err


def test_a_bumped_tripod_is_named(world):
    """A bump of (3, -2) px at photo 70 (among the column frequencies): the strict import stops naming where
    (between the last photo measured before it and the first after); ``--order-check warn`` imports the photos
    moved back, the step recorded to 0.5 px."""
    kw = {"rig": {"shake": 0.1, "blur": 0.5, "bump": [70, 3.0, -2.0]}}
    p = shoot(world, "bump", passes=("object",), **kw)
    man = world["bd"] / "manifest.json"
    with pytest.raises(CaptureError, match=r"camera moved by \(\+3\.\d\d, -[12]\.\d\d\) px .* bumped tripod") as e:
        import_capture(p["object"], world["root"] / "bump" / "acq", man)
    assert "photo" in str(e.value)
    with pytest.warns(UserWarning, match="bumped tripod"):
        a = open_acquisition(import_capture(p["object"], world["root"] / "bump" / "warn", man, order_check="warn"))
    b = a.manifest["capture"]["order_check"]["object"]["registration"]["bump"]
    assert b["after"] < 70 <= b["photo"]
    assert b["dy"] == pytest.approx(3.0, abs=0.5) and b["dx"] == pytest.approx(-2.0, abs=0.5)


def test_the_reference_pass_is_tied_to_the_object_pass(world):
    """Shake of 0.3 px in both passes and the camera moved by (1, -0.5) px between them: the reference pass's
    offsets are measured on its stripes and it is moved onto the object pass's frame, to 0.08 px of the drawn
    move between the two frames; the mask then is nearly a still camera's (IoU within 0.05)."""
    from envmatte.evaluate.metrics import mask_iou
    from envmatte.extract.pipeline import extract

    kw = {"rig": {"shake": 0.3, "blur": 0.3}}
    p = shoot(world, "passes", passes=("object",), **kw)
    ref_kw = {"rig": {"shake": 0.3, "blur": 0.3, "bump": [0, 1.0, -0.5]}}
    p.update(shoot(world, "passes", passes=("reference",), **ref_kw))
    a = open_acquisition(import_capture(p["object"], world["root"] / "passes" / "acq", world["bd"] / "manifest.json",
                                        reference=p["reference"]))
    checks = a.manifest["capture"]["order_check"]
    between = checks["reference"]["registration"]["to_object_pass"]
    assert between["applied"]
    # each pass's frame is the median offset of its measured pattern photos (its solid photos are tied to it);
    # each median is found to 0.03 px or so, hence 0.08 px for the two
    frame = {}
    for name, k in (("object", kw), ("reference", ref_kw)):
        got, truth = _measured(checks[name]["registration"]), _truth(world, k, name)
        pattern = np.array([s["role"] != "response" and s.get("entry", {}).get("family") not in ("solid", "black")
                            for s in world["slides"][name]])
        frame[name] = [np.median(truth[pattern & np.isfinite(got[:, ax]), ax]) for ax in (0, 1)]
    want = np.subtract(frame["reference"], frame["object"])
    assert [between["dy"], between["dx"]] == pytest.approx(want, abs=0.08)
    # the mask: as good as a still camera's through the same lens (left unregistered: 0.34 here)
    still = shoot(world, "passes-still", rig={"blur": 0.3})
    b = open_acquisition(import_capture(still["object"], world["root"] / "passes-still" / "acq",
                                        world["bd"] / "manifest.json", reference=still["reference"]))
    truth_mask = world["acq"].truth["mask"][:]
    iou = {k: mask_iou(extract(x, method="qian", progress=False).mask, truth_mask) for k, x in (("moved", a), ("still", b))}
    assert iou["moved"] > iou["still"] - 0.05  # (the passes tied to 0.05 px: sharp stripe edges still differ a little)
