"""The separable oracle: the true transport's own row and column marginals through Eq. (4).

It shows the error of the row-times-column model itself (Section 6's
limitation), apart from any error of frequency recovery: a method cannot beat
it except by luck of noise.
"""

from __future__ import annotations

import numpy as np

from envmatte.acquisition.compose import block_sums, marginal_operators
from envmatte.acquisition.store import Acquisition, open_acquisition
from envmatte.extract import boxes, cells, weights
from envmatte.extract.matte import EnvironmentMatte


def _truth(acquisition, mask):
    """The acquisition, its ground truth, the mask (default: the true one) and its pixels."""
    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    truth = acq.truth
    if truth is None:
        msg = f"{acq.path} has no ground truth: the oracle needs a simulated acquisition"
        raise ValueError(msg)
    fg = truth["mask"][:] if mask is None else np.asarray(mask, bool)
    return acq, truth, fg, np.flatnonzero(fg)


def oracle_matte(acquisition, threshold: float = 0.0, mask=None, max_lines: int = 1 << 30) -> EnvironmentMatte:
    """Matte from the ground truth: ``W_row``, ``W_col`` = normalised marginals of ``T``.

    Parameters
    ----------
    threshold : float
        ``T`` applied to the marginals (0 keeps them whole; 0.5 is the paper's).
    mask : ndarray of bool, optional
        Default: the true object mask.
    """
    acq, truth, fg, px = _truth(acquisition, mask)
    c, n = acq.shape[2], int(acq.manifest["n"])
    L = min(max_lines, n)
    out = {k: np.zeros((len(px), c, L), dt) for k, dt in
           (("row_index", np.int32), ("row_weight", np.float32), ("col_index", np.int32), ("col_weight", np.float32))}
    R = marginal_operators(n)
    for ch in range(c):
        m = (acq.transport(ch)[px] @ R).toarray()
        for axis, cols in (("row", slice(1, n + 1)), ("col", slice(n + 1, None))):
            idx, val = weights.top(weights.normalise_threshold(m[:, cols], threshold), L)
            out[f"{axis}_index"][:, ch], out[f"{axis}_weight"][:, ch] = idx, val
    return EnvironmentMatte(mask=fg, F=truth["F"][:], rho=truth["rho"][:], pixels=px.astype(np.int64), **out,
                            residual=np.zeros((len(px), c, 2), np.float32),
                            capped=np.zeros((len(px), c, 2), bool), n=n,
                            channels=list(acq.manifest["channels"]),
                            meta={"method": "separable-oracle", "threshold": threshold})


def block_oracle_matte(acquisition, blocks: int, mask=None) -> EnvironmentMatte:
    """Matte from the ground truth averaged over a ``blocks x blocks`` grid: the ceiling of block methods.

    Each pixel's true transport is summed over every backdrop block and spread
    evenly within it (:mod:`extract.boxes`): what a method that recovers block
    weights perfectly (Duan et al.'s fine level) would composite. Its error
    above the noise floor is the block assumption's own cost.
    """
    acq, truth, fg, px = _truth(acquisition, mask)
    c, n = acq.shape[2], int(acq.manifest["n"])
    S = block_sums(n, blocks)
    per = [(acq.transport(ch)[px] @ S).tocsr() for ch in range(c)]
    R = max(1, max(int(np.diff(m.indptr).max()) if m.nnz else 0 for m in per))
    index, weight = boxes.empty(len(px), c, R)
    s = n // blocks
    for ch, m in enumerate(per):
        wts = weights.normalise_threshold(m.toarray(), 0.0)
        idx, val = weights.top(wts, R)
        r0, c0 = (idx // blocks) * s, (idx % blocks) * s
        index[:, ch] = np.where((idx >= 0)[..., None], np.stack([r0, r0 + s, c0, c0 + s], axis=-1), -1)
        weight[:, ch] = val
    return EnvironmentMatte(mask=fg, F=truth["F"][:], rho=truth["rho"][:], pixels=px.astype(np.int64), n=n,
                            channels=list(acq.manifest["channels"]), box_index=index, box_weight=weight,
                            meta={"method": "block-oracle", "blocks": blocks})


def cell_oracle_matte(acquisition, q: int, mask=None) -> EnvironmentMatte:
    """The separable oracle cut into ``q x q`` cells holding the true transport's own mass: the ceiling of
    ``qian-diagonal``'s cells (:mod:`extract.cells`).

    Segments are those :func:`extract.cells.segments` makes of the true marginals; each cell's ratio is the
    true mass in it over the product's, so its composite is what perfect cell weights give.
    """
    matte = oracle_matte(acquisition, 0.0, mask)
    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    P, c, L = matte.row_index.shape
    n = matte.n
    row_cell, col_cell = np.full((P, c, L), -1, np.int8), np.full((P, c, L), -1, np.int8)
    ratio = np.zeros((P, c, q, q), np.float32)
    for ch in range(c):
        tables = []
        for idx, wgt, seg in ((matte.row_index, matte.row_weight, row_cell),
                              (matte.col_index, matte.col_weight, col_cell)):
            table = np.full((P, n), -1, np.int8)
            for p in range(P):  # segments in line order (the oracle's slots are by weight)
                ok = idx[p, ch] >= 0
                order = np.flatnonzero(ok)[np.argsort(idx[p, ch][ok])]
                seg[p, ch, order] = cells.segments(wgt[p, ch, order].astype(float), q)
                table[p, idx[p, ch, order]] = seg[p, ch, order]
            tables.append(table)
        T = acq.transport(ch)[matte.pixels].tocoo()
        a, b = tables[0][T.row, T.col // n], tables[1][T.row, T.col % n]
        on = (a >= 0) & (b >= 0)
        mass = np.zeros((P, q, q))
        np.add.at(mass, (T.row[on], a[on], b[on]), T.data[on])
        total = np.maximum(mass.sum(axis=(1, 2), keepdims=True), 1e-300)
        rmass = np.stack([np.where(row_cell[:, ch] == k, matte.row_weight[:, ch], 0).sum(1) for k in range(q)], 1)
        cmass = np.stack([np.where(col_cell[:, ch] == k, matte.col_weight[:, ch], 0).sum(1) for k in range(q)], 1)
        product = rmass[:, :, None] * cmass[:, None, :]
        ratio[:, ch] = np.divide(mass / total, product, out=np.zeros_like(mass), where=product > 0)
    matte.row_cell, matte.col_cell, matte.cell_ratio = row_cell, col_cell, ratio
    matte.meta = {"method": "cell-oracle", "cells": q}
    return matte
