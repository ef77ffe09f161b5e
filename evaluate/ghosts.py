"""Ghost sources: the share of a matte's weight that lands where the true transport has no light.

Row and column backdrops see only a transport's two marginals, so a separable matte (Eq. (4): rows times
columns) of a pixel that sees two separate regions puts weight on the two cross terms too: ghosts. This
measures them directly, per pixel, against the traced transport the frames were made from:

``ghost_weight = sum(matte weight on cells the truth leaves dark) / sum(matte weight)``

on cells of ``BLOCK x BLOCK`` texels, a cell counting as lit when it or one of its eight neighbours holds true
weight. Cells and their neighbours, because a traced transport is a sample (64 paths scattered over a
smooth footprint leave most of its texels empty, yet a matte that spreads weight over the footprint has no
ghost); a cross term of two regions more than a cell apart is dark. 0: the matte's light is where the truth's
is (or next to it); 0.5: a two-region pixel's product with equal regions (half on the cross terms).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .separability import BLOCK


def _cell_overlap(start: np.ndarray, stop: np.ndarray, cells: int, block: int) -> np.ndarray:
    """``(..., cells)``: the fraction of the half-open texel range ``[start, stop)`` in each cell."""
    lo = np.arange(cells) * block
    inside = np.clip(np.minimum(stop[..., None], lo + block) - np.maximum(start[..., None], lo), 0, None)
    return inside / np.maximum(stop - start, 1)[..., None]


def matte_cells(matte, channel: int, sel: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """``(len(sel), cells, cells)``: matte pixels ``sel``'s weights (indices into ``matte.pixels``) summed on
    cells: the separable part as the product of its lines' cell sums, each box spread evenly over its
    texels."""
    n, B = matte.n, len(sel)
    cells = -(-n // block)
    out = np.zeros((B, cells, cells))
    rw, cw = matte.row_weight[sel, channel].astype(float), matte.col_weight[sel, channel].astype(float)
    if rw.shape[1]:
        ri, ci = matte.row_index[sel, channel], matte.col_index[sel, channel]
        rows, cols = np.zeros((B, cells)), np.zeros((B, cells))
        b = np.repeat(np.arange(B), rw.shape[1])
        np.add.at(rows, (b, (np.maximum(ri, 0) // block).ravel()), np.where(ri >= 0, rw, 0).ravel())
        b = np.repeat(np.arange(B), cw.shape[1])
        np.add.at(cols, (b, (np.maximum(ci, 0) // block).ravel()), np.where(ci >= 0, cw, 0).ravel())
        out += rows[:, :, None] * cols[:, None, :]
    bi, bw = matte.box_index[sel, channel], matte.box_weight[sel, channel].astype(float)
    p, j = np.nonzero((bi[..., 0] >= 0) & (bw > 0))
    if len(p):
        box, wt = bi[p, j], bw[p, j]
        share = (_cell_overlap(box[:, 0], box[:, 1], cells, block)[:, :, None]
                 * _cell_overlap(box[:, 2], box[:, 3], cells, block)[:, None, :])
        np.add.at(out, p, wt[:, None, None] * share)
    return out


def truth_cells(T, rows: np.ndarray, n: int, block: int = BLOCK) -> np.ndarray:
    """``(len(rows), cells, cells)`` bool: cells the CSR transport's ``rows`` light, grown by one cell."""
    cells = -(-n // block)
    coo = T[rows].tocoo()
    lit = np.zeros((len(rows), cells, cells), bool)
    lit[coo.row, coo.col // n // block, coo.col % n // block] = coo.data > 0
    return ndimage.binary_dilation(lit, np.ones((1, 3, 3), bool))


def ghost_weights(matte, T, channel: int = 0, which: np.ndarray | None = None, block: int = BLOCK,
                  chunk: int = 256) -> np.ndarray:
    """Each matte pixel's ghost weight (module docstring) against the true transport ``T`` of ``channel``
    (``acq.transport(channel)``), ``(P,)``, or ``(len(which),)`` for the pixels ``which`` (indices into
    ``matte.pixels``); NaN where the truth or the matte has no light for it."""
    n = matte.n
    T = T.tocsr()
    px = np.asarray(matte.pixels)
    which = np.arange(len(px)) if which is None else np.asarray(which, int)
    out = np.full(len(which), np.nan)
    for s in range(0, len(which), chunk):
        sel = which[s:s + chunk]
        w = matte_cells(matte, channel, sel, block)
        lit = truth_cells(T, px[sel], n, block)
        total = w.sum(axis=(1, 2))
        ok = (total > 0) & lit.any(axis=(1, 2))
        dark = np.where(lit, 0.0, w).sum(axis=(1, 2))
        out[s:s + len(sel)] = np.where(ok, dark / np.where(total > 0, total, 1.0), np.nan)
    return out


def ghost_map(matte, T, channel: int = 0) -> np.ndarray:
    """``(h, w)``: :func:`ghost_weights` as an image, NaN off the matte."""
    h, w, _ = matte.shape
    img = np.full(h * w, np.nan)
    img[np.asarray(matte.pixels)] = ghost_weights(matte, T, channel)
    return img.reshape(h, w)
