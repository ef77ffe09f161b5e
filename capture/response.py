"""Linear intensities from photographs: the camera's transfer function, and what the grey ramp says.

A photograph's codes ``c`` in ``[0, 2^bits - 1]`` are decoded to ``x = c /
(2^bits - 1)`` and linearised by the camera's transfer function: ``x^G`` for a
power law ``G`` (the inverse of the camera's encoding ``L^(1/G)``), the sRGB
EOTF for ``'srgb'``, nothing for ``G = 1`` (a raw or linear TIFF).

The object pass starts with a grey ramp, solid slides of levels ``v``. Each
pixel records ``c(F + rho d(v))``: ``d`` the display's response, ``c`` the
camera's. With linear codes, ``(C(v) - C(0)) / (C(1) - C(0)) = (d(v) - d(0)) /
(d(1) - d(0))`` on every pixel that sees the monitor, whatever its ``F`` and
``rho``: the display's response. With a power-law camera and little ambient
light (``F`` small against the monitor's light) the same ratio of the codes is
``v^(1/G)``: the camera's. Which of the two the ramp measures is what the user
knows: backdrops pre-compensated for the display (``envmatte backdrops
--display-gamma``) leave the camera; a known camera (``--camera-gamma``) leaves
the display (:func:`ramp_gamma`).
"""

from __future__ import annotations

import numpy as np

from envmatte.acquisition import devices

#: Pixels whose white and black slides differ by less than this (of full scale) say nothing of the response.
MIN_SPAN = 0.1
#: Ramp levels fitted (the darkest carry the most relative noise; the brightest are the normalisation).
FIT_RANGE = (0.1, 0.95)


def linearise(codes: np.ndarray, bits: int, gamma=1.0) -> np.ndarray:
    """Linear intensities in [0, 1] (float32) from codes of ``bits`` bits and camera transfer function ``gamma``."""
    x = np.asarray(codes, dtype=np.float32) / np.float32((1 << bits) - 1)
    if gamma == devices.SRGB:
        return devices.eotf(x, gamma).astype(np.float32)
    if float(gamma) != 1.0:
        return np.power(x, np.float32(gamma))
    return x


def ramp_curve(ramp: np.ndarray, levels, top: float = 1.0, exclude=None) -> tuple[np.ndarray, int]:
    """The ramp's normalised response per level, ``(C(v) - C(0)) / (C(1) - C(0))``, and the pixels it used.

    ``ramp`` ``(h, w, c, L)`` holds the ramp's photos in level order (black first, white last), in any units
    up to ``top``. Uses the pixels whose span is at least :data:`MIN_SPAN` of ``top`` and the brightest
    tenth of them (where ambient light matters least), the median over them per level; ``exclude`` ``(h, w)``:
    pixels to leave out (clipped ones, whose top levels all read full scale).
    """
    ramp = np.asarray(ramp, dtype=np.float64)
    span = ramp[..., -1] - ramp[..., 0]
    ok = span > MIN_SPAN * top
    if exclude is not None:
        ok &= ~np.asarray(exclude)[..., None]
    if not ok.any():
        return np.full(len(levels), np.nan), 0
    cut = np.quantile(span[ok], 0.9)
    use = ok & (span >= cut)
    curve = np.median((ramp[use] - ramp[use][:, :1]) / span[use][:, None], axis=0)
    return curve, int(use.sum())


def ramp_gamma(curve: np.ndarray, levels) -> tuple[float, float]:
    """The power law ``curve = v^g`` fitted over :data:`FIT_RANGE` (log-log least squares), and its worst misfit."""
    v, h = np.asarray(levels, dtype=float), np.asarray(curve, dtype=float)
    sel = (v >= FIT_RANGE[0]) & (v <= FIT_RANGE[1]) & (h > 0)
    if sel.sum() < 2:
        return float("nan"), float("nan")
    lv, lh = np.log(v[sel]), np.log(h[sel])
    g = float((lv * lh).sum() / (lv * lv).sum())
    return g, float(np.abs(v ** g - h)[v > 0].max())
