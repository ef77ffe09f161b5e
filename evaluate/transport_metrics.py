"""Metrics that see the transport itself, not only composites: where a matte puts each pixel's light.

A composite's error hides misplaced weight wherever the background happens to be alike (a checkerboard's
squares), and a centroid distance is dominated by small far-off weights and says nothing for a pixel that
sees two places (its centroid lies between them). These compare each pixel's extracted row and column
marginals, ``sum_c W(r, c)`` and ``sum_r W(r, c)``, with the true transport's, both normalised to sum 1:

- ``transport_w1_px``: the 1-D Wasserstein (earth mover's) distance of the row marginals plus that of the
  column marginals, in backdrop texels (``sum |CDF_a - CDF_b|``), averaged over the scored pixels where the
  matte found light;
- ``transport_far``: the fraction of scored pixels over 5 texels, or where the matte found nothing;
- ``misplaced_weight``: the total-variation distance ``(1/2) sum |a - b|`` of the row marginals and of the
  column marginals, averaged: the fraction of a pixel's weight on wrong rows or columns (1 where the
  matte found nothing).

Scored pixels are those in both masks that receive light from the backdrop (as for the source error).
"""

from __future__ import annotations

import numpy as np

#: Texels beyond which a pixel's transport counts as far off (``transport_far``).
FAR_PX = 5.0


def matte_marginals(matte, channel: int, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised row and column marginals ``(len(sel), n)`` of matte pixels ``sel`` (indices into
    ``matte.pixels``): separable lines ``W_row sum(W_col)`` and ``W_col sum(W_row)``, plus each box's weight
    spread evenly over its rows and its columns. Cells (:mod:`extract.cells`) keep the marginals, so they
    do not enter."""
    n, B = matte.n, len(sel)
    rows, cols = np.zeros((B, n)), np.zeros((B, n))
    rw, cw = matte.row_weight[sel, channel].astype(float), matte.col_weight[sel, channel].astype(float)
    if rw.shape[1]:
        ri, ci = matte.row_index[sel, channel], matte.col_index[sel, channel]
        b = np.repeat(np.arange(B), rw.shape[1])
        np.add.at(rows, (b, np.maximum(ri, 0).ravel()), (rw * cw.sum(1, keepdims=True)).ravel())
        np.add.at(cols, (b, np.maximum(ci, 0).ravel()), (cw * rw.sum(1, keepdims=True)).ravel())
    bi, bw = matte.box_index[sel, channel], matte.box_weight[sel, channel].astype(float)
    live = (bi[..., 0] >= 0) & (bw > 0)
    if live.any():
        # each box adds a constant over [start, stop): a step up and a step down, summed by one cumsum
        p, j = np.nonzero(live)
        box, wt = bi[p, j], bw[p, j]
        for out, (a, z) in ((rows, (0, 1)), (cols, (2, 3))):
            steps = np.zeros((B, n + 1))
            level = wt / (box[:, z] - box[:, a])
            np.add.at(steps, (p, box[:, a]), level)
            np.add.at(steps, (p, box[:, z]), -level)
            out += np.cumsum(steps, axis=1)[:, :n]
    return rows, cols


def true_marginals(T, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column marginals ``(P, n)`` of transport rows ``T`` (csr, ``(P, n^2)``)."""
    coo = T.tocoo()
    rows, cols = np.zeros((T.shape[0], n)), np.zeros((T.shape[0], n))
    np.add.at(rows, (coo.row, coo.col // n), coo.data)
    np.add.at(cols, (coo.row, coo.col % n), coo.data)
    return rows, cols


def _normalised(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = a.sum(axis=1)
    return a / np.where(s > 0, s, 1.0)[:, None], s > 0


def wasserstein_1d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum |cumsum(a) - cumsum(b)|`` per row: the earth mover's distance of two distributions on the texels."""
    return np.abs(np.cumsum(a - b, axis=1)).sum(axis=1)


def marginal_errors(mr, mc, tr, tc) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel ``(W1, misplaced weight, found)`` of extracted marginals ``mr, mc`` against true ``tr, tc``
    (all ``(P, n)``, unnormalised; module docstring): W1 NaN and misplaced 1 where the matte holds no light."""
    (mr, ok), (mc, _) = _normalised(mr), _normalised(mc)
    tr, tc = _normalised(tr)[0], _normalised(tc)[0]
    w1 = np.where(ok, wasserstein_1d(mr, tr) + wasserstein_1d(mc, tc), np.nan)
    tv = np.where(ok, 0.25 * (np.abs(mr - tr).sum(1) + np.abs(mc - tc).sum(1)), 1.0)
    return w1, tv, ok


def transport_errors(matte, acq, channel: int = 0, chunk: int = 2048) -> dict:
    """``transport_w1_px``, ``transport_far`` and ``misplaced_weight`` of a matte (module docstring).

    Also ``transport_w1_map``: the distance per image pixel (NaN where not scored or empty), for pictures.
    """
    n = matte.n
    T = acq.transport(channel).tocsr()
    h, w, _ = matte.shape
    truth_mask = acq.truth["mask"][:].ravel()
    px = np.asarray(matte.pixels)
    scored = np.flatnonzero(truth_mask[px] & (np.asarray(T[px].sum(axis=1)).ravel() > 0))
    w1, tv, found = np.zeros(len(scored)), np.ones(len(scored)), np.zeros(len(scored), bool)
    for s0 in range(0, len(scored), chunk):
        sel = scored[s0:s0 + chunk]
        part = slice(s0, s0 + len(sel))
        w1[part], tv[part], found[part] = marginal_errors(*matte_marginals(matte, channel, sel),
                                                          *true_marginals(T[px[sel]], n))
    emap = np.full(h * w, np.nan)
    emap[px[scored]] = w1
    if not len(scored):
        nan = float("nan")
        return {"transport_w1_px": nan, "transport_far": nan, "misplaced_weight": nan,
                "transport_w1_map": emap.reshape(h, w)}
    far = np.where(found, w1 > FAR_PX, True)
    return {"transport_w1_px": float(np.nanmean(w1)) if found.any() else float("nan"),
            "transport_far": float(far.mean()), "misplaced_weight": float(tv.mean()),
            "transport_w1_map": emap.reshape(h, w)}
