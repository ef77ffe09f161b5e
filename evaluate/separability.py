"""How much of a scene's error is separability: which pixels the truth says are not separable, how well
:func:`extract.separability.ambiguous` finds them, and the separable model against the capture and the
capture against the truth renders.

A pixel is **non-separable** in the truth when the product of its true marginals puts more than ``SECOND``
of its weight on ghosts (:func:`truth_ghost_map`, :mod:`evaluate.ghosts`). :func:`regions` splits one pixel's
transport into its separate regions (for picking a clean two-region pixel to draw).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from envmatte.acquisition import backdrops
from envmatte.extract.separability import GAP, REL, ambiguous

from .ghosts import ghost_map
from .oracle import oracle_matte

#: Ghost weight over which a pixel counts as having ghosts (a second region of this share and more).
SECOND = 0.1


def regions(row: np.ndarray, cols: np.ndarray, n: int, rel: float = REL, gap: int = GAP) -> np.ndarray:
    """Weights of the separate regions of one pixel's transport (texels ``cols`` with weights ``row``),
    largest first."""
    if not len(cols):
        return np.zeros(0)
    keep = row >= rel * row.max()
    r, c, w = cols[keep] // n, cols[keep] % n, row[keep]
    r0, c0 = r.min(), c.min()
    img = np.zeros((r.max() - r0 + 1, c.max() - c0 + 1), bool)
    img[r - r0, c - c0] = True
    # texels within gap of each other join: dilate, label, read the labels back at the texels
    grown = ndimage.binary_dilation(img, np.ones((2 * (gap // 2) + 1,) * 2, bool)) if gap > 1 else img
    labels, k = ndimage.label(grown, np.ones((3, 3), bool))
    sums = np.bincount(labels[r - r0, c - c0], weights=w, minlength=k + 1)[1:]
    return np.sort(sums)[::-1]


def truth_ghost_map(acq, mask: np.ndarray) -> np.ndarray:
    """``(h, w)``: the separable oracle's ghost weight per pixel (:mod:`evaluate.ghosts`): the share of the
    product of the true marginals that lands where the true transport is dark. Over ``SECOND``: the truth
    says the pixel is not separable (its product has ghosts), measured on lit cells grown by one, so that a
    sampled footprint is not taken for a non-separable one; NaN off ``mask`` or where nothing is lit."""

    return ghost_map(oracle_matte(acq, 0.0, mask), acq.transport(0))


def flag_scores(matte, truth_ghosts: np.ndarray) -> dict:
    """``non_separable`` (the truth's fraction of ghost pixels among the matte's scored pixels) and the
    ambiguity flag's ``ambiguous_precision`` and ``ambiguous_recall`` against them (NaN where undefined)."""
    g = truth_ghosts.ravel()[np.asarray(matte.pixels)]
    scored = np.isfinite(g)
    truth = scored & (np.nan_to_num(g) > SECOND)
    flag = ambiguous(matte)[:, 0] & scored
    hits = int((flag & truth).sum())
    nan = float("nan")
    return {"non_separable": float(truth.sum() / scored.sum()) if scored.any() else nan,
            "ambiguous_precision": hits / int(flag.sum()) if flag.any() else nan,
            "ambiguous_recall": hits / int(truth.sum()) if truth.any() else nan}


def _capture_composites(acq):
    """The traced transport's own composites ``F + T B`` ``(h, w, c)``, one per ground-truth checkerboard."""

    n = int(acq.manifest["n"])
    h, w, c = acq.shape
    T = [acq.transport(ch) for ch in range(c)]
    F = acq.truth["F"][:].reshape(-1, c)
    for entry in acq.manifest["truth"]["checkerboards"]:
        B = backdrops.checkerboard(n, entry["size"], entry.get("offset", 0))
        yield B, np.stack([F[:, ch] + T[ch] @ B.ravel() for ch in range(c)], axis=-1).reshape(h, w, c)


def separability_mse(acq, mask: np.ndarray) -> float:
    """Mean MSE over ``mask`` and the ground-truth checkerboards between the separable oracle's composite and
    the traced transport's own (``F + T B``): the row-times-column model against the capture it was made
    from, without the truth renders' noise. It holds the capture's own Monte Carlo noise too, which the
    product of the marginals averages away: on a broad glossy lobe sampled by 64 paths it can exceed the
    oracle's MSE against the (less noisy) truth renders."""

    oracle = oracle_matte(acq, 0.0, mask)
    errs = [float(((oracle.composite(B) - exact) ** 2)[mask].mean()) if mask.any() else 0.0
            for B, exact in _capture_composites(acq)]
    return float(np.mean(errs))


def capture_mse(acq, mask: np.ndarray) -> float:
    """Mean MSE over ``mask`` of the traced transport's own composites against the ground-truth renders: what
    a method that recovered the capture's transport exactly would score. The capture is traced at the
    scene's spp and the truth rendered at ``truth_spp``, so this is their Monte Carlo noise together; where
    it exceeds ``oracle_mse`` (a broad lobe, which the separable product smooths) a method faithful to the
    capture cannot go below the separable oracle."""
    gt = acq.truth["checker"][:]
    errs = [float(((exact - gt[..., j]) ** 2)[mask].mean()) if mask.any() else 0.0
            for j, (_, exact) in enumerate(_capture_composites(acq))]
    return float(np.mean(errs))
