"""Two methods from the calibration stripes: Zongker et al.'s rectangles, and Gray-code correspondences.

Both read the coarse-to-fine Gray-code stripe backdrops every acquisition
starts with (Section 3; ``acquisition.backdrops.stripe_profile``), one axis at a
time: row stripes locate a pixel's source rows, column stripes its columns.

- **zongker** (Zongker, Werner, Curless & Salesin, SIGGRAPH 1999): each
  pixel sees one axis-aligned rectangle of the backdrop, evenly weighted, so
  in front of a stripe pattern ``p_l`` it records ``C_l = F + rho mean(p_l
  over [a, b))`` along each axis. The interval ``[a, b)`` that best explains
  the normalised signals ``(C_l - F) / rho`` of every level (least squares)
  is found coarse to fine: at each level the previous interval's ends, on a
  grid twice as fine, move by up to ``window`` cells each way.
- **graycode** (correspondence by Gray codes with inverse patterns, the ground
  truth pipeline of TOM-Net, CVPR 2018): every stripe is shown again
  inverted; a bit is 1 where the pattern is brighter than its inverse; the
  Gray code decodes to one backdrop cell per pixel and axis: the one-pixel
  mapping learned methods train on.

The matte of both is one box per pixel (:mod:`extract.boxes`).
"""

from __future__ import annotations

import numpy as np

from envmatte.acquisition import plan as plan_mod
from envmatte.errors import AcquisitionError

from . import mask as mask_mod
from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels

AXES = ("row", "col")


def stripe_frames(entries: list[dict], inverse: bool = False) -> dict:
    """``{axis: (frame positions by level 1..L, profiles (L, n) or None)}``, checked complete.

    Raises
    ------
    AcquisitionError
        If an axis lacks a level (or, with ``inverse``, an inverted stripe).
    """
    out = {}
    for axis in AXES:
        found = {}
        for i, e in enumerate(entries):
            if e.get("family") == "stripes" and e.get("axis") == axis and bool(e.get("inverse")) == inverse:
                found[int(e["level"])] = i
        levels = {int(entries[i].get("levels") or 0) for i in found.values()}
        L = max(found) if found else 0
        if not found or sorted(found) != list(range(1, L + 1)) or len(levels) > 1:
            what = "inverted stripe" if inverse else "stripe"
            msg = (f"every {what} level 1..L of the {axis}-based stripes is needed; the acquisition has "
                   f"levels {sorted(found)}")
            raise AcquisitionError(msg)
        out[axis] = np.array([found[lv] for lv in range(1, L + 1)])
    return out


def _profiles(entries: list[dict], index: np.ndarray, n: int) -> np.ndarray:
    """The ``(L, n)`` patterns the frames at ``index`` showed, along their axis."""
    return np.stack([plan_mod.profile(entries[i], n)[1] for i in index])


def cell_start(x: np.ndarray, n: int, cells: int) -> np.ndarray:
    """First texel of stripe cell ``x`` of ``cells`` (texel ``t`` lies in cell ``floor(t cells / n)``)."""
    return -(-(np.asarray(x) * n) // cells)


def interval_search(z: np.ndarray, profiles: np.ndarray, window: int = 3):
    """Zongker et al.'s 1-D search: the ``[a, b)`` whose pattern means best match ``z`` ``(P, L)``.

    Returns ``(a, b, residual)`` in texels; ``residual`` is the least-squares
    misfit relative to ``||z||``.
    """
    P, L = z.shape
    n = profiles.shape[1]
    S = np.concatenate([np.zeros((L, 1)), np.cumsum(profiles, axis=1)], axis=1)  # S[l, x] = sum p_l[:x]
    a, b = np.zeros(P, int), np.ones(P, int)  # [0, n) on a grid of one cell
    steps = np.arange(-window, window + 1)
    for level in range(1, L + 1):
        cells = 2**level
        A = np.clip(2 * a[:, None, None] + steps[None, :, None], 0, cells - 1)  # (P, 2w+1, 1)
        B = np.clip(2 * b[:, None, None] + steps[None, None, :], 1, cells)  # (P, 1, 2w+1)
        A, B = np.broadcast_arrays(A, B)
        ta, tb = cell_start(A, n, cells), cell_start(B, n, cells)
        ok = tb > ta
        mean = (S[:, tb] - S[:, ta]) / np.maximum(tb - ta, 1)  # (L, P, c, c)
        err = ((mean - z.T[:, :, None, None]) ** 2).sum(axis=0)
        err = np.where(ok, err, np.inf).reshape(P, -1)
        best = np.argmin(err, axis=1)
        a, b = A.reshape(P, -1)[np.arange(P), best], B.reshape(P, -1)[np.arange(P), best]
        res = err[np.arange(P), best]
    zz = np.einsum("pl,pl->p", z, z)
    return cell_start(a, n, 2**L), cell_start(b, n, 2**L), np.sqrt(res / np.where(zz > 0, zz, 1.0))


def gray_decode(bits: np.ndarray) -> np.ndarray:
    """Cell index of Gray-code bits ``(P, L)``, most significant (level 1) first."""
    binary = np.bitwise_xor.accumulate(bits.astype(int), axis=1)
    return binary @ (1 << np.arange(bits.shape[1])[::-1])


def _box_matte(acq, fg, solve, desc, progress, workers, batch, meta) -> EnvironmentMatte:
    extra = {} if batch is None else {"batch": batch}
    F, rho, px, parts = stream_pixels(acq, fg, solve, desc=desc, progress=progress, workers=workers, **extra)
    c = acq.shape[2]
    if not parts:
        parts = {"box_index": np.full((0, c, 1, 4), -1, np.int32), "box_weight": np.zeros((0, c, 1), np.float32)}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=int(acq.manifest["n"]),
                            channels=list(acq.manifest["channels"]), meta=meta, **parts)


def _batch(sig, ambient, per_axis):
    """One box per pixel and channel from ``per_axis(s, F, rho, axis) -> (start, stop, residual)``."""
    black, solid, b = ambient
    P, C, _ = sig.shape
    out = {"box_index": np.full((P, C, 1, 4), -1, np.int32), "box_weight": np.zeros((P, C, 1), np.float32),
           "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool)}
    for ch in range(C):
        s = sig[:, ch]
        F, rho = mask_mod.ambient_and_attenuation(s[:, black], s[:, solid], b)
        ends = [per_axis(s, F, rho, axis) for axis in AXES]
        lit = rho > 0  # no light from the backdrop: W = 0
        out["box_index"][lit, ch, 0] = np.stack([ends[0][0], ends[0][1], ends[1][0], ends[1][1]], axis=1)[lit]
        out["box_weight"][lit, ch, 0] = 1.0
        out["residual"][:, ch] = np.stack([ends[0][2], ends[1][2]], axis=1)
    return out


def extract_rectangles(acq, fg: np.ndarray, *, window: int, progress: bool = True, workers: int | None = None,
                       batch: int | None = None) -> EnvironmentMatte:
    """Zongker et al.'s matte: one rectangle per pixel from the stripe frames."""
    n = int(acq.manifest["n"])
    index = stripe_frames(acq.entries)
    prof = {axis: _profiles(acq.entries, index[axis], n) for axis in AXES}

    def per_axis(s, F, rho, axis):
        z = (s[:, index[axis]] - F[:, None]) / np.where(rho > 0, rho, 1.0)[:, None]
        return interval_search(z, prof[axis], window)

    ambient = ambient_frames(acq.entries)
    return _box_matte(acq, fg, lambda sig: _batch(sig, ambient, per_axis), "extracting (zongker)", progress,
                      workers, batch, {"m": sum(len(v) for v in index.values()), "levels": len(index["row"])})


def extract_correspondences(acq, fg: np.ndarray, *, progress: bool = True, workers: int | None = None,
                            batch: int | None = None) -> EnvironmentMatte:
    """Gray-code correspondence: one backdrop cell per pixel, decoded from each stripe and its inverse."""
    n = int(acq.manifest["n"])
    plain, inverse = stripe_frames(acq.entries), stripe_frames(acq.entries, inverse=True)
    L = len(plain["row"])

    def per_axis(s, F, rho, axis):
        diff = s[:, plain[axis]] - s[:, inverse[axis]]
        x = gray_decode(diff > 0)
        contrast = np.abs(diff).min(axis=1) / np.where(rho > 0, rho, np.inf)
        # residual 1: some bit was not decided at all
        return cell_start(x, n, 2**L), cell_start(x + 1, n, 2**L), np.clip(1.0 - contrast, 0.0, 1.0)

    ambient = ambient_frames(acq.entries)
    return _box_matte(acq, fg, lambda sig: _batch(sig, ambient, per_axis), "extracting (graycode)", progress,
                      workers, batch, {"m": 2 * sum(len(v) for v in plain.values()), "levels": L})
