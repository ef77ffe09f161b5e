"""Row and column weights, the threshold of Section 4.3.2, and Eq. (4).

``W_row(r) = alpha(r) / sum alpha``; rows with ``W_row(r) <= T max W_row``
are dropped (``T = 1/2`` in the paper) and the rest renormalised, so that
``W = W_row W_col`` (Eq. (4)) keeps ``||W||_1 = 1``.
"""

from __future__ import annotations

import numpy as np

#: Section 4.3.2: ``T = max(W_row) / 2``.
PAPER_THRESHOLD = 0.5


def normalise_threshold(w: np.ndarray, T: float = PAPER_THRESHOLD) -> np.ndarray:
    """Normalise each row of ``(B, n)`` weights, drop those ``<= T`` times the max, renormalise.

    All-zero rows (no contribution found, or ``rho`` = 0) stay zero: never NaN.
    """
    if not 0 <= T < 1:
        msg = f"threshold T must be in [0, 1), got {T}"
        raise ValueError(msg)
    w = np.nan_to_num(np.maximum(np.asarray(w, dtype=float), 0.0))
    peak = w.max(axis=1, keepdims=True)
    w = np.where(w > T * peak, w, 0.0) if T > 0 else w
    total = w.sum(axis=1, keepdims=True)
    return np.divide(w, total, out=np.zeros_like(w), where=total > 0)


def top(w: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``L`` largest weights of each row as ``(index, weight)``, index -1 for padding.

    Rows with more than ``L`` non-zero weights are renormalised over the kept ones.
    """
    L = min(L, w.shape[1])
    idx = np.argpartition(-w, L - 1, axis=1)[:, :L]
    val = np.take_along_axis(w, idx, axis=1)
    order = np.argsort(-val, axis=1)
    idx, val = np.take_along_axis(idx, order, 1), np.take_along_axis(val, order, 1)
    total = val.sum(axis=1, keepdims=True)
    val = np.divide(val, total, out=np.zeros_like(val), where=total > 0)
    idx = np.where(val > 0, idx, -1)
    return idx.astype(np.int32), val.astype(np.float32)
