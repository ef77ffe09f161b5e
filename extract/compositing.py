"""Compositing a matte in front of a backdrop: Eq. (1) with Eq. (4), its cells and its boxes, in pixel buckets."""

from __future__ import annotations

import numpy as np

from envmatte.errors import MatteError

from . import boxes, cells


def as_backdrop(matte, background) -> np.ndarray:
    """``background`` as an ``(n, n, c)`` float32 array for ``matte`` (resampled, channels matched, checked)."""
    B = np.asarray(background, dtype=np.float32)
    c = matte.shape[2]
    if B.ndim == 2:
        B = np.repeat(B[..., None], c, axis=-1)
    if B.shape[:2] != (matte.n, matte.n):
        B = resize(B, matte.n, matte.n)
    if B.shape[2] != c:
        if B.shape[2] == 3 and c == 1:
            B = B.mean(axis=-1, keepdims=True)
        else:
            msg = f"background has {B.shape[2]} channels, the matte {c}"
            raise MatteError(msg)
    if not np.all(np.isfinite(B)):
        msg = "background holds NaN or Inf"
        raise MatteError(msg)
    return B


def composite(matte, background, outside=None, budget: int = 1 << 24) -> np.ndarray:
    """``matte.composite`` (:meth:`extract.matte.EnvironmentMatte.composite`): Eq. (1) with Eq. (4), cells and boxes."""
    B = as_backdrop(matte, background)
    h, w, c = matte.shape
    out = (resize(B, h, w) if outside is None else np.asarray(outside, np.float32)).reshape(h * w, c).copy()
    F, rho = matte.F.reshape(-1, c), matte.rho.reshape(-1, c)
    R = matte.box_index.shape[-2]
    tables = [boxes.summed_area(B[..., ch]) for ch in range(c)] if R else None
    # the line arrays are padded to the pixel with most lines (64 slots, 5 used on a typical goblet pixel):
    # pixels go in buckets of their own count (powers of two), each gathering only its slots
    used = np.maximum(_slots_used(matte.row_index), _slots_used(matte.col_index))
    bucket = np.where(used > 0, 2 ** np.ceil(np.log2(np.maximum(used, 1))), 0).astype(int)
    for L in np.unique(bucket):
        sel = np.flatnonzero(bucket == L)
        L = min(int(L), matte.row_index.shape[-1])
        # few lines per pixel: gather the L x L texels; many (an oracle): dense W_row^T B W_col
        dense = L * L > 4 * matte.n
        q = max(1, matte.cell_ratio.shape[-1])
        chunk = max(1, budget // max(1, q * matte.n if dense else L * L, 4 * R))
        for p0 in range(0, len(sel), chunk):
            sl = sel[p0:p0 + chunk]
            px = matte.pixels[sl]
            for ch in range(c):
                ri, rw = matte.row_index[sl, ch, :L], matte.row_weight[sl, ch, :L]
                ci, cw = matte.col_index[sl, ch, :L], matte.col_weight[sl, ch, :L]
                if dense and q > 1:  # by segments: sum_ab s_ab W_row(R_a)^T B W_col(C_b)
                    rl, cl = matte.row_cell[sl, ch, :L], matte.col_cell[sl, ch, :L]
                    S = cells.ratios_or_one(rl, cl, matte.cell_ratio[sl, ch])
                    wr = np.stack([_dense_lines(ri, np.where(np.maximum(rl, 0) == a, rw, 0), matte.n)
                                   for a in range(q)], axis=1)
                    wc = np.stack([_dense_lines(ci, np.where(np.maximum(cl, 0) == b, cw, 0), matte.n)
                                   for b in range(q)], axis=1)
                    wb = np.einsum("pan,pbn,pab->p", wr @ B[..., ch], wc, S)
                elif dense:
                    wr, wc = _dense_lines(ri, rw, matte.n), _dense_lines(ci, cw, matte.n)
                    wb = np.einsum("pc,pc->p", wr @ B[..., ch], wc)
                else:
                    vals = B[np.maximum(ri, 0)[:, :, None], np.maximum(ci, 0)[:, None, :], ch]
                    wb = np.einsum("pij,pij->p", matte.pair_weights(sl, ch, L), vals)
                if R:  # only then: a matte without boxes composites exactly as before
                    wb = wb + boxes.weighted_means(tables[ch], matte.box_index[sl, ch], matte.box_weight[sl, ch])
                out[px, ch] = F[px, ch] + rho[px, ch] * wb
    return out.reshape(h, w, c)


def _slots_used(index: np.ndarray) -> np.ndarray:
    """``(P, c, L)`` line indices (-1: padding) -> ``(P,)``: one past each pixel's last used slot, any channel."""
    if not index.size:  # no pixels, or no line slots (a matte of boxes)
        return np.zeros(len(index), int)
    valid = index >= 0
    last = index.shape[-1] - np.argmax(valid[..., ::-1], axis=-1)
    return np.where(valid.any(axis=-1), last, 0).max(axis=-1)


def _dense_lines(index: np.ndarray, weight: np.ndarray, n: int) -> np.ndarray:
    """``(P, L)`` sparse line weights to dense ``(P, n)``."""
    out = np.zeros((len(index), n), np.float32)
    p, j = np.nonzero(index >= 0)
    out[p, index[p, j]] = weight[p, j]
    return out


def resize(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Nearest-neighbour resampling of ``(H, W, c)`` to ``(h, w, c)``."""
    H, W = img.shape[:2]
    ys = np.minimum((np.arange(h) + 0.5) * H / h, H - 1).astype(int)
    xs = np.minimum((np.arange(w) + 0.5) * W / w, W - 1).astype(int)
    return img[ys][:, xs]
