"""``import_capture``: photographs of both passes -> a checked acquisition (see :mod:`capture.photos`)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from envmatte.errors import CaptureError
from envmatte.simulate import acquisition as acq_mod

from . import order, photos, response
from .linear import Linear
from .slides import ramp_levels, read_capture_manifest

#: A ramp-fitted power law this far from 1 is worth a warning (the gamma experiment: 2.2 triples the CS MSE).
GAMMA_WARN = 0.1


def _pass(manifest: dict, name: str, src, video, stride: int):
    slides = manifest["passes"][name]
    if video is not None:
        codes, bits, info = photos.video_frames(video, len(slides), stride)
        names = [f"{Path(video).name} slide {j}" for j in range(len(slides))]
        return codes, bits, names, {"video": str(video), **info}
    files = photos.list_photos(src)
    if len(files) != len(slides):
        # read them anyway: the order check can say which slides are missing or extra
        warnings.warn(f"{src}: {len(files)} photographs for the {name} pass's {len(slides)} slides", stacklevel=3)
    codes, bits = photos.read_photos(files)
    return codes, bits, [f.name for f in files], {"photos": str(src)}


def _check_order(lin, slides, n, names, what, gamma=1.0, clipped=None):
    """Raise CaptureError if the photos are not the slides in order; returns the pixels the check used."""
    lo, hi = lin.span()
    span = hi - lo
    # a clipped pixel says nothing of which slide it saw (a grey and the white are both full scale)
    clipped = lin.clipped(photos.CLIP) if clipped is None else clipped
    usable = np.where(clipped.ravel(), -1.0, span)
    cand = np.argsort(-usable)[:20 * order.PIXELS]
    cand = np.sort(cand[usable[cand] > photos.DARK])
    z = (lin.pixels(cand).mean(axis=1) - lo[cand, None]) / span[cand, None]
    found = order.check(z, slides, n, names, gamma)
    if found["problems"] or len(names) != len(slides):
        head = f"the {what} photographs do not match the capture manifest's {len(slides)} slides ({len(names)} given)"
        detail = found["problems"][:8]
        if not detail and found["pixels"] and len(names) < len(slides):
            missing = ", ".join(f"{j} ({order.describe(slides[j])})" for j in range(len(names), len(slides))[:5])
            detail = [f"every photo shows its slide; the last {len(slides) - len(names)} slide(s) were not "
                      f"photographed: {missing}"]
        detail = detail or ["(their order could not be checked: the stripe photos do not decode)"]
        raise CaptureError(head + ":\n  " + "\n  ".join(detail))
    if not found["pixels"]:
        warnings.warn(f"the {what} photographs' order could not be checked (too few pixels decode the stripes)",
                      stacklevel=3)
    return found["pixels"], span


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
                   channels: str = "auto", overwrite: bool = False) -> Path:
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

    Raises
    ------
    CaptureError
        Unreadable files, a count or order that does not match the manifest (naming the photos), images that
        disagree in size or depth.
    """
    m = read_capture_manifest(manifest)
    n, stride = int(m["n"]), int(stride or m.get("stride", 3))
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} already exists; pass --overwrite to replace it")
    if (src is None) == (video is None):
        raise CaptureError("give the object pass as a folder of photographs or as --video, not both or neither")
    codes, bits, names, origin = _pass(m, "object", src, video, stride)
    ref = None
    if reference is not None or reference_video is not None:
        ref = _pass(m, "reference", reference, reference_video, stride)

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
        dcodes, db = photos.read_image(Path(black))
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
    _, span = _check_order(lin, slides, n, names, "object pass", g_display, clipped)
    exposure = _exposure(clipped, span.reshape(codes.shape[:2]), "object pass")
    channel_names, mix = _channel_map(codes.shape[2], channels)
    ref_lin = None
    if ref is not None:
        rcodes, rbits, rnames, rorigin = ref
        if rcodes.shape[:3] != codes.shape[:3]:
            raise CaptureError(f"reference photos are {rcodes.shape[:3]}, object photos {codes.shape[:3]}")
        ref_lin = Linear(rcodes, rbits, camera_gamma, dark)
        _check_order(ref_lin, m["passes"]["reference"], n, rnames, "reference pass", g_display)
        origin["reference"] = rorigin
    meta = {"camera": camera, "display": display, "capture": {"method": m["method"], "exposure": exposure,
                                                              "bits": bits, **origin},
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
