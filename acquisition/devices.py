"""The display and the camera: what happens to a pattern before and after the object.

Both are optional and off by default (the ideal linear display and a noiseless
camera); a scene's ``[display]`` and ``[sensor]`` tables turn them on.

- Display (:func:`show`): pattern values in [0, 1] are optionally
  pre-compensated for the display's transfer function, quantised to the
  display's bit depth, passed through its transfer function (a power law
  ``v**gamma`` or the sRGB EOTF) and lifted by its black level. The light
  transport is linear in what the display *emits*, so a row pattern stays a
  row pattern: :func:`show` applies to 1-D profiles as well as images.
- Camera (:func:`capture`): expected electrons ``x * exposure * full_well``,
  photon shot noise (Poisson), read noise (Gaussian, electrons), saturation at
  the full well, quantisation to ``bits``; returned in the input's units so
  that a noiseless camera is the identity.
"""

from __future__ import annotations

import numpy as np

SRGB = "srgb"


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def check_display(d: dict) -> None:
    """Raise ValueError naming the first bad ``[display]`` field."""
    g = d["gamma"]
    if not (g == SRGB or (_is_number(g) and 0 < g <= 5)):
        msg = f"display.gamma must be a number in (0, 5] or 'srgb', got {g!r}"
        raise ValueError(msg)
    if not isinstance(d["precompensate"], bool):
        msg = f"display.precompensate must be true or false, got {d['precompensate']!r}"
        raise ValueError(msg)
    if not (_is_number(d["black_level"]) and 0 <= d["black_level"] < 1):
        msg = f"display.black_level must be in [0, 1), got {d['black_level']!r}"
        raise ValueError(msg)
    _check_bits("display", d["bits"])


def check_sensor(s: dict) -> None:
    """Raise ValueError naming the first bad ``[sensor]`` field."""
    for key in ("shot_noise", "saturate"):
        if not isinstance(s[key], bool):
            msg = f"sensor.{key} must be true or false, got {s[key]!r}"
            raise ValueError(msg)
    for key in ("full_well", "exposure"):
        if not (_is_number(s[key]) and s[key] > 0):
            msg = f"sensor.{key} must be a positive number, got {s[key]!r}"
            raise ValueError(msg)
    if not (_is_number(s["read_noise"]) and s["read_noise"] >= 0):
        msg = f"sensor.read_noise must be a number of electrons >= 0, got {s['read_noise']!r}"
        raise ValueError(msg)
    if not (isinstance(s["seed"], int) and not isinstance(s["seed"], bool) and s["seed"] >= 0):
        msg = f"sensor.seed must be an integer >= 0, got {s['seed']!r}"
        raise ValueError(msg)
    _check_bits("sensor", s["bits"])


def _check_bits(where: str, bits) -> None:
    if not (isinstance(bits, int) and not isinstance(bits, bool) and (bits == 0 or 2 <= bits <= 16)):
        msg = f"{where}.bits must be 0 (no quantisation) or an integer in 2..16 (e.g. 8, 12, 16), got {bits!r}"
        raise ValueError(msg)


# ---- display ------------------------------------------------------------------------------

def eotf(v: np.ndarray, gamma) -> np.ndarray:
    """Display transfer function: signal in [0, 1] to emitted radiance in [0, 1]."""
    if gamma == SRGB:
        import colour

        return np.asarray(colour.models.eotf_sRGB(v), dtype=float)
    return np.asarray(v, dtype=float) ** float(gamma)


def eotf_inverse(e: np.ndarray, gamma) -> np.ndarray:
    """The signal that makes the display emit ``e``: what pre-compensation shows."""
    if gamma == SRGB:
        import colour

        return np.asarray(colour.models.eotf_inverse_sRGB(e), dtype=float)
    return np.asarray(e, dtype=float) ** (1.0 / float(gamma))


def quantise(v: np.ndarray, bits: int) -> np.ndarray:
    """Round values in [0, 1] to ``2**bits`` levels (identity for ``bits = 0``)."""
    if not bits:
        return v
    levels = (1 << int(bits)) - 1
    return np.round(np.asarray(v) * levels) / levels


def is_ideal_display(d: dict | None) -> bool:
    return d is None or (d["gamma"] == 1 and not d["bits"] and d["black_level"] == 0)


def show(values, d: dict | None) -> np.ndarray:
    """Radiance the display emits for pattern values in [0, 1].

    Notes
    -----
    ``e = b + (1 - b) EOTF(Q(P(v))))`` with black level ``b``, quantiser ``Q``
    and ``P`` the inverse EOTF when pre-compensating (identity otherwise). An
    uncompensated power law turns the cosine of Eq. (2) into a sum of its
    harmonics ``2f, 3f, ...``; pre-compensation leaves only ``Q``'s error.
    """
    v = np.asarray(values, dtype=float)
    if is_ideal_display(d):
        return v
    v = np.clip(v, 0.0, 1.0)
    if d["precompensate"]:
        v = eotf_inverse(v, d["gamma"])
    e = eotf(quantise(v, d["bits"]), d["gamma"])
    b = float(d["black_level"])
    return b + (1.0 - b) * e


# ---- camera -------------------------------------------------------------------------------

def is_ideal_sensor(s: dict | None) -> bool:
    return s is None or (not s["shot_noise"] and s["read_noise"] == 0 and not s["bits"] and not s["saturate"])


def capture(x: np.ndarray, s: dict | None, rng: np.random.Generator) -> np.ndarray:
    """What the camera records for expected intensities ``x`` (float32, same units).

    Notes
    -----
    Electrons ``e = x * exposure * full_well``; ``e ~ Poisson(e)`` with shot
    noise, plus ``N(0, read_noise^2)``; clipped to ``[0, full_well]`` when
    saturating or quantising; ``bits`` rounds ``e / full_well`` to ``2**bits``
    levels. Divided back by ``exposure * full_well``, so an ideal camera returns ``x``.
    """
    x = np.asarray(x, dtype=np.float32)
    if is_ideal_sensor(s):
        return x
    well = float(s["full_well"])
    scale = float(s["exposure"]) * well
    e = x.astype(np.float64) * scale
    if s["shot_noise"]:
        e = rng.poisson(np.clip(e, 0.0, None)).astype(np.float64)
    if s["read_noise"]:
        e += rng.normal(0.0, float(s["read_noise"]), size=e.shape)
    if s["saturate"] or s["bits"]:
        e = np.clip(e, 0.0, well)
    if s["bits"]:
        e = quantise(e / well, s["bits"]) * well
    return (e / scale).astype(np.float32)


def noise_std(x, s: dict | None) -> np.ndarray:
    """Standard deviation of :func:`capture`'s noise at expected intensity ``x`` (same units).

    Shot noise ``sqrt(x / (exposure full_well))``, read noise
    ``read_noise / (exposure full_well)`` and the quantiser's ``step / sqrt(12)``
    add in quadrature. Zero for an ideal camera. Extraction uses it to stop
    fitting where the residual is down to the noise (the discrepancy principle).
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, None)
    if is_ideal_sensor(s):
        return np.zeros_like(x)
    scale = float(s["exposure"]) * float(s["full_well"])
    var = np.zeros_like(x)
    if s["shot_noise"]:
        var = var + x / scale
    var = var + (float(s["read_noise"]) / scale) ** 2
    if s["bits"]:
        step = float(s["full_well"]) / ((1 << int(s["bits"])) - 1) / scale
        var = var + step**2 / 12
    return np.sqrt(var)


def noise_sensor(level: float, base: dict) -> dict:
    """A sensor whose shot noise has standard deviation ``level`` at full-scale intensity 1.

    ``level = 1 / sqrt(full_well * exposure)``; ``level = 0`` turns shot noise off.
    Other fields (read noise, bits) come from ``base``.
    """
    if not (_is_number(level) and 0 <= level < 1):
        msg = f"noise level must be in [0, 1) (shot-noise std at full scale), got {level!r}"
        raise ValueError(msg)
    if level == 0:
        return {**base, "shot_noise": False}
    return {**base, "shot_noise": True, "full_well": 1.0 / (level**2 * float(base["exposure"]))}
