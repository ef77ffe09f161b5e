"""Which pixels' separable mattes are ambiguous, from the row and column weights alone (no extra frames).

Row and column backdrops see only a transport's two marginals, and Eq. (4) rebuilds it as their outer
product. A pixel whose row weights and column weights both fall into two or more separate groups (light from two
regions: a refraction and a reflection, the paper's Fig. 6 red box) gets the cross terms as ghost sources,
or a smeared box for one tilted footprint; a pixel with one group on each axis is rebuilt as it is. The flag
says which is which; ``evaluate.separability`` measures its precision and recall against the true transport.
"""

from __future__ import annotations

import numpy as np

#: Weights below this fraction of a pixel's largest (on that axis) do not make a group.
REL = 0.1
#: Lines more than this many apart (a gap of ``GAP`` empty lines or more) are separate groups.
GAP = 3


def groups(index: np.ndarray, weight: np.ndarray, rel: float = REL, gap: int = GAP) -> np.ndarray:
    """How many separate groups each pixel's lines form: ``index``, ``weight`` ``(P, L)`` -> ``(P,)``.

    A line counts if its weight is at least ``rel`` of the pixel's largest; two counted lines more than
    ``gap`` apart start a new group.
    """
    w = np.where(index >= 0, weight, 0.0)
    top = w.max(axis=1, keepdims=True)
    keep = (w > 0) & (w >= rel * top)
    big = np.iinfo(np.int64).max  # after every line: (int32 indices would wrap it to -1)
    lines = np.where(keep, index.astype(np.int64), big)
    lines.sort(axis=1)
    valid = lines != big
    jumps = (np.diff(lines, axis=1) > gap) & valid[:, 1:]
    return np.where(valid.any(axis=1), 1 + jumps.sum(axis=1), 0)


def ambiguous(matte, rel: float = REL, gap: int = GAP) -> np.ndarray:
    """``(P, c)`` bool: the pixel's row weights and its column weights each form two or more separate groups.

    Both, not either: two regions on the same rows (or columns) are an exact product (``r (c1 + c2)``); only
    when the rows and the columns both split does Eq. (4) add the cross terms ``(r1, c2)``, ``(r2, c1)``.
    """
    P, c = len(matte.pixels), matte.F.shape[2]
    out = np.zeros((P, c), bool)
    if matte.row_index is None or not matte.row_index.shape[-1]:
        return out  # a box matte (Duan, Chuang, ...) is not a product of marginals
    for ch in range(c):
        rows = groups(matte.row_index[:, ch], matte.row_weight[:, ch], rel, gap)
        cols = groups(matte.col_index[:, ch], matte.col_weight[:, ch], rel, gap)
        out[:, ch] = (rows >= 2) & (cols >= 2)
    return out
