"""Backdrops for a real monitor: image files, the capture manifest and a slideshow (``envmatte backdrops``).

A capture has two passes, each a list of slides shown full screen in order:

- ``object``: a grey ramp (the display-camera response, :mod:`.response`), then
  every frame of the method's plan (the acquisition's ``frames``), then
  checkerboards to check a composite against;
- ``reference``: the object removed, the plan's reference frames (black, solid
  and the stripes the mask compares, Section 3 of the paper).

In video mode the slideshow puts a white marker slide before and after each
pass, so that :func:`capture.photos.video_frames` finds the slides without any
monitor-camera synchronisation (the paper shows 2 backdrops per second and films
at 6 frames per second, keeping the middle frame of each three).

Pattern values ``v`` in [0, 1] are written as codes ``round(P(v) (2^bits - 1))``,
``P`` the inverse of the display's transfer function when one is given (so that
the monitor emits ``v``; :func:`acquisition.devices.show` with pre-compensation)
and the identity otherwise.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import imageio.v3 as iio
import jinja2
import numpy as np

from envmatte.acquisition import devices
from envmatte.acquisition import plan as plan_mod
from envmatte.acquisition import store as acq_mod
from envmatte.errors import CaptureError

FORMAT = "envmatte-capture"
VERSION = 1
#: Grey levels of the response ramp (every 1/16 of full scale).
RAMP_LEVELS = 17
#: Slides per second in video mode (the paper's), and the camera's frames per slide it expects.
RATE = 2.0
STRIDE = 3


def ramp_levels(count: int = RAMP_LEVELS) -> list[float]:
    """The grey levels of the response ramp, black to white."""
    return np.linspace(0.0, 1.0, count).round(6).tolist()


def slide_image(slide: dict, n: int) -> np.ndarray:
    """A slide's pattern values in [0, 1], ``(n, n)`` or ``(n, n, 3)``."""
    if slide["role"] == "response":
        return np.full((n, n), float(slide["level"]))
    return plan_mod.image(slide["entry"], n)


def encode(v: np.ndarray, gamma, bits: int) -> np.ndarray:
    """Codes of pattern values ``v`` for a display of transfer function ``gamma`` (None: shown as they are)."""
    v = np.clip(np.asarray(v, dtype=float), 0.0, 1.0)
    if gamma is not None:
        v = devices.eotf_inverse(v, gamma)
    top = (1 << bits) - 1
    return np.round(v * top).astype(np.uint8 if bits == 8 else np.uint16)


def passes(plan, n: int, checker_sizes=(8, 16, 32, 64)) -> dict[str, list[dict]]:
    """The slides of both passes (see the module docstring), without files."""
    obj = [{"role": "response", "level": v} for v in ramp_levels()]
    obj += [{"role": "frame", "index": i, "entry": e} for i, e in enumerate(plan.frames)]
    obj += [{"role": "check", "entry": {"family": "checkerboard", "size": int(s)}} for s in checker_sizes if s < n]
    ref = [e for e in plan.frames if e["family"] in acq_mod.REFERENCE_FAMILIES]
    return {"object": obj, "reference": [{"role": "reference", "index": i, "entry": e} for i, e in enumerate(ref)]}


def write_backdrops(out: str | os.PathLike, method, n: int = 1024, seed: int = 0, display_gamma=None, bits: int = 8,
                    rate: float = RATE, overwrite: bool = False, progress=None, **capture_params) -> Path:
    """Write a capture's slides, its manifest and its slideshow into ``out``.

    Parameters
    ----------
    method : Method
        A registry entry (``extract.methods.get_method``); an adaptive one is refused.
    n : int
        Backdrop resolution (monitor pixels per side).
    display_gamma : float or 'srgb', optional
        Pre-compensate for this display transfer function.
    bits : {8, 16}
        PNG bit depth.
    rate : float
        Slides per second in the slideshow's video mode.
    **capture_params
        The method's capture parameters (``k``, ``sigma``, ...).

    Returns
    -------
    Path
        ``out``, holding ``manifest.json``, ``slideshow.html``, ``object/`` and ``reference/``.

    Raises
    ------
    CaptureError
        For an adaptive method, a bit depth other than 8 or 16, or an existing ``out`` without ``overwrite``.
    """
    if method.adaptive:
        msg = (f"method {method.name!r} is adaptive: it chooses its later backdrops from the frames it has seen, "
               "so a fixed slideshow cannot capture it")
        raise CaptureError(msg)
    if bits not in (8, 16):
        msg = f"--bits must be 8 or 16, got {bits!r}"
        raise CaptureError(msg)
    if display_gamma is not None:
        devices.check_display({"gamma": display_gamma, "bits": 0, "black_level": 0.0, "precompensate": True})
    if not rate > 0:
        msg = f"--rate must be a positive number of slides per second, got {rate!r}"
        raise CaptureError(msg)
    plan = method.plan(n, seed, **method.capture_args(capture_params))
    out = Path(out)
    if out.exists() and not overwrite:
        msg = f"{out} already exists; pass --overwrite to replace it"
        raise FileExistsError(msg)
    slides = passes(plan, n)
    with acq_mod.staged(out, overwrite) as tmp:
        for name, items in slides.items():
            (tmp / name).mkdir(parents=True)
            for j, s in enumerate(items):
                s["file"] = f"{name}/{j:04d}.png"
                iio.imwrite(tmp / s["file"], encode(slide_image(s, n), display_gamma, bits))
                if progress:
                    progress(1)
        iio.imwrite(tmp / "marker.png", encode(np.ones((n, n)), display_gamma, bits))
        manifest = {"format": FORMAT, "version": VERSION, "method": method.name, "n": int(n), "seed": int(seed),
                    "capture_params": plan.params() if hasattr(plan, "params") else {},
                    "display": {"gamma": display_gamma, "bits": int(bits), "precompensated": display_gamma is not None},
                    "rate": float(rate), "stride": STRIDE, "marker": "marker.png", "passes": slides,
                    "frames": list(plan.frames),
                    "reference": [s["entry"] for s in slides["reference"]]}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1, default=acq_mod._json_default))
        (tmp / "slideshow.html").write_text(slideshow(manifest))
    return out


def slide_count(plan, n: int) -> int:
    """How many files :func:`write_backdrops` writes for ``plan`` (for a progress bar)."""
    return sum(len(v) for v in passes(plan, n).values())


def slideshow(manifest: dict) -> str:
    """The slideshow page: plays a pass full screen, timed (video mode) or one slide per key (photo mode).

    Self-contained (no script or style from elsewhere); it loads the slides from the folders beside it.
    """
    env = jinja2.Environment(loader=jinja2.PackageLoader("envmatte.capture", "templates"),
                             undefined=jinja2.StrictUndefined, autoescape=True)
    files = {name: [s["file"] for s in items] for name, items in manifest["passes"].items()}
    return env.get_template("slideshow.html").render(
        method=manifest["method"], n=manifest["n"], rate=manifest["rate"], marker=manifest["marker"],
        files_json=json.dumps(files), counts={k: len(v) for k, v in files.items()})


def read_capture_manifest(path: str | os.PathLike) -> dict:
    """A capture manifest (``manifest.json`` of :func:`write_backdrops`), checked.

    Raises
    ------
    CaptureError
        If the file is missing, not JSON, not a capture manifest, or its slides lack what import needs.
    """
    path = Path(path)
    try:
        m = json.loads(path.read_text())
    except FileNotFoundError:
        raise CaptureError(f"no capture manifest {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CaptureError(f"{path}: not a readable capture manifest ({err})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        got = m.get("format") if isinstance(m, dict) else type(m).__name__
        msg = (f"{path}: not an envmatte capture manifest (format={got!r}, expected {FORMAT!r}; write one with "
               "`envmatte backdrops`)")
        raise CaptureError(msg)
    if m.get("version") != VERSION:
        raise CaptureError(f"{path}: capture manifest version {m.get('version')!r}, this envmatte reads {VERSION}")
    for key in ("n", "frames", "reference", "passes", "display"):
        if key not in m:
            raise CaptureError(f"{path}: capture manifest lacks {key!r}")
    for name in ("object", "reference"):
        if name not in m["passes"] or not isinstance(m["passes"][name], list):
            raise CaptureError(f"{path}: capture manifest lacks the {name!r} pass")
    return m
