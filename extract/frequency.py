"""The frequency methods' shared extraction: a family's frames -> ``X`` -> phase regions -> row and column weights.

Every frequency method (Qian et al.'s CS, Zhu & Yang's DFT, a user's own)
differs only in how one family's frames ``y`` become its band's complex
content ``X`` (a *transform* ``(y, family) -> (X, residual, capped)``); the
rest is shared and is here: the DC removal (``F + rho / 2``), Eqs. (6)-(8)
(phase regions, :mod:`extract.phase`), the threshold of Section 4.3.2 and
the ``L`` strongest lines (:mod:`extract.weights`), over batches of pixels
(:mod:`extract.stream`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from envmatte.errors import AcquisitionError

from . import mask as mask_mod
from . import phase, weights
from .families import Family, families, phase_q
from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels

#: Lines (rows or columns) kept per pixel.
MAX_LINES = 64
AXES = ("row", "col")


def pattern_mean(F: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The DC every frequency frame of a pixel shares: ``F + rho / 2``.

    Notes
    -----
    Eq. (5)'s patterns are ``(cos + 1) / 2``, which average 1/2, and
    ``sum_r W_row(r) = 1`` (Eq. (4)): so a pixel's mean over the period is
    ``F + rho / 2`` and what is left is the cosine part Eq. (3) models.
    """
    return F + rho / 2


@dataclass(frozen=True)
class FrequencyOptions:
    """Everything a batch needs besides its pixels' signals (one record, not thirteen arguments).

    Attributes
    ----------
    families : dict
        ``{'row': [Family, ...], 'col': [...]}`` (:func:`extract.families.families`).
    Q : dict
        ``Q`` of Eq. (7) per axis (None for ``k = 1``).
    black, solid : int
        Frame positions of the black and solid frames.
    b : float
        The solid frame's level.
    transform : callable
        ``transform(y, family, noise)`` -> ``(X, residual, capped)`` per pixel;
        ``noise`` is None or each pixel's relative residual the camera's noise leaves.
    threshold : float
        ``T`` of Section 4.3.2.
    max_lines : int
        ``L``, lines kept per pixel and axis.
    noise : NoiseModel, optional
        The camera noise model (:mod:`extract.noise`) that sets ``noise``.
    """

    families: dict
    Q: dict
    black: int
    solid: int
    b: float
    transform: Callable
    threshold: float
    max_lines: int
    noise: object = None

    @property
    def n(self) -> int:
        return self.families["row"][0].n


def noise_floor(y: np.ndarray, level: np.ndarray, model, rho=0.0) -> np.ndarray:
    """Relative residual ``sqrt(M) sigma / ||y||`` the noise alone leaves in ``y`` (B, M), ``sigma`` at
    intensity ``level`` and attenuation ``rho`` by ``model`` (:class:`extract.noise.NoiseModel`: the camera's
    noise and the backdrops' quantisation)."""
    norm = np.linalg.norm(y, axis=1)
    return np.sqrt(y.shape[1]) * model.std(level, rho) / np.where(norm > 0, norm, np.inf)


def _axis(s: np.ndarray, dc: np.ndarray, rho: np.ndarray, fams: list[Family], Q, opts: FrequencyOptions):
    """One channel's lines of one axis: every family's ``X`` (Eq. (3)), regions (Eqs. (6)-(8)), threshold, top ``L``."""
    Xq, res, cap = [], [], []
    for fam in fams:
        y = s[:, fam.index] - dc[:, None]
        noise = noise_floor(y, dc, opts.noise, rho) if opts.noise is not None else None
        X, r, capped = opts.transform(y, fam, noise)
        Xq.append(X)
        res.append(r)
        cap.append(capped)
    lines = phase.rows_from_regions(phase.region_weights(np.stack(Xq, axis=-1), Q))
    lines[rho <= 0] = 0.0  # no light reaches the pixel from the backdrop: W = 0
    idx, val = weights.top(weights.normalise_threshold(lines, opts.threshold), opts.max_lines)
    return idx, val, np.max(res, axis=0), np.any(cap, axis=0)


def solve_batch(sig: np.ndarray, opts: FrequencyOptions) -> dict:
    """Row and column weights of a batch of pixels ``(P, c, frames)``, every channel: Eqs. (3), (6)-(8), (4)."""
    P, C, _ = sig.shape
    out = empty_lines(P, C, min(opts.max_lines, opts.n))
    for ch in range(C):
        s = sig[:, ch]
        F, rho = mask_mod.ambient_and_attenuation(s[:, opts.black], s[:, opts.solid], opts.b)
        dc = pattern_mean(F, rho)
        for a, axis in enumerate(AXES):
            idx, val, res, cap = _axis(s, dc, rho, opts.families[axis], opts.Q[axis], opts)
            out[f"{axis}_index"][:, ch], out[f"{axis}_weight"][:, ch] = idx, val
            out["residual"][:, ch, a], out["capped"][:, ch, a] = res, cap
    return out


def empty_lines(P: int, C: int, L: int) -> dict:
    """The per-pixel arrays of an :class:`EnvironmentMatte` for ``P`` pixels, zero-filled."""
    return {"row_index": np.zeros((P, C, L), np.int32), "row_weight": np.zeros((P, C, L), np.float32),
            "col_index": np.zeros((P, C, L), np.int32), "col_weight": np.zeros((P, C, L), np.float32),
            "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool)}


def check_families(acq, complete: bool = False, method: str = "this method") -> dict:
    """The acquisition's frequency families, with the black and solid frames; with ``complete``, every frame id.

    Raises
    ------
    AcquisitionError
        Naming what is missing (and, for ``complete``, how to capture it).
    """
    ambient_frames(acq.entries)
    fams = families(acq.entries)
    for fam in (f for fl in fams.values() for f in fl):
        if complete and not fam.complete:
            full = max(1, fam.k // 2) * fam.N / fam.n
            msg = (f"method {method!r} needs all N={fam.N} frames of the {fam.axis}-based family "
                   f"(phase setting {fam.q}); the acquisition has M={fam.M}. Use --method qian, "
                   f"or capture every frame (envmatte simulate --method {method}, or --sigma {full:.4g})")
            raise AcquisitionError(msg)
    return fams


def extract_lines(acq, fg: np.ndarray, transform: Callable, *, threshold: float, max_lines: int,
                  noise=None, desc: str = "extracting", progress: bool = True,
                  workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """A frequency method's matte: ``transform`` on every family of every foreground pixel, then Eq. (4).

    Parameters
    ----------
    acq : Acquisition
    fg : ndarray of bool, shape (h, w)
        Foreground pixels.
    transform : callable
        ``transform(y, family, noise) -> (X, residual, capped)`` (see :class:`FrequencyOptions`).
    threshold, max_lines : float, int
        ``T`` of Section 4.3.2 and ``L``.
    noise : NoiseModel, optional
        Camera noise model (:mod:`extract.noise`) handed to ``transform`` as per-pixel ``noise``.

    Returns
    -------
    EnvironmentMatte
        With ``meta``: ``k``, ``N``, ``M`` (per phase setting), ``m`` (frequency frames).
    """
    fams = families(acq.entries)
    black, solid, b = ambient_frames(acq.entries)
    opts = FrequencyOptions(families=fams, Q={axis: phase_q(f) for axis, f in fams.items()}, black=black,
                            solid=solid, b=b, transform=transform, threshold=threshold, max_lines=max_lines,
                            noise=noise)
    extra = {} if batch is None else {"batch": batch}
    F, rho, px, lines = stream_pixels(acq, fg, lambda sig: solve_batch(sig, opts), desc=desc, progress=progress,
                                      workers=workers, **extra)
    c = acq.shape[2]
    lines = lines or empty_lines(0, c, max_lines)
    row = fams["row"][0]
    meta = {"k": row.k, "N": row.N, "M": [f.M for f in fams["row"]],
            "m": sum(f.M for fl in fams.values() for f in fl)}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, **lines, n=opts.n,
                            channels=list(acq.manifest["channels"]), meta=meta)
