"""Real captures: backdrop files, the simulator photographing them, ``envmatte import`` reading them back.

The round trip (issue 13): the slides ``envmatte backdrops`` writes, shown on a display of gamma 2.2
(pre-compensated) and photographed by a camera that encodes with gamma 2.2 at 16 or 8 bits, imported, give
the simulator's own acquisition back to the quantisation's error, and the same matte.
"""

import json
import re
import shutil
import warnings

import imageio.v3 as iio
import numpy as np
import pytest

from envmatte.acquisition.backdrops import checkerboard
from envmatte.acquisition.store import open_acquisition
from envmatte.capture.importer import import_capture
from envmatte.capture.slides import read_capture_manifest, write_backdrops
from envmatte.cli import main
from envmatte.errors import CaptureError
from envmatte.extract.methods import get_method
from envmatte.extract.pipeline import extract
from envmatte.simulate.photograph import photograph
from tests.conftest import sphere_world

PARAMS = {"k": 2, "sigma": 0.2}
GAMMA = 2.2
#: The light reaching the camera is scaled below full scale (the monitor's white seen directly would sit at the
#: clipping point).
GAIN = 0.8
DISPLAY = {"gamma": GAMMA, "bits": 0, "black_level": 0.0, "precompensate": False}


def step_error(bits: int) -> float:
    """Largest linear error of one gamma-2.2 code of ``bits`` bits: half a step times the slope of ``x^2.2`` at 1."""
    return GAMMA * 0.5 / ((1 << bits) - 1)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny sphere: the simulator's own acquisition, its transports with and without the object."""
    return sphere_world(tmp_path_factory.mktemp("capture"), 32, PARAMS)


def shoot(world, bits, name, display_gamma=GAMMA, camera_gamma=GAMMA, video=False):
    """Write the slides, photograph both passes; returns ``(slides folder, object photos, reference photos)``."""
    root = world["root"] / name
    bd = write_backdrops(root / "bd", get_method("qian"), n=world["scene"].n, seed=world["scene"].render["seed"],
                         display_gamma=display_gamma, bits=bits, **PARAMS)
    m = read_capture_manifest(bd / "manifest.json")
    out = {}
    for p, T in (("object", world["T"]), ("reference", world["T_ref"])):
        target = root / (f"{p}.mkv" if video else p)
        photograph(T, bd, [s["file"] for s in m["passes"][p]], target, display=DISPLAY, camera_gamma=camera_gamma,
                   bits=bits, gain=GAIN, video=video)
        out[p] = target
    return bd, out["object"], out["reference"]


def test_backdrop_files_hold_the_plan(tmp_path):
    n = 64
    bd = write_backdrops(tmp_path / "bd", get_method("qian"), n=n, display_gamma=GAMMA, bits=16, **PARAMS)
    m = read_capture_manifest(bd / "manifest.json")
    plan = get_method("qian").plan(n, 0, **get_method("qian").capture_args(PARAMS))
    assert m["frames"] == plan.frames
    slides = m["passes"]["object"]
    assert sum(s["role"] == "frame" for s in slides) == len(plan.frames)
    assert [s["entry"] for s in m["passes"]["reference"]] == [e for e in plan.frames
                                                              if e["family"] in ("black", "solid", "stripes")]
    assert len(list((bd / "object").glob("*.png"))) == len(slides)
    # a frequency slide: the display's gamma of the codes gives the pattern back, to half a 16-bit step's slope
    j = next(j for j, s in enumerate(slides) if s["role"] == "frame" and s["entry"]["family"] == "frequency")
    codes = iio.imread(bd / slides[j]["file"])
    assert codes.dtype == np.uint16 and codes.shape == (n, n)
    from envmatte.acquisition.plan import image
    emitted = (codes / 65535.0) ** GAMMA
    assert np.abs(emitted - image(slides[j]["entry"], n)).max() <= step_error(16)
    # the slideshow plays exactly the manifest's files, in order, each written beside it
    page = (bd / "slideshow.html").read_text()
    files = json.loads(re.search(r"const FILES = (\{.*?\});", page).group(1))
    assert files == {p: [s["file"] for s in m["passes"][p]] for p in ("object", "reference")}
    assert all((bd / f).is_file() for f in files["object"] + files["reference"])


def test_backdrops_refuse_what_a_slideshow_cannot_show(tmp_path):
    with pytest.raises(CaptureError, match="adaptive"):
        write_backdrops(tmp_path / "a", get_method("peers"), n=64)
    with pytest.raises(CaptureError, match="8 or 16"):
        write_backdrops(tmp_path / "b", get_method("qian"), n=64, bits=12, **PARAMS)
    write_backdrops(tmp_path / "c", get_method("qian"), n=64, **PARAMS)
    with pytest.raises(FileExistsError):
        write_backdrops(tmp_path / "c", get_method("qian"), n=64, **PARAMS)


def test_round_trip_16_bit_gives_the_simulators_acquisition_and_matte(world):
    bd, obj, ref = shoot(world, 16, "rt16")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean capture: nothing to warn about
        out = import_capture(obj, world["root"] / "imp16", bd / "manifest.json", reference=ref)
    a = open_acquisition(out)
    # no --camera-gamma: the ramp gives it (the display was pre-compensated), to 1e-4 at 16 bits
    assert a.manifest["camera"]["source"] == "ramp"
    assert a.manifest["camera"]["gamma"] == pytest.approx(GAMMA, abs=1e-3)
    sim = world["acq"]
    # each photo is the display's error (one 16-bit code) plus the camera's (one 16-bit code) away, and so is the
    # reference's white it is divided by (GAIN of full scale): (e_photo + frame e_white) / GAIN, frame <= 1
    bound = 2 * 2 * step_error(16) / GAIN
    assert np.abs(np.asarray(a.frames) - np.asarray(sim.frames)).max() <= bound
    assert np.abs(np.asarray(a.reference) - np.asarray(sim.reference)).max() <= bound
    mi, ms = extract(a, progress=False), extract(sim, progress=False)
    # the mask's threshold is absolute (0.1 of full scale), so GAIN moves a pixel or two across it
    both = mi.mask & ms.mask
    assert (mi.mask != ms.mask).mean() <= 0.01 and both.sum() > 100
    assert np.abs(mi.F - ms.F).max() <= bound
    assert np.abs(mi.rho - ms.rho)[both].max() <= 4 * bound  # rho = (solid - black) / b
    B = checkerboard(world["scene"].n, 8)
    d = np.abs(mi.composite(B) - ms.composite(B))[both]
    # the CS support is a discrete choice: a frame error of 1e-5 may flip a weak group in a pixel or two
    assert np.quantile(d, 0.98) <= 1e-3


def test_round_trip_8_bit_photos_and_video_agree(world):
    bd, obj, ref = shoot(world, 8, "rt8")
    a = open_acquisition(import_capture(obj, world["root"] / "imp8", bd / "manifest.json", reference=ref))
    sim = world["acq"]
    assert np.abs(np.asarray(a.frames) - np.asarray(sim.frames)).max() <= 2 * 2 * step_error(8) / GAIN + 0.01
    _, vobj, vref = shoot(world, 8, "rt8v", video=True)
    v = open_acquisition(import_capture(None, world["root"] / "imp8v", bd / "manifest.json", video=vobj,
                                        reference_video=vref))
    # FFV1 is lossless and the markers place every slide: the very same frames as from the photographs
    assert v.manifest["capture"]["frames_per_slide"] == pytest.approx(3.0)
    assert np.array_equal(np.asarray(v.frames), np.asarray(a.frames))
    assert np.array_equal(np.asarray(v.reference), np.asarray(a.reference))


def test_dropped_and_swapped_photos_are_named(world):
    bd, obj, _ = shoot(world, 8, "faults")
    drop = world["root"] / "drop"
    shutil.copytree(obj, drop)
    (drop / "0050.png").unlink()
    with pytest.raises(CaptureError, match=r"not photographed: slide\(s\) 50 .*from photo 50 \(0051.png\) on"), \
            pytest.warns(UserWarning, match="59 photographs for the object pass's 60 slides"):
        import_capture(drop, world["root"] / "x", bd / "manifest.json")
    swap = world["root"] / "swap"
    shutil.copytree(obj, swap)
    (swap / "0045.png").rename(swap / "t.png")
    (swap / "0046.png").rename(swap / "0045.png")
    (swap / "t.png").rename(swap / "0046.png")
    with pytest.raises(CaptureError) as err:
        import_capture(swap, world["root"] / "x", bd / "manifest.json")
    assert "photo 45 (0045.png) shows slide 46" in str(err.value)
    assert "photo 46 (0046.png) shows slide 45" in str(err.value)
    assert not (world["root"] / "x").exists()
    last = world["root"] / "last"
    shutil.copytree(obj, last)
    sorted(last.glob("*.png"))[-1].unlink()  # the last slide not photographed: nothing else is wrong
    with pytest.raises(CaptureError, match=r"every photo shows its slide; the last 1 slide\(s\) were not photographed"), \
            pytest.warns(UserWarning, match="59 photographs for the object pass's 60 slides"):
        import_capture(last, world["root"] / "x", bd / "manifest.json")


def test_uncompensated_display_is_measured_and_warned(world):
    # backdrops not pre-compensated, a display of gamma 2.2, the camera's gamma given: the ramp measures the display
    bd, obj, _ = shoot(world, 16, "nogamma", display_gamma=None)
    with pytest.warns(UserWarning, match=r"display's response is v\^2\.2"):
        out = import_capture(obj, world["root"] / "impng", bd / "manifest.json", camera_gamma=GAMMA)
    assert open_acquisition(out).manifest["display"]["measured_gamma"] == pytest.approx(GAMMA, abs=0.01)


def test_import_errors_name_the_problem(world, tmp_path):
    bd, obj, _ = shoot(world, 8, "errors")
    (tmp_path / "m.json").write_text('{"format": "something-else"}')
    with pytest.raises(CaptureError, match="not an envmatte capture manifest"):
        import_capture(obj, tmp_path / "a", tmp_path / "m.json")
    with pytest.raises(CaptureError, match="no capture manifest"):
        import_capture(obj, tmp_path / "a", tmp_path / "none.json")
    bad = tmp_path / "bad"
    shutil.copytree(obj, bad)
    (bad / "0003.png").write_bytes(b"not a png")
    with pytest.raises(CaptureError, match="0003.png: cannot read the image"):
        import_capture(bad, tmp_path / "a", bd / "manifest.json")
    with pytest.raises(CaptureError, match="not a folder"):
        import_capture(tmp_path / "nothing", tmp_path / "a", bd / "manifest.json")


def test_cli_backdrops_then_import(world, tmp_path, capsys):
    n = world["scene"].n
    assert main(["backdrops", "-o", str(tmp_path / "bd"), "--n", str(n), "--k", "2", "--sigma", "0.2",
                 "--display-gamma", "2.2", "-q"]) == 0
    assert "slideshow.html" in capsys.readouterr().out
    m = read_capture_manifest(tmp_path / "bd" / "manifest.json")
    photograph(world["T"], tmp_path / "bd", [s["file"] for s in m["passes"]["object"]], tmp_path / "ph",
               display=DISPLAY, camera_gamma=GAMMA, bits=8, gain=GAIN)
    assert main(["import", str(tmp_path / "ph"), "-o", str(tmp_path / "acq"), "--manifest",
                 str(tmp_path / "bd" / "manifest.json")]) == 0
    out = capsys.readouterr().out
    assert "camera gamma 2.2" in out and "--mask all" in out
    assert main(["import", str(tmp_path / "ph"), "-o", str(tmp_path / "acq"), "--manifest",
                 str(tmp_path / "bd" / "manifest.json")]) == 2  # exists: refused, nothing lost
    assert open_acquisition(tmp_path / "acq").shape[:2] == (32, 32)


def test_a_real_captures_matte_is_scored_against_its_photographed_checkerboards(world):
    from envmatte.evaluate.metrics import evaluate

    bd, obj, ref = shoot(world, 16, "scored")
    a = open_acquisition(import_capture(obj, world["root"] / "imp-scored", bd / "manifest.json", reference=ref))
    m = extract(a, progress=False)
    r = evaluate(m, a)
    assert r["photo_checks"] == [8, 16, 32]
    # the photographs are the simulator's composites through the same transport (in the acquisition's units
    # once divided by the reference's white): the matte's composites match them as well as the simulator's own
    # matte matches its own checkerboards
    sim = world["acq"]
    ms = extract(sim, progress=False)
    own, sims = [], []
    T = world["T"][0]
    for size in r["photo_checks"]:
        B = checkerboard(world["scene"].n, size)
        truth = (T.F + T.T @ B.ravel()).reshape(ms.mask.shape)  # what the camera saw, before its codes
        own.append(float(((m.composite(B)[..., 0] - truth) ** 2)[m.mask].mean()))
        sims.append(float(((ms.composite(B)[..., 0] - truth) ** 2)[m.mask].mean()))
    # against the photographs = against what they show, to their 16-bit codes
    assert r["photo_mse"] == pytest.approx(np.mean(own), rel=0.01, abs=1e-7)
    # and the imported matte scores as the simulator's own matte does on the same truth
    assert r["photo_mse"] == pytest.approx(np.mean(sims), rel=0.05) and np.isfinite(r["photo_psnr"])


def test_tiff_and_jpeg_photographs_and_exposure_warnings(world, tmp_path):
    bd, obj16, _ = shoot(world, 16, "tiff")
    _, obj8, _ = shoot(world, 8, "jpeg")
    tif, jpg = tmp_path / "tif", tmp_path / "jpg"
    tif.mkdir()
    jpg.mkdir()
    for p in sorted(obj16.glob("*.png")):
        iio.imwrite(tif / (p.stem + ".tif"), iio.imread(p))
    for p in sorted(obj8.glob("*.png")):
        iio.imwrite(jpg / (p.stem + ".jpg"), iio.imread(p), quality=95)
    a16 = open_acquisition(import_capture(obj16, tmp_path / "a16", bd / "manifest.json"))
    at = open_acquisition(import_capture(tif, tmp_path / "at", bd / "manifest.json"))
    assert np.array_equal(np.asarray(at.frames), np.asarray(a16.frames))  # 16-bit TIFF: the same codes
    aj = open_acquisition(import_capture(jpg, tmp_path / "aj", bd / "manifest.json", camera_gamma=GAMMA))
    # JPEG's loss on these sharp patterns: a few codes; the order check still places every photo
    err = np.abs(np.asarray(aj.frames) - np.asarray(a16.frames))
    assert np.median(err) < 0.01 and err.max() < 0.3
    # overexposed: the monitor's white seen directly clips, and the warning says how many pixels
    over = world["root"] / "over"
    m = read_capture_manifest(bd / "manifest.json")
    photograph(world["T"], bd, [s["file"] for s in m["passes"]["object"]], over, display=DISPLAY,
               camera_gamma=GAMMA, bits=16, gain=1.5)
    with pytest.warns(UserWarning) as said:
        out = import_capture(over, tmp_path / "over", bd / "manifest.json", camera_gamma=GAMMA)
    # how many pixels clip, and what clipping costs the checks: each said
    text = " ".join(str(w.message) for w in said)
    assert re.search(r"\d+ pixels \(\d+\.\d%\) are clipped in at least one photo", text)
    assert "white clips on nearly every pixel" in text and "order could not be checked" in text
    man = open_acquisition(out).manifest
    assert man["capture"]["exposure"]["clipped_pixels"] > 0
    # the clipped pixels left out, the ramp still finds the pre-compensated display linear
    assert man["display"]["measured_gamma"] == pytest.approx(1.0, abs=0.05)
