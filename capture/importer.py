"""``import_capture``: photographs of both passes -> a checked acquisition (see :mod:`capture.photos`)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from envmatte.acquisition import store as acq_mod
from envmatte.errors import CaptureError

from . import checked, photos, response, units
from .linear import TILE, Linear
from .slides import ramp_levels, read_capture_manifest

#: A ramp-fitted power law this far from 1 is worth a warning (the gamma experiment: 2.2 triples the CS MSE).
GAMMA_WARN = 0.1


def _pass(manifest: dict, name: str, src, video, stride: int, raw: str = "half"):
    slides = manifest["passes"][name]
    if video is not None:
        codes, bits, info = photos.video_frames(video, len(slides), stride)
        names = [f"{Path(video).name} slide {j}" for j in range(len(slides))]
        return codes, bits, names, {"video": str(video), **info}
    files = photos.list_photos(src)
    if len(files) != len(slides):
        # read them anyway: the order check can say which slides are missing or extra
        warnings.warn(f"{src}: {len(files)} photographs for the {name} pass's {len(slides)} slides", stacklevel=3)
    codes, bits = photos.read_photos(files, raw)
    info = {"photos": str(src)}
    if (said := photos.raw_info(files[0], raw)) is not None:
        info["raw"] = said
    return codes, bits, [f.name for f in files], info


def _gains(lin, found, cand, slides) -> tuple[np.ndarray | None, dict]:
    """Each photo's exposure gain from the decoded pixels (:func:`units.photo_gains`), and its record."""
    if found is None or not found["pixels"] or found["problems"]:
        why = "order not confirmed" if found is not None and found["problems"] else "no decoded pixels"
        return None, {"measured": False, "why": why}
    x = lin.pixels(cand[found["rows"]]).mean(axis=1)[:, :len(slides)]
    const = np.array([s["role"] == "response" or s["entry"]["family"] in ("black", "solid") for s in slides])
    g, measured = units.photo_gains(x, found["pred"], found["rough"], const)
    gm = g[measured]
    if gm.std() <= units.FLICKER_MIN:
        # within what the measurement itself spreads on ideal photos: dividing it out would add that error
        return None, {"measured": True, "divided": False, "photos_measured": int(measured.sum()),
                      "std": round(float(gm.std()), 5), "min": round(float(gm.min()), 5),
                      "max": round(float(gm.max()), 5)}
    return g, {"measured": True, "divided": True, "photos_measured": int(measured.sum()), "pixels": int(len(found["rows"])),
               "std": round(float(gm.std()), 5), "min": round(float(gm.min()), 5), "max": round(float(gm.max()), 5),
               "gains": [round(float(v), 5) if ok else None for v, ok in zip(g, measured, strict=True)]}


def _white(lin, gains, black: int, white: int, own: bool, clipped, what) -> tuple[np.ndarray, dict]:
    """Each pixel's white minus black from photos ``black`` and ``white`` of a pass (:func:`units.flat_field`)."""
    h = lin.shape[0]
    x = np.concatenate([lin.rows(y0, min(h, y0 + TILE), [black, white]).mean(axis=2) for y0 in range(0, h, TILE)])
    if gains is not None:
        x = x / gains[[black, white]]
    span = x[..., 1] - x[..., 0]
    seen = (span > photos.DARK) & ~clipped
    if seen.sum() < (units.DEGREE + 1) * (units.DEGREE + 2) and (span > photos.DARK).sum() > seen.sum():
        warnings.warn(f"{what}: the monitor's white clips on nearly every pixel that sees it; its white is measured "
                      "on clipped pixels (an underestimate: shorten the exposure)", stacklevel=3)
        seen = span > photos.DARK
    try:
        W, info = units.flat_field(span, seen, own=own, upper=not own)
    except ValueError as err:
        raise CaptureError(f"{what}: {err} (is the monitor in view and the exposure long enough?)") from None
    return W, info


def _exposure(clipped, span, what) -> dict:
    dark = span < photos.DARK
    P = clipped.size
    if clipped.any():
        warnings.warn(f"{what}: {int(clipped.sum())} pixels ({clipped.mean():.1%}) are clipped in at least one photo "
                      "(shorten the exposure)", stacklevel=3)
    if dark.mean() > 0.5:
        warnings.warn(f"{what}: {int(dark.sum())} of {P} pixels ({dark.mean():.1%}) change by less than "
                      f"{photos.DARK:.0%} of full scale from black to white (underexposed, or outside the monitor)",
                      stacklevel=3)
    return {"clipped_pixels": int(clipped.sum()), "dark_pixels": int(dark.sum())}


def import_capture(src, out: str | os.PathLike, manifest: str | os.PathLike, *, reference=None, video=None,
                   reference_video=None, stride: int | None = None, camera_gamma=None, black=None,
                   channels: str = "auto", order_check: str = "strict", raw: str = "half",
                   overwrite: bool = False) -> Path:
    """Build an acquisition from the photographs (or video) of a capture made with ``envmatte backdrops``.

    Parameters
    ----------
    src : path or None
        Folder of the object pass's photographs (None with ``video``).
    manifest : path
        The capture's ``manifest.json``.
    reference, reference_video : path, optional
        The reference pass (object removed): a folder of photographs or a video. Without it, extract with
        ``--mask all``.
    stride : int, optional
        Camera frames per slide in a video (default: the manifest's, 3).
    camera_gamma : float or 'srgb', optional
        The camera's transfer function. Default: from the grey ramp when the backdrops were pre-compensated
        for the display, else linear (:mod:`capture.response`).
    black : path, optional
        A dark frame (lens capped, same exposure), subtracted from every linearised photo.
    channels : {'auto', 'mono', 'rgb'}
        ``auto``: one channel for grey photos, three (``r``, ``g``, ``b``) for colour ones; ``mono``: their mean.
    order_check : {'strict', 'warn', 'off'}
        What a photo found out of place does (:mod:`capture.order`): stop the import (``strict``), a warning
        (``warn``: imported as given), or the check is not made (``off``). A check that cannot decide warns
        and goes on in every mode; the decision and its evidence go into the manifest
        (``capture.order_check``).
    raw : {'half', 'demosaic'}
        How RAW photos' colour mosaic becomes pixels (:data:`capture.photos.RAW_MODES`): each 2 x 2 cell one
        pixel (exact; half the resolution, the default) or LibRaw's interpolation (full resolution, wrong by
        tens of per cent on fine patterns). What the files said (black and white level, white balance) goes
        into the manifest (``capture.raw``).

    Notes
    -----
    The written frames are in the acquisition's units (:mod:`capture.units`): each photo divided by its
    exposure gain (measured on the decoded pixels: flicker) and each pixel by its white minus black in the
    reference pass (exposure, vignetting, lens fall-off and the monitor's non-uniformity at once), or, without
    a reference pass, by a smooth white fitted to the background of the object pass.

    Raises
    ------
    CaptureError
        Unreadable files, a count or order that does not match the manifest (naming the photos), images that
        disagree in size or depth.
    """
    if order_check not in checked.ORDER_CHECKS:
        raise CaptureError(f"--order-check must be one of {', '.join(checked.ORDER_CHECKS)}, got {order_check!r}")
    m = read_capture_manifest(manifest)
    n, stride = int(m["n"]), int(stride or m.get("stride", 3))
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} already exists; pass --overwrite to replace it")
    if (src is None) == (video is None):
        raise CaptureError("give the object pass as a folder of photographs or as --video, not both or neither")
    codes, bits, names, origin = _pass(m, "object", src, video, stride, raw)
    ref = None
    if reference is not None or reference_video is not None:
        ref = _pass(m, "reference", reference, reference_video, stride, raw)

    slides = m["passes"]["object"]
    ramp_idx = [j for j, s in enumerate(slides) if s["role"] == "response"]
    camera, display = {}, dict(m["display"])
    # from the codes alone (gamma and dark frame do not move a code off full scale): once, for every use below
    clipped = Linear(codes, bits, 1.0).clipped(photos.CLIP)
    if camera_gamma is None and m["display"]["precompensated"] and len(ramp_idx) >= 3:
        # the display emits the pattern values: what bends the ramp is the camera
        curve, used = response.ramp_curve(codes[..., ramp_idx] / ((1 << bits) - 1), ramp_levels(len(ramp_idx)),
                                          exclude=clipped)
        g, misfit = response.ramp_gamma(curve, ramp_levels(len(ramp_idx)))
        if not np.isfinite(g) or g <= 0:
            raise CaptureError("the grey ramp's photos do not rise from black to white; pass --camera-gamma")
        camera_gamma = 1.0 / g
        camera = {"gamma": camera_gamma, "source": "ramp", "ramp_pixels": used, "ramp_misfit": misfit}
    elif camera_gamma is None:
        camera_gamma = 1.0
        camera = {"gamma": 1.0, "source": "assumed linear"}
    else:
        camera = {"gamma": camera_gamma, "source": "given"}

    dark = None
    if black is not None:
        dcodes, db = photos.read_image(Path(black), raw)
        if dcodes.shape != codes.shape[:3]:
            raise CaptureError(f"{black}: dark frame of shape {dcodes.shape}, photos are {codes.shape[:3]}")
        dark = response.linearise(dcodes, db, camera_gamma)
    lin = Linear(codes, bits, camera_gamma, dark)
    if len(ramp_idx) >= 3 and camera["source"] != "ramp":
        curve, used = response.ramp_curve(lin.rows(0, codes.shape[0], ramp_idx), ramp_levels(len(ramp_idx)),
                                          exclude=clipped)
        g, misfit = response.ramp_gamma(curve, ramp_levels(len(ramp_idx)))
        display["measured_gamma"] = g
        if np.isfinite(g) and abs(g - 1) > GAMMA_WARN:
            warnings.warn(f"the grey ramp says the display's response is v^{g:.2f}"
                          + (" although the backdrops were pre-compensated (wrong --display-gamma, or a camera "
                             "that is not linear: pass --camera-gamma)" if m["display"]["precompensated"] else
                             f": the backdrops were not pre-compensated; write them with `envmatte backdrops "
                             f"--display-gamma {g:.2f}` and capture again (an uncompensated gamma of 2.2 triples "
                             "the CS method's MSE)"), stacklevel=2)
    g_display = display.get("measured_gamma", 1.0)
    g_display = g_display if np.isfinite(g_display) and g_display > 0 else 1.0
    lo, hi = lin.span()
    span = hi - lo
    check, found, cand, lin = checked.check_pass(lin, slides, n, names, "object pass", g_display, clipped,
                                                 order_check, (lo, hi))
    exposure = _exposure(clipped, span.reshape(codes.shape[:2]), "object pass")
    channel_names, mix = _channel_map(codes.shape[2], channels)
    gains, flicker = _gains(lin, found, cand, slides)
    checks = {"object": check}
    ref_lin = None
    if ref is not None:
        rcodes, rbits, rnames, rorigin = ref
        if rcodes.shape[:3] != codes.shape[:3]:
            raise CaptureError(f"reference photos are {rcodes.shape[:3]}, object photos {codes.shape[:3]}")
        ref_lin = Linear(rcodes, rbits, camera_gamma, dark)
        rslides = m["passes"]["reference"]
        checks["reference"], rfound, rcand, ref_lin = checked.check_pass(ref_lin, rslides, n, rnames,
                                                                         "reference pass", g_display,
                                                                         mode=order_check)
        ref_lin, between = checked.tie_passes(found, rfound, ref_lin)
        if between is not None:
            checks["reference"]["registration"]["to_object_pass"] = between
        rgains, rflicker = _gains(ref_lin, rfound, rcand, rslides)
        fams = [s["entry"]["family"] for s in rslides]
        if "black" not in fams or "solid" not in fams:
            raise CaptureError("the reference pass has no black or no solid slide: the capture manifest is damaged")
        W, white = _white(ref_lin, rgains, fams.index("black"), fams.index("solid"), True,
                          ref_lin.clipped(photos.CLIP), "reference pass")
        white["source"] = "reference pass: each pixel's solid minus black (object removed)"
        ref_lin = ref_lin.normalised(rgains, W)
        origin["reference"] = rorigin
    else:
        rflicker = None
        ramp_levels_ = [slides[j]["level"] for j in ramp_idx]
        if len(ramp_idx) < 2 or 0.0 not in ramp_levels_ or 1.0 not in ramp_levels_:
            raise CaptureError("the object pass has no grey ramp from black to white: the capture manifest is damaged")
        W, white = _white(lin, gains, ramp_idx[ramp_levels_.index(0.0)], ramp_idx[ramp_levels_.index(1.0)], False,
                          clipped, "object pass")
        white["source"] = ("no reference pass: the white assumed smooth over the image (a degree-4 surface) and "
                           "fitted to the upper envelope of the object pass's black-to-white spans (the background "
                           "seen directly)")
    lin = lin.normalised(gains, W)
    meta = {"camera": camera, "display": display,
            "capture": {"method": m["method"], "exposure": exposure, "bits": bits, "order_check": checks,
                        "flicker": {"object": flicker, "reference": rflicker}, "white": white, **origin},
            "plan": {"method": m["method"], **m.get("capture_params", {})},
            "provenance": {"source": "photographed", "capture_manifest": str(manifest)}}
    parts = {"frames": (lin, [j for j, s in enumerate(slides) if s["role"] == "frame"], m["frames"]),
             "checks": (lin, [j for j, s in enumerate(slides) if s["role"] == "check"],
                        [s["entry"] for s in slides if s["role"] == "check"])}
    if ref_lin is not None:
        parts["reference"] = (ref_lin, list(range(len(m["passes"]["reference"]))), m["reference"])
    return _write(out, parts, n, channel_names, mix, meta, overwrite)


def _channel_map(c: int, channels: str):
    if channels not in ("auto", "mono", "rgb"):
        raise CaptureError(f"--channels must be auto, mono or rgb, got {channels!r}")
    if channels == "rgb" and c == 1:
        raise CaptureError("--channels rgb needs colour photographs; these are grey")
    if c == 1:
        return ["mono"], lambda x: x
    if channels == "mono":
        return ["mono"], lambda x: x.mean(axis=2, keepdims=True)
    return ["r", "g", "b"], lambda x: x


def _write(out: Path, parts: dict, n, channels, mix, meta, overwrite):
    """Write the acquisition tile by tile into a temporary folder, check it as ``open_acquisition`` does, rename
    it into place. ``parts``: ``{name: (Linear, slide indices, entries)}`` for frames, reference, checks."""
    frames_lin, frame_idx, entries = parts["frames"]
    h, w = frames_lin.shape[:2]
    manifest = {"format": acq_mod.FORMAT, "version": acq_mod.VERSION, "width": w, "height": h,
                "channels": list(channels), "n": int(n), "frames": [dict(e, index=i) for i, e in enumerate(entries)],
                **meta}
    if "reference" in parts:
        manifest["reference"] = [dict(e, index=i) for i, e in enumerate(parts["reference"][2])]
    if parts["checks"][2]:
        manifest["checks"] = [dict(e, index=i) for i, e in enumerate(parts["checks"][2])]
    acq_mod.validate_manifest(manifest, str(out))
    with acq_mod.staged(out, overwrite, tag="import") as tmp:
        for name, (lin, idx, ents) in parts.items():
            if not ents:
                continue
            arr = acq_mod.create_frames(tmp / f"{name}.zarr", h, w, len(channels), len(idx))
            for y0, y1, x in lin.tiles(idx):
                arr[y0:y1] = mix(x)
        acq_mod.write_manifest(tmp, manifest)
    return out
