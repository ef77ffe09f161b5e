"""How much of a scene's error is separability: which pixels the truth says are not separable, how well
:func:`extract.separability.ambiguous` finds them, and the separable model's own error without Monte Carlo noise.

A pixel is **non-separable** in the truth when its transport has a second region: its texels of weight at
least ``REL`` of its largest, grouped into regions that are more than ``GAP`` texels apart, hold a second
region with at least ``SECOND`` of the largest region's weight.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from envmatte.extract.separability import GAP, REL, ambiguous, groups

#: A second region must carry this fraction of the first's weight to count.
SECOND = 0.1
#: Cells (texels per side) on which the product of the marginals is compared with the transport.
BLOCK = 8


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


def non_separable(T, pixels: np.ndarray, n: int, second: float = SECOND) -> np.ndarray:
    """``(P,)`` bool: the truth's non-separable pixels among ``pixels`` (rows of the CSR transport ``T``).

    Regions are labelled only where a marginal splits into separate groups (``extract.separability.groups``
    on the true row and column sums): two regions more than ``GAP`` apart split one of them, except in
    shapes such as a ring, which are taken as one region.
    """
    from envmatte.simulate.compose import marginal_operators

    T = T.tocsr()
    out = np.zeros(len(pixels), bool)
    m = (T[pixels] @ marginal_operators(n)).toarray()
    split = np.zeros(len(pixels), bool)
    for axis in (slice(1, n + 1), slice(n + 1, None)):
        w = m[:, axis]
        split |= groups(np.broadcast_to(np.arange(n), w.shape), w, REL, GAP) >= 2
    for i in np.flatnonzero(split):
        p = pixels[i]
        lo, hi = T.indptr[p], T.indptr[p + 1]
        s = regions(T.data[lo:hi], T.indices[lo:hi], n)
        out[i] = len(s) >= 2 and s[1] >= second * s[0]
    return out


def product_error(T, pixels: np.ndarray, n: int, block: int = BLOCK, max_cells: int = 1 << 20) -> np.ndarray:
    """``(P,)``: the fraction of each pixel's weight that the product of its true marginals puts elsewhere,
    ``||T - r c^T / |T| ||_1 / (2 |T|)``, on cells of ``block x block`` texels (0: separable; the ghosts'
    share otherwise). Cells, because a traced transport is a sample: 64 paths scattered over a smooth
    footprint are not the product of their marginals texel by texel, yet the footprint is. NaN where the
    product would exceed ``max_cells`` cells."""
    T = T.tocsr()
    out = np.zeros(len(pixels))
    for i, p in enumerate(pixels):
        lo, hi = T.indptr[p], T.indptr[p + 1]
        w, idx = T.data[lo:hi], T.indices[lo:hi]
        total = w.sum()
        if total <= 0:
            continue
        rows, ri = np.unique(idx // n // block, return_inverse=True)
        cols, ci = np.unique(idx % n // block, return_inverse=True)
        if len(rows) * len(cols) > max_cells:
            out[i] = np.nan
            continue
        dense = np.zeros((len(rows), len(cols)))
        np.add.at(dense, (ri, ci), w)
        prod = np.outer(dense.sum(1), dense.sum(0)) / total
        out[i] = np.abs(dense - prod).sum() / (2 * total)
    return out


def separability_errors(matte, acq) -> dict:
    """Over the matte's pixels (channel 0): ``non_separable`` (the truth's two-region fraction, module
    docstring), ``product_error`` (mean share of weight the product of the true marginals misplaces) and
    ``ghosts`` (pixels where it misplaces more than ``SECOND``), the flag's ``ambiguous_fraction`` and its
    precision and recall against the ghost pixels (``ambiguous_precision``, ``ambiguous_recall``)."""
    n = int(acq.manifest["n"])
    T = acq.transport(0)
    regions_truth = non_separable(T, matte.pixels, n)
    err = product_error(T, matte.pixels, n)
    ghosts = np.nan_to_num(err, nan=1.0) > SECOND
    flag = ambiguous(matte)[:, 0]
    hits = int((flag & ghosts).sum())
    return {"non_separable": float(regions_truth.mean()) if regions_truth.size else 0.0,
            "product_error": float(np.nanmean(err)) if err.size else 0.0,
            "ghosts": float(ghosts.mean()) if ghosts.size else 0.0,
            "ambiguous_fraction": float(flag.mean()) if flag.size else 0.0,
            "ambiguous_precision": hits / int(flag.sum()) if flag.any() else float("nan"),
            "ambiguous_recall": hits / int(ghosts.sum()) if ghosts.any() else float("nan")}


def truth_ghost_map(acq, mask: np.ndarray) -> np.ndarray:
    """``(h, w)``: the separable oracle's ghost weight per pixel (:mod:`evaluate.ghosts`): the share of the
    product of the true marginals that lands where the true transport is dark. Over ``SECOND``: the truth
    says the pixel is not separable (its product has ghosts), measured on lit cells grown by one, so that a
    sampled footprint is not taken for a non-separable one; NaN off ``mask`` or where nothing is lit."""
    from .ghosts import ghost_map
    from .oracle import oracle_matte

    return ghost_map(oracle_matte(acq, 0.0, mask), acq)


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
    from envmatte.simulate import backdrops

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
    from .oracle import oracle_matte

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
