"""A matte's non-separable part: each pixel's transport as weighted, uniformly filled backdrop boxes.

Methods whose transport is not a row times a column store it here: Zongker
et al.'s one rectangle per pixel, Duan et al.'s square blocks, a Gray-code
correspondence (one 1 x 1 box), single texels. Box ``j`` of a pixel covers
rows ``r0 <= r < r1`` and columns ``c0 <= c < c1`` of the backdrop and holds
weight ``w_j`` spread evenly over its texels, so Eq. (1) reads

    C = F + rho sum_j w_j mean(B[r0_j:r1_j, c0_j:c1_j]),

which a summed-area table gives in four look-ups per box whatever its size
(Zongker et al.'s compositing). Arrays: ``box_index`` ``(P, c, R, 4)`` int32
``(r0, r1, c0, c1)``, ``r0 = -1`` for unused slots; ``box_weight`` ``(P, c, R)``
float32, a pixel's weights summing to 1 (or 0).
"""

from __future__ import annotations

import numpy as np


def empty(P: int, c: int, R: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(box_index, box_weight)`` of ``P`` pixels with ``R`` unused slots each."""
    return np.full((P, c, R, 4), -1, np.int32), np.zeros((P, c, R), np.float32)


def summed_area(B: np.ndarray) -> np.ndarray:
    """``S[r, c] = sum(B[:r, :c])`` of an ``(n, n)`` image, shape ``(n + 1, n + 1)``, float64."""
    S = np.zeros((B.shape[0] + 1, B.shape[1] + 1))
    S[1:, 1:] = np.cumsum(np.cumsum(np.asarray(B, dtype=float), axis=0), axis=1)
    return S


def box_sums(S: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Sum of the image under each box (``index`` ``(..., 4)``; unused slots give 0)."""
    r0, r1, c0, c1 = (np.maximum(index[..., i], 0) for i in range(4))
    total = S[r1, c1] - S[r0, c1] - S[r1, c0] + S[r0, c0]
    return np.where(index[..., 0] >= 0, total, 0.0)


def areas(index: np.ndarray) -> np.ndarray:
    """Texels in each box (0 for unused slots)."""
    used = index[..., 0] >= 0
    return np.where(used, (index[..., 1] - index[..., 0]) * (index[..., 3] - index[..., 2]), 0)


def weighted_means(S: np.ndarray, index: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``sum_j w_j mean(B over box j)`` per pixel: the boxes' part of ``W B`` (Eq. (1)). ``(P, R)`` -> ``(P,)``.

    ``S`` is the backdrop's :func:`summed_area` table.
    """
    a = areas(index)
    means = box_sums(S, index) / np.maximum(a, 1)
    return np.einsum("pr,pr->p", weight.astype(float), means)


def centroids(index: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Weighted centre ``(row, col)`` of each pixel's boxes, in texel coordinates (texel ``i`` spans ``[i, i+1)``)."""
    w = weight.astype(float)
    total = np.maximum(w.sum(axis=1), 1e-300)
    r = (index[..., 0] + index[..., 1]) / 2.0 - 0.5
    c = (index[..., 2] + index[..., 3]) / 2.0 - 0.5
    return np.stack([(w * r).sum(1), (w * c).sum(1)], axis=1) / total[:, None]


def covers(index: np.ndarray, weight: np.ndarray, pixel: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Whether texel ``(row[i], col[i])`` lies in a box of weight > 0 of pixel ``pixel[i]``."""
    ix, w = index[pixel], weight[pixel]  # (T, R, 4), (T, R)
    inside = (ix[..., 0] <= row[:, None]) & (row[:, None] < ix[..., 1]) & \
             (ix[..., 2] <= col[:, None]) & (col[:, None] < ix[..., 3])
    return np.any(inside & (w > 0), axis=1)


def texels(index: np.ndarray, weight: np.ndarray, n: int):
    """Every box as texels: ``(pixel, flat texel y * n + x, weight / area)`` (for sparse transports)."""
    out_p, out_t, out_w = [], [], []
    a = areas(index)
    for p, j in zip(*np.nonzero((index[..., 0] >= 0) & (weight > 0)), strict=True):
        r0, r1, c0, c1 = index[p, j]
        rr, cc = np.mgrid[r0:r1, c0:c1]
        out_p.append(np.full(rr.size, p))
        out_t.append((rr * n + cc).ravel())
        out_w.append(np.full(rr.size, weight[p, j] / a[p, j]))
    if not out_p:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(out_p), np.concatenate(out_t), np.concatenate(out_w)
