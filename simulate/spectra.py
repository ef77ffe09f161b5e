"""Channels as spectra: display primary emission times camera sensitivity (Section 5.2).

The paper handles dispersion by showing the patterns in each display primary in
turn to a monochrome camera and extracting one matte per channel. A channel is
therefore the light of one primary as the camera sees it: its weight per
wavelength is the primary's emission spectrum times the sensor's spectral
sensitivity. All spectra come from colour-science's datasets; nothing is typed
in here.

A channel's spectrum is split into a few wavelength bins of equal weight; each
bin is traced with its own IOR (:mod:`simulate.materials`) and the channel's
transport is the weighted sum of its bins' transports.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from envmatte.errors import EnvmatteError

#: Display primaries (colour-science ``MSDS_DISPLAY_PRIMARIES``); the paper used an LCD monitor.
DEFAULT_DISPLAY = "Apple Studio Display"
#: Monochrome sensor response: CIE 1924 photopic V(lambda), a silicon sensor behind an IR-cut
#: filter tuned to the eye (colour-science has no monochrome camera dataset).
MONO_SENSOR = "mono"
MONO_RESPONSE = "CIE 1924 Photopic Standard Observer"
PRIMARIES = ("red", "green", "blue")
#: Spectral sampling (nm) shared by every dataset after alignment.
GRID = np.arange(380.0, 781.0, 5.0)


class SpectrumError(EnvmatteError):
    """A display, sensor or primary that colour-science does not know."""


def displays() -> list[str]:
    from colour.characterisation import MSDS_DISPLAY_PRIMARIES

    return sorted(MSDS_DISPLAY_PRIMARIES)


def sensors() -> list[str]:
    from colour.characterisation import MSDS_CAMERA_SENSITIVITIES

    return [MONO_SENSOR, *sorted(MSDS_CAMERA_SENSITIVITIES)]


def _on_grid(sd) -> np.ndarray:
    """Values of a colour-science (multi-)spectral distribution on :data:`GRID` (zero outside)."""
    values = np.asarray(sd.values, dtype=float)
    wl = np.asarray(sd.wavelengths, dtype=float)
    if values.ndim == 1:
        return np.interp(GRID, wl, values, left=0.0, right=0.0)
    return np.stack([np.interp(GRID, wl, v, left=0.0, right=0.0) for v in values.T], axis=1)


@cache
def emission(display: str, primary: str) -> np.ndarray:
    """Emission spectrum of a display primary on :data:`GRID` (``'white'``: all three at once)."""
    from colour.characterisation import MSDS_DISPLAY_PRIMARIES

    if display not in MSDS_DISPLAY_PRIMARIES:
        msg = f"unknown display {display!r}; colour-science has {displays()}"
        raise SpectrumError(msg)
    msds = MSDS_DISPLAY_PRIMARIES[display]
    table = _on_grid(msds)
    labels = list(msds.labels)
    if primary == "white":
        return table.sum(axis=1)
    if primary not in labels:
        msg = f"unknown primary {primary!r} of display {display!r}; it has {labels} (or 'white')"
        raise SpectrumError(msg)
    return table[:, labels.index(primary)]


@cache
def sensitivity(sensor: str, channel: str | None = None) -> np.ndarray:
    """Spectral sensitivity on :data:`GRID` of a sensor (``'mono'``) or one channel of an RGB camera."""
    from colour.characterisation import MSDS_CAMERA_SENSITIVITIES
    from colour.colorimetry import SDS_LEFS_PHOTOPIC

    if sensor == MONO_SENSOR:
        return _on_grid(SDS_LEFS_PHOTOPIC[MONO_RESPONSE])
    if sensor not in MSDS_CAMERA_SENSITIVITIES:
        msg = f"unknown sensor {sensor!r}; known: {sensors()}"
        raise SpectrumError(msg)
    msds = MSDS_CAMERA_SENSITIVITIES[sensor]
    labels = list(msds.labels)
    if channel not in labels:
        msg = f"sensor {sensor!r} is an RGB camera: a channel needs sensor_channel in {labels}, got {channel!r}"
        raise SpectrumError(msg)
    return _on_grid(msds)[:, labels.index(channel)]


def channel_spectrum(display: str, primary: str, sensor: str = MONO_SENSOR,
                     sensor_channel: str | None = None) -> np.ndarray:
    """Weight per wavelength of :data:`GRID` of one channel: emission times sensitivity.

    Not normalised; :func:`bins` normalises (each channel is white-balanced: a
    full-intensity backdrop gives 1 in every channel).
    """
    return emission(display, primary) * sensitivity(sensor, sensor_channel)


def bins(spectrum: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Split a spectrum on :data:`GRID` into ``count`` bins of equal weight.

    Returns
    -------
    centres : ndarray, shape (count,)
        Weighted mean wavelength (nm) of each bin: the wavelength it is traced at.
    weights : ndarray, shape (count,)
        Each bin's share of the channel's weight (sums to 1).
    """
    s = np.clip(np.asarray(spectrum, dtype=float), 0.0, None)
    if count < 1:
        msg = f"a channel needs at least one wavelength bin, got {count}"
        raise SpectrumError(msg)
    if s.sum() <= 0:
        msg = "the channel's spectrum is zero everywhere: the sensor does not see this primary"
        raise SpectrumError(msg)
    # the spectrum as a histogram over GRID's 5 nm cells; split at quantiles of its
    # (piecewise linear) cumulative weight, so every bin holds exactly 1 / count
    lo, hi = GRID - 2.5, GRID + 2.5
    cum = np.concatenate([[0.0], np.cumsum(s)]) / s.sum()
    cuts = np.interp(np.linspace(0, 1, count + 1), cum, np.concatenate([lo[:1], hi]))
    centres, weights = np.empty(count), np.empty(count)
    for i in range(count):
        a, b = np.maximum(lo, cuts[i]), np.minimum(hi, cuts[i + 1])
        part = s * np.clip(b - a, 0.0, None) / 5.0  # weight of each cell inside the bin
        weights[i] = part.sum()
        centres[i] = (part * (a + b) / 2).sum() / part.sum() if part.sum() > 0 else (cuts[i] + cuts[i + 1]) / 2
    return centres, weights / weights.sum()


def resolve_channel(channel: dict, spectra: dict) -> dict:
    """A ``[[channels]]`` table given by ``primary`` resolved to ``wavelengths`` and ``weights``.

    A table that already lists ``wavelengths`` is returned unchanged.
    """
    if "wavelengths" in channel:
        return channel
    primary = channel.get("primary")
    centres, weights = bins(channel_spectrum(spectra["display"], primary, spectra["sensor"],
                                             channel.get("sensor_channel")),
                            int(channel.get("bins", spectra["bins"])))
    return {**channel, "wavelengths": [round(float(c), 3) for c in centres], "weights": [float(w) for w in weights]}


def display_to_xyz(display: str) -> np.ndarray:
    """``3 x 3`` matrix from linear display RGB (primary intensities) to CIE XYZ.

    Columns are the XYZ of each primary (CIE 1931 2 degree observer), scaled
    so that white (all primaries at 1) has Y = 1.
    """
    from colour import MSDS_CMFS

    cmfs = _on_grid(MSDS_CMFS["CIE 1931 2 Degree Standard Observer"])
    M = np.stack([cmfs.T @ emission(display, p) for p in PRIMARIES], axis=1)
    return M / M[1].sum()


def to_srgb(rgb: np.ndarray, display: str = DEFAULT_DISPLAY) -> np.ndarray:
    """Linear display-RGB images ``(..., 3)`` to 8-bit sRGB through colour-science's encoding.

    The display's own primaries are mapped to XYZ (:func:`display_to_xyz`),
    then to sRGB with its transfer function; values outside the gamut are clipped.
    """
    import colour

    M = display_to_xyz(display)
    xyz = np.asarray(rgb, dtype=float) @ M.T
    # white balanced: the display's white is shown as sRGB white
    white = colour.XYZ_to_xy(M @ np.ones(3))
    srgb = colour.XYZ_to_sRGB(xyz, illuminant=white, chromatic_adaptation_transform="Bradford",
                              apply_cctf_encoding=True)
    return (np.clip(srgb, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
