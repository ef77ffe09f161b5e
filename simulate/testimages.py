"""Colour backdrops for the colour ground truth: a colour checkerboard and a photograph-like test image.

Both are ``(n, n, 3)`` linear intensities of the display's three primaries
(what each primary emits, in [0, 1]), row 0 at the top of the monitor. Colours
come from colour-science's ColorChecker dataset mapped into the display's own
primaries, so the ground truth and the composites share one colour space.
"""

from __future__ import annotations

import functools

import numpy as np

from . import spectra

#: colour-science's current X-Rite ColorChecker Classic chromaticities.
CHART = "ColorChecker24 - After November 2014"
#: The colour backdrops of the ground truth, by name (entries of ``truth.colour_backdrops``).
NAMES = ("colour-checkerboard", "test-image")


def colourchecker_rgb(display: str = spectra.DEFAULT_DISPLAY) -> np.ndarray:
    """The 24 ColorChecker patches as linear display RGB ``(24, 3)``, clipped to the gamut."""
    import colour

    cc = colour.CCS_COLOURCHECKERS[CHART]
    xyz = colour.xyY_to_XYZ(np.array(list(cc.data.values())))
    # the chart is specified under its illuminant; adapt its white to the display's white
    white = spectra.display_to_xyz(display) @ np.ones(3)
    src = colour.xy_to_XYZ(cc.illuminant)
    xyz = colour.adaptation.chromatic_adaptation_VonKries(xyz, src, white / white[1], transform="Bradford")
    rgb = xyz @ np.linalg.inv(spectra.display_to_xyz(display)).T
    return np.clip(rgb, 0.0, 1.0)


def colour_checkerboard(n: int, size: int, display: str = spectra.DEFAULT_DISPLAY) -> np.ndarray:
    """A checkerboard of ``size``-pixel squares: white squares alternate with the 24 chart colours in turn."""
    if size < 1:
        msg = f"checkerboard square size must be >= 1 monitor pixel, got {size}"
        raise ValueError(msg)
    patches = colourchecker_rgb(display)
    i = np.arange(n) // size
    cells = i[:, None] * (n // size + 1) + i[None, :]
    img = patches[(cells // 2) % len(patches)]
    white = (i[:, None] + i[None, :]) % 2 == 0
    img[white] = 1.0
    return img


def test_image(n: int, display: str = spectra.DEFAULT_DISPLAY, seed: int = 0) -> np.ndarray:
    """A photograph-like colour image (:func:`_test_image`), a copy of the last few made: a sweep's scoring
    asks for the same image for every run."""
    return _test_image(int(n), display, int(seed)).copy()


@functools.lru_cache(maxsize=4)
def _test_image(n: int, display: str, seed: int) -> np.ndarray:
    """A photograph-like colour image: natural-image statistics with a colour chart and a rainbow.

    The background has a ``1/f^1.8`` amplitude spectrum, like natural photographs
    (seeded noise, smooth with detail at every scale) in colour; a 6 x 4
    ColorChecker chart sits in the upper middle and a hue ramp along the
    bottom, all behind a grid of thin white lines, so dispersion shows as colour
    fringes on sharp white edges and ramps.
    """
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(n)[:, None]
    fx = np.fft.fftfreq(n)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    img = np.empty((n, n, 3))
    base = rng.standard_normal((n, n))
    for c in range(3):
        # correlated channels, like a real scene's colours
        noise = 0.7 * base + 0.3 * rng.standard_normal((n, n))
        field = np.real(np.fft.ifft2(np.fft.fft2(noise) / f**1.8))
        field = (field - field.mean()) / (4 * field.std())
        img[..., c] = np.clip(0.45 + field, 0.02, 0.98)
    img = img**2.2 * 0.8  # photographs are sRGB-like encoded: back to linear light, with headroom
    # thin white lines (a window's muntins): sharp white edges, where dispersion shows as fringes
    step, width = max(4, n // 12), max(1, n // 256)
    lines = (np.arange(n) % step) < width
    img[lines, :] = 1.0
    img[:, lines] = 1.0
    # the chart: 6 x 4 patches with black borders
    patches = colourchecker_rgb(display)
    cell = max(1, n // 12)
    y0, x0 = n // 8, n // 2 - 3 * cell
    for j in range(24):
        r, c = divmod(j, 6)
        ys, xs = y0 + r * cell, x0 + c * cell
        img[ys:ys + cell, xs:xs + cell] = 0.02
        b = max(1, cell // 8)
        img[ys + b:ys + cell - b, xs + b:xs + cell - b] = patches[j]
    # a hue ramp: fully saturated display colours along the bottom eighth
    hue = np.linspace(0, 1, n, endpoint=False)
    ramp = np.clip(np.abs(((hue[:, None] + np.array([0.0, 2 / 3, 1 / 3])) % 1) * 6 - 3) - 1, 0, 1)
    img[-n // 8:, :] = ramp[None, :, :]
    return np.clip(img, 0.0, 1.0)


def colour_backdrop(name: str, n: int, display: str = spectra.DEFAULT_DISPLAY, size: int | None = None) -> np.ndarray:
    """A colour backdrop by name (:data:`NAMES`)."""
    if name == "colour-checkerboard":
        return colour_checkerboard(n, size or max(1, n // 8), display)
    if name == "test-image":
        return test_image(n, display)
    msg = f"unknown colour backdrop {name!r}; known: {list(NAMES)}"
    raise ValueError(msg)


def channel_mix(scene) -> np.ndarray:
    """``(channels, 3)``: how much of each display primary every channel sees.

    A primary channel sees its primary only; a ``white`` channel (a monochrome
    capture of white patterns) sees each primary in proportion to the sensor's
    response to it; a channel given by wavelengths alone sees a grey image
    (equal thirds).
    """
    sp = scene.spectra
    rows = []
    for c in scene.channels:
        p = c.get("primary")
        if p in spectra.PRIMARIES:
            rows.append(np.eye(3)[spectra.PRIMARIES.index(p)])
        elif p == "white":
            resp = np.array([spectra.channel_spectrum(sp["display"], q, sp["sensor"], c.get("sensor_channel")).sum()
                             for q in spectra.PRIMARIES])
            rows.append(resp / resp.sum())
        else:
            rows.append(np.full(3, 1 / 3))
    return np.stack(rows)
