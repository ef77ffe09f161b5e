"""Chuang et al.'s single-image environment matting (SIGGRAPH 2000, Section 5): one colour backdrop.

For colourless, purely specular objects Chuang et al. trade accuracy for a
matte from one photograph (their real-time capture): each pixel sees one
point of the backdrop, attenuated equally in every channel, so in front of a
backdrop whose colour is distinct at every texel it records

    C - F = rho B(x, y),

three equations in the three unknowns ``rho``, ``x``, ``y``. Our backdrop
(:func:`acquisition.backdrops.colour_ramp`) is linear in the position,
``B = (x, y, 1 - (x + y) / 2)`` in the display's red, green and blue, so

    rho = d_b + (d_r + d_g) / 2,   x = d_r / rho,   y = d_g / rho,   d = C - F.

The matte holds that texel as one box per pixel, the same in every channel.

What the single image cannot show, the calibration frames every acquisition
starts with can: a pixel meets the assumptions where the Gray-code stripes,
decoded in each channel on their own (bit = brighter than half of that
channel's ``rho``), land on the texel the colour gave. A glossy pixel (a
broad lobe: the colour gives its mean, the stripes no clear bits), a pixel
that sees two places (a reflection over a refraction), a dispersive one (the
channels' stripes disagree) or a tinted one (the channels' ``rho`` differ)
fails that check; where more than ``tolerance`` of the foreground fails, the
extraction refuses with :class:`~envmatte.errors.AssumptionError`, naming
what failed, rather than return a matte that is wrong by construction.

Choices the paper leaves open (``docs/methods/chuang-single.md``): the backdrop's colour
code (ours is linear, so the decoding is exact, and uses the full range of
red and green); ``F`` from the calibration's black frame (the paper assumes
none; in a dark room ours is zero too); the assumption check (the paper has
none: its user knows the object).
"""

from __future__ import annotations

import numpy as np

from envmatte.errors import AcquisitionError, AssumptionError

from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels
from .stripes import AXES, gray_decode, stripe_frames

#: The display primaries the backdrop is drawn in, in the order the decoding reads them.
PRIMARIES = ("red", "green", "blue")


def ramp_frame(acq) -> int:
    """Index of the colour backdrop's frame; it needs one channel per display primary.

    Raises
    ------
    AcquisitionError
        Without a ``ramp`` frame, or unless the channels are the three primaries.
    """
    idx = [i for i, e in enumerate(acq.entries) if e.get("family") == "ramp"]
    if not idx:
        msg = "method 'chuang-single' needs the colour backdrop (a frame of family 'ramp'); the acquisition has none"
        raise AcquisitionError(msg)
    # a simulation records each channel's primary; a photograph's channels are named after them
    spectra = acq.manifest.get("channel_spectra") or []
    primaries = tuple(c.get("primary") for c in spectra) if spectra else tuple(acq.manifest.get("channels", ()))
    if primaries != PRIMARIES:
        names = list(acq.manifest.get("channels", []))
        msg = (f"method 'chuang-single' reads the colour backdrop with one camera channel per display primary "
               f"{list(PRIMARIES)}; this acquisition's channels are {names} (simulate with --channels rgb)")
        raise AcquisitionError(msg)
    return idx[0]


def decode(d: np.ndarray, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rho, x, y)`` of signals ``d = C - F`` ``(P, 3)`` in front of the colour ramp (module docstring).

    ``x`` and ``y`` are in ``[0, 1]`` (clipped); where ``rho <= eps`` no light came from the backdrop: all zero.
    """
    d = np.asarray(d, dtype=float)
    rho = d[:, 2] + (d[:, 0] + d[:, 1]) / 2
    lit = rho > eps
    safe = np.where(lit, rho, 1.0)
    x = np.where(lit, np.clip(d[:, 0] / safe, 0.0, 1.0), 0.0)
    y = np.where(lit, np.clip(d[:, 1] / safe, 0.0, 1.0), 0.0)
    return np.where(lit, rho, 0.0), x, y


def texel(u: np.ndarray, n: int) -> np.ndarray:
    """The texel (row or column) of position ``u`` in ``[0, 1]``."""
    return np.clip(np.floor(np.asarray(u) * n), 0, n - 1).astype(np.int64)


def stripe_texels(s: np.ndarray, F: np.ndarray, rho: np.ndarray, index: dict, n: int) -> dict:
    """Per axis, the first texel of the Gray-code cell each pixel's stripes decode to (one channel).

    ``s`` ``(P, frames)``; a bit is 1 where the stripe frame is brighter than ``F + rho / 2``.
    """
    out = {}
    for axis in AXES:
        bits = s[:, index[axis]] > (F + rho / 2)[:, None]
        cells = 2 ** bits.shape[1]
        out[axis] = (gray_decode(bits) * n) // cells
    return out


def _batch(sig: np.ndarray, frame: int, index: dict, ambient, n: int, agree: float, tint: float) -> dict:
    black, solid, b = ambient
    P, C, _ = sig.shape
    F = sig[:, :, black]
    rho_c = np.maximum((sig[:, :, solid] - F) / b, 0.0)
    rho, x, y = decode(sig[:, :, frame] - F)
    r, c = texel(y, n), texel(x, n)
    # the check: every channel's stripes land on the colour's texel, and the channels attenuate alike
    miss = np.zeros(P)
    for ch in range(C):
        st = stripe_texels(sig[:, ch], F[:, ch], rho_c[:, ch], index, n)
        miss = np.maximum(miss, np.maximum(np.abs(st["row"] - r), np.abs(st["col"] - c)))
    mean = rho_c.mean(axis=1)
    spread = np.where(mean > 0, np.ptp(rho_c, axis=1) / np.where(mean > 0, mean, 1.0), 0.0)
    lit = rho > 0
    box = np.stack([r, r + 1, c, c + 1], axis=1).astype(np.int32)
    out = {"box_index": np.full((P, C, 1, 4), -1, np.int32), "box_weight": np.zeros((P, C, 1), np.float32),
           "residual": np.zeros((P, C, 2), np.float32), "rho_single": np.repeat(rho[:, None], C, axis=1),
           "far": lit & (miss > agree), "tinted": lit & (spread > tint)}
    out["box_index"][lit] = box[lit][:, None, None, :]
    out["box_weight"][lit] = 1.0
    out["residual"][:, :, 0] = np.minimum(miss / n, 1.0)[:, None]
    out["residual"][:, :, 1] = np.minimum(spread, 1.0)[:, None]
    return out


def extract_single(acq, fg: np.ndarray, *, tolerance: float, agree: float, tint: float, progress: bool = True,
                   workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Chuang et al.'s single-image matte: one texel per pixel from the colour backdrop (module docstring).

    Parameters
    ----------
    tolerance : float
        Largest fraction of the lit foreground that may fail the assumption check before the extraction refuses.
    agree : float
        How far the stripes' cell may lie from the colour's texel and still agree, as a fraction of ``n``
        (a pixel's footprint on the backdrop spreads its finest stripes' bits).
    tint : float
        Largest relative spread of a pixel's ``rho`` over the channels for it to count as colourless.

    Raises
    ------
    AssumptionError
        If more than ``tolerance`` of the lit foreground pixels contradict the assumptions.
    """
    n = int(acq.manifest["n"])
    frame, index, ambient = ramp_frame(acq), stripe_frames(acq.entries), ambient_frames(acq.entries)
    extra = {} if batch is None else {"batch": batch}
    F, rho, px, parts = stream_pixels(
        acq, fg, lambda sig: _batch(sig, frame, index, ambient, n, agree * n, tint),
        desc="extracting (chuang-single)", progress=progress, workers=workers, **extra)
    c = acq.shape[2]
    if not parts:
        parts = {"box_index": np.full((0, c, 1, 4), -1, np.int32), "box_weight": np.zeros((0, c, 1), np.float32),
                 "rho_single": np.zeros((0, c)), "far": np.zeros(0, bool), "tinted": np.zeros(0, bool)}
    far, tinted = parts.pop("far"), parts.pop("tinted")
    lit = parts["box_weight"][:, 0, 0] > 0
    checked = max(1, int(lit.sum()))
    failed = {"see a place the stripes do not confirm (glossy, several places, or dispersive)": far.sum() / checked,
              "are tinted (their channels' rho differ)": tinted.sum() / checked}
    bad = (far | tinted).sum() / checked
    if bad > tolerance:
        why = "; ".join(f"{v:.0%} {k}" for k, v in failed.items() if v > 0)
        msg = (f"the single-image mode assumes a colourless, purely specular object, but {bad:.0%} of the "
               f"{int(lit.sum())} lit foreground pixels contradict it (tolerance {tolerance:.0%}): {why}")
        raise AssumptionError(msg)
    # rho from the one image (the paper's), not from the solid frame
    rows, cols = np.divmod(px, acq.shape[1])
    rho[rows, cols] = parts.pop("rho_single")
    meta = {"m": 1, "assumption_failures": {k: float(v) for k, v in failed.items()}, "tolerance": tolerance}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
