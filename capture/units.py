"""The acquisition's units from the photographs: each photo's exposure gain (flicker) and each pixel's white.

The acquisition format measures light in units of the monitor's full white
seen through an unobstructed path (:doc:`acquisition-format`). A camera
records that white at some fraction of its full scale, less towards the
corners (vignetting, lens fall-off, a non-uniform monitor), and a little more
or less in each photo (a backlight's flicker, an exposure's timing). So:

- :func:`photo_gains`: each photo's gain ``g_j``, from the pixels whose
  monitor spot the stripes decoded. Each such pixel records ``g_j (a_i + b_i
  (m_j + beta_j d_ij))``: its black ``a_i`` and white span ``b_i``, the slide's
  mean ``m_j`` and the contrast the lens keeps ``beta_j`` of its detail
  ``d_ij`` (:mod:`capture.order`'s predictions). Alternating least squares;
  the gains' median is 1, so only the photos' differences are divided out.
- :func:`flat_field`: each pixel's white minus black, ``W_i``: from the
  reference pass (object removed: every pixel's own unobstructed path, so
  exposure, vignetting, fall-off and the monitor's non-uniformity at once),
  or, without one, fitted over the background seen directly in the object
  pass (a smooth surface through the brightest spans, an assumption the
  manifest records). Pixels the reference does not see well (off the monitor,
  at its edge) take the smooth surface.

Frames, reference frames and checkerboard photos are then ``x_ij / (g_j W_i)`` (the gains only where they
spread by more than :data:`FLICKER_MIN`).
"""

from __future__ import annotations

import numpy as np

#: Degree of the smooth white surface (a 2-D polynomial: vignetting and a monitor's fall-off are smooth).
DEGREE = 4
#: A pixel's own white is used where it lies within this share of the smooth surface (elsewhere: the surface).
OWN = 0.1
#: Pixels the surface is fitted to (at most).
FIT_PIXELS = 20000
#: Rounds of the gains (the solid photos' gains and the pixels' black and white, alternately).
ROUNDS = 4
#: A slide is uniform around a pixel when its neighbouring cells differ by at most this (of full white).
FLAT = 0.01
#: Gains are divided out when they spread by more than this (std): below it lies the measurement's own
#: error on ideal photographs (0.3% on the test's 32 x 32 sphere; the prediction is a cell's mean).
FLICKER_MIN = 0.005
#: A photo whose light on those pixels is below this share of their white is not measured (a dark slide's
#: 8-bit codes miss its level by a few per cent of itself, which would read as a gain).
DIM = 0.3
#: Fewest pixels around which a photo's slide is uniform for its gain to be measured.
MIN_FLAT = 30


def photo_gains(x: np.ndarray, pred: np.ndarray, rough: np.ndarray, const: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each photo's exposure gain (median 1 over the solid photos), and which photos it was measured for.

    ``x`` ``(P, S)`` linear photos of decoded pixels (in photo order, photo ``j`` showing slide ``j``), ``pred``
    and ``rough`` ``(P, S)`` the slides' emission predicted there and its unevenness around each pixel
    (:func:`capture.order.predict`), ``const`` ``(S,)`` which slides are solid (the grey ramp, black, white).
    Each pixel's black ``a_i`` and white span ``b_i`` come from the solid photos alone; a photo's gain is then
    ``sum_i x_ij / sum_i (a_i + b_i B_ij)`` over the pixels around which its slide is uniform (so that what
    the pixel's footprint and the lens see of it is the prediction). A photo with fewer than
    :data:`MIN_FLAT` such pixels, or less than :data:`DIM` of their white on them, is not measured (gain 1).
    """
    x = np.asarray(x, dtype=np.float64)
    c = np.flatnonzero(const)
    flat = rough <= FLAT
    g = np.ones(x.shape[1])
    for _ in range(ROUNDS):
        e, y = pred[:, c], x[:, c] / g[c]
        em, ym = e.mean(axis=1, keepdims=True), y.mean(axis=1, keepdims=True)
        var = ((e - em) ** 2).sum(axis=1)
        b = np.where(var > 0, ((e - em) * (y - ym)).sum(axis=1) / np.maximum(var, 1e-300), 0.0)
        a = ym[:, 0] - b * em[:, 0]
        q = np.where(flat, a[:, None] + b[:, None] * pred, 0.0).sum(axis=0)
        measured = (flat.sum(axis=0) >= MIN_FLAT) & (q > DIM * np.where(flat, b[:, None], 0.0).sum(axis=0))
        g = np.where(measured, np.where(flat, x, 0.0).sum(axis=0) / np.maximum(q, 1e-300), 1.0)
        g /= np.median(g[c])
        g[~measured] = 1.0
    return g, measured


def _design(yy: np.ndarray, xx: np.ndarray, h: int, w: int) -> np.ndarray:
    """The monomials ``y^p x^q`` (``p + q <= DEGREE``) of pixel coordinates scaled to [-1, 1]."""
    y = 2 * yy / max(h - 1, 1) - 1
    x = 2 * xx / max(w - 1, 1) - 1
    return np.stack([y**p * x**q for p in range(DEGREE + 1) for q in range(DEGREE + 1 - p)], axis=-1)


def smooth_white(span: np.ndarray, use: np.ndarray, upper: bool = False, seed: int = 0) -> tuple[np.ndarray, float]:
    """A smooth surface ``(h, w)`` through ``span`` on the pixels ``use``, and its rms misfit there (relative).

    ``upper``: fit the upper envelope (drop pixels more than 3% below the surface and fit again): the
    background's white where darker spans are pixels seeing through the object.
    """
    h, w = span.shape
    yy, xx = np.nonzero(use)
    if len(yy) < (DEGREE + 1) * (DEGREE + 2):  # twice the surface's terms
        msg = f"only {len(yy)} pixels see the monitor's white: too few to measure the camera's response to it"
        raise ValueError(msg)
    if len(yy) > FIT_PIXELS:
        pick = np.random.default_rng(seed).choice(len(yy), FIT_PIXELS, replace=False)
        yy, xx = yy[pick], xx[pick]
    A, s = _design(yy.astype(float), xx.astype(float), h, w), span[yy, xx]
    keep = np.ones(len(s), bool)
    for _ in range(4 if upper else 1):
        coef = np.linalg.lstsq(A[keep], s[keep], rcond=None)[0]
        fit = A @ coef
        if upper:
            keep = s >= 0.97 * fit
    gy, gx = np.mgrid[0:h, 0:w]
    surface = (_design(gy.ravel().astype(float), gx.ravel().astype(float), h, w) @ coef).reshape(h, w)
    rms = float(np.sqrt(np.mean(((s[keep] - fit[keep]) / np.maximum(fit[keep], 1e-12)) ** 2)))
    return surface, rms


def flat_field(span: np.ndarray, seen: np.ndarray, own: bool = True, upper: bool = False) -> tuple[np.ndarray, dict]:
    """Each pixel's white ``W`` ``(h, w)`` from its white-minus-black ``span``, and what was done.

    ``seen``: the pixels that see the monitor (their span is worth fitting). With ``own`` (a reference pass)
    a pixel keeps its own span where it lies within :data:`OWN` of the smooth surface; elsewhere, and for
    every pixel without ``own``, the surface.
    """
    surface, rms = smooth_white(span, seen, upper=upper)
    floor = 0.05 * np.quantile(surface[seen], 0.99)
    surface = np.maximum(surface, floor)  # extrapolated past the monitor's edge: never near 0
    W = surface.copy()
    near = np.abs(span / surface - 1) <= OWN
    if own:
        W[near] = span[near]
    info = {"median": float(np.median(W[seen])), "min": float(W[seen].min()), "max": float(W[seen].max()),
            "surface_rms": round(rms, 5), "own_pixels": int(near.sum()) if own else 0,
            "surface_pixels": int(W.size - (near.sum() if own else 0))}
    return W.astype(np.float32), info
