"""A realistic capture rig for :func:`simulate.photograph.photograph`: what a real monitor and lens do besides
the display and camera models of :mod:`acquisition.devices`.

Everything here is deliberately outside the model that ``envmatte import``
inverts (a per-pixel gain, a power-law or sRGB camera, a dark frame), so that a
round trip through it tests the import against effects it does not model:

- ``blur``: the lens's point spread function, a Gaussian of this standard
  deviation in camera pixels (mixes neighbouring pixels' light: still linear,
  so still a matte, but a blurred one);
- ``vignetting``: the share of light lost at the image's corners, falling off
  as ``(1 + a r^2)^-2`` (the cos^4 law's shape, ``r`` the distance from the
  centre over the half diagonal);
- ``shake``: each photo's camera offset, normal with this standard deviation
  in pixels on each axis (a tripod's vibration); ``bump``: ``[photo, dy, dx]``,
  the camera moved by ``(dy, dx)`` pixels from that photo on;
- ``flicker``: each photo's exposure gain, ``1 + N(0, flicker^2)`` (a
  monitor's backlight, an exposure's timing);
- ``nonuniformity``: the share of the monitor's brightness lost at its corners
  (a quadratic fall-off over the panel);
- ``straddle``: in video mode, the camera's frames start this fraction of a
  frame after a slide change, so a frame's exposure straddles two slides when
  it ends after the next slide has started.

Display gamma, black level, camera noise and the camera's curve stay where
they were (:func:`photograph`'s ``display``, ``sensor`` and ``camera_gamma``).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: The ideal rig: every effect off.
IDEAL = {"blur": 0.0, "vignetting": 0.0, "shake": 0.0, "bump": None, "flicker": 0.0, "nonuniformity": 0.0,
         "straddle": 0.0}


def check_rig(rig: dict | None) -> dict:
    """The rig with every field filled in (:data:`IDEAL` for those not given); ValueError names a bad one."""
    out = dict(IDEAL)
    if rig is None:
        return out
    unknown = set(rig) - set(IDEAL)
    if unknown:
        msg = f"unknown rig field(s) {sorted(unknown)}; known: {sorted(IDEAL)}"
        raise ValueError(msg)
    out.update(rig)
    for key in ("blur", "shake", "flicker"):
        if not (isinstance(out[key], int | float) and out[key] >= 0):
            msg = f"rig.{key} must be a number >= 0, got {out[key]!r}"
            raise ValueError(msg)
    for key in ("vignetting", "nonuniformity", "straddle"):
        if not (isinstance(out[key], int | float) and 0 <= out[key] < 1):
            msg = f"rig.{key} must be in [0, 1), got {out[key]!r}"
            raise ValueError(msg)
    if out["bump"] is not None and len(out["bump"]) != 3:
        msg = f"rig.bump must be [photo, dy, dx], got {out['bump']!r}"
        raise ValueError(msg)
    return out


def offsets(rig: dict, count: int, rng: np.random.Generator) -> np.ndarray:
    """``(count, 2)``: each photo's camera offset ``(dy, dx)`` in pixels (shake, plus the bump from its photo on)."""
    off = rng.normal(0.0, float(rig["shake"]), size=(count, 2)) if rig["shake"] else np.zeros((count, 2))
    if rig["bump"] is not None:
        j, dy, dx = rig["bump"]
        off[int(j):] += (float(dy), float(dx))
    return off


def gains(rig: dict, count: int, rng: np.random.Generator) -> np.ndarray:
    """``(count,)``: each photo's exposure gain (flicker)."""
    if not rig["flicker"]:
        return np.ones(count)
    return 1.0 + rng.normal(0.0, float(rig["flicker"]), size=count)


def _radial(h: int, w: int) -> np.ndarray:
    """Squared distance from the centre over the squared half diagonal, ``(h, w)``, 1 at the corners."""
    y = (np.arange(h) - (h - 1) / 2) / ((h - 1) / 2 or 1)
    x = (np.arange(w) - (w - 1) / 2) / ((w - 1) / 2 or 1)
    return (y[:, None] ** 2 + x[None, :] ** 2) / 2


def vignette(rig: dict, h: int, w: int) -> np.ndarray | None:
    """The lens's relative illumination ``(h, w)``: 1 at the centre, ``1 - vignetting`` at the corners."""
    v = float(rig["vignetting"])
    if not v:
        return None
    a = 1.0 / np.sqrt(1.0 - v) - 1.0  # (1 + a)^-2 = 1 - v at the corners
    return (1.0 + a * _radial(h, w)) ** -2


def monitor_field(rig: dict, n: int) -> np.ndarray | None:
    """The monitor's relative brightness over its ``n x n`` pixels, flat: 1 at the centre, ``1 - u`` at corners."""
    u = float(rig["nonuniformity"])
    if not u:
        return None
    return (1.0 - u * _radial(n, n)).ravel()


def lens(C: np.ndarray, rig: dict, offset, vig: np.ndarray | None) -> np.ndarray:
    """What the sensor receives of the light ``C`` ``(h, w, c)``: moved by ``offset``, blurred, vignetted.

    The image moves with the camera: content at ``p`` lands at ``p + offset`` (cubic spline, edges extended).
    """
    out = np.asarray(C, dtype=np.float64)
    if np.any(offset):
        # (a channel at a time: a 3-D spline, at no move along the channels, is the same at 15 times the time)
        out = np.stack([ndimage.shift(out[..., c], (float(offset[0]), float(offset[1])), order=3, mode="nearest")
                        for c in range(out.shape[-1])], axis=-1)
    if rig["blur"]:
        out = ndimage.gaussian_filter(out, (float(rig["blur"]), float(rig["blur"]), 0.0), mode="nearest")
    if vig is not None:
        out = out * vig[..., None]
    return out


def video_mix(slides: int, stride: int, straddle: float) -> list[tuple[int, int, float]]:
    """The camera frames of a video of ``slides`` slides (``stride`` frames each), as ``(a, b, t)``:
    the frame sees slide ``a`` for ``1 - t`` of its exposure and slide ``b`` for ``t``.

    With ``straddle`` ``s`` every frame starts ``s`` of a frame late, so each slide's last frame spends ``s``
    of its exposure on the next slide.
    """
    out = []
    for a in range(slides):
        for q in range(stride):
            last = q == stride - 1 and a + 1 < slides
            out.append((a, a + 1 if last else a, float(straddle) if last else 0.0))
    return out
