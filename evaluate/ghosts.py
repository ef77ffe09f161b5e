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

from envmatte.extract.cells import ratios_or_one

#: Cells (texels per side) on which a matte's weight is compared with the transport's.
BLOCK = 8


def _overlap_at(start, stop, cell, block: int):
    """The fraction of the half-open texel range ``[start, stop)`` in ``cell`` (broadcast)."""
    inside = np.clip(np.minimum(stop, (cell + 1) * block) - np.maximum(start, cell * block), 0, None)
    return inside / np.maximum(stop - start, 1)


#: Box-cell pairs per batch: a pixel's boxes cover few cells each (most 1 to 4), but a wide box covers
#: up to (n / BLOCK)^2, so the pairs come in batches (about 100 MB each).
PAIRS = 2**21


def _box_cells(p, box, wt, cells, block):
    """Each box's weight on the cells it overlaps, in batches of at most :data:`PAIRS` pairs (or one box):
    ``(box of each pair, its cell's key (pixel ``p`` of the box, cell row, cell column) as in
    :func:`lit_cells`, the box's weight on the cell)``.

    Enumerating the cells a box covers, not the pixel's lit cells for every box: a pixel of a Gaussian
    mixture has hundreds of small boxes, and boxes times lit cells took 16 GB on a 256 x 256 ``chuang``
    matte of the pie pan (``sweeps/methods.toml``).
    """
    r0, c0 = box[:, 0] // block, box[:, 2] // block
    nr = np.where(box[:, 1] > box[:, 0], (box[:, 1] - 1) // block - r0 + 1, 0)
    nc = np.where(box[:, 3] > box[:, 2], (box[:, 3] - 1) // block - c0 + 1, 0)
    count = nr * nc
    ends = np.cumsum(count)
    start = 0
    while start < len(box):
        stop = max(int(np.searchsorted(ends, (ends[start] - count[start]) + PAIRS, side="right")), start + 1)
        t = np.arange(start, stop)
        q = np.repeat(t, count[t])
        k = np.arange(len(q)) - np.repeat(ends[t] - count[t] - (ends[start] - count[start]), count[t])
        rr, cc = r0[q] + k // nc[q], c0[q] + k % nc[q]
        on = wt[q] * _overlap_at(box[q, 0], box[q, 1], rr, block) * _overlap_at(box[q, 2], box[q, 3], cc, block)
        yield q, (p[q].astype(np.int64) * cells + rr) * cells + cc, on
        start = stop


#: a cell and its eight neighbours: a lit cell lights them too (the module docstring)
_GROW = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])


def _keys(b: np.ndarray, r: np.ndarray, c: np.ndarray, cells: int):
    """Unique ``(pixel, cell row, cell column)`` triples, sorted by pixel."""
    key = np.unique((b.astype(np.int64) * cells + r) * cells + c)
    b, rc = np.divmod(key, cells * cells)
    return (b, *np.divmod(rc, cells))


def lit_cells(T, rows: np.ndarray, n: int, block: int = BLOCK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells the CSR transport's ``rows`` light, grown by one cell: unique ``(pixel, cell row, cell column)``
    (pixel indexing ``rows``), sorted by pixel. Sparse: a pixel's truth lights few of the ``(n / block)^2``."""
    cells = -(-n // block)
    coo = T[rows].tocoo()
    on = coo.data > 0
    b, r, c = _keys(coo.row[on], coo.col[on] // n // block, coo.col[on] % n // block, cells)
    r, c = (r[:, None] + _GROW[:, 0]).ravel(), (c[:, None] + _GROW[:, 1]).ravel()
    b = np.repeat(b, len(_GROW))
    inside = (r >= 0) & (r < cells) & (c >= 0) & (c < cells)
    return _keys(b[inside], r[inside], c[inside], cells)


def lit_keys(T, px: np.ndarray, n: int, block: int = BLOCK, chunk: int = 4096) -> np.ndarray:
    """:func:`lit_cells` of every pixel ``px`` as one sorted array of keys ``(pixel, cell row, cell column)``
    (pixel indexing ``px``): what depends on the truth alone, kept by a caller that scores several mattes of
    one truth (:func:`evaluate.metrics.truth_lit_cells`)."""
    cells = -(-n // block)
    T = T.tocsr()
    px = np.asarray(px)
    parts = []
    for s in range(0, len(px), chunk):
        b, r, c = lit_cells(T, px[s:s + chunk], n, block)
        parts.append(((b + s) * cells + r) * cells + c)
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def _lit_of(keys: np.ndarray, sel: np.ndarray, P: int, cells: int):
    """:func:`lit_cells`' ``(pixel, cell row, cell column)`` for the pixels ``sel`` (pixel indexing ``sel``)
    out of :func:`lit_keys`' ``keys`` for all ``P`` pixels."""
    per = cells * cells
    if len(sel) and np.array_equal(sel, np.arange(sel[0], sel[0] + len(sel))):  # a range: a slice of keys
        part = keys[np.searchsorted(keys, sel[0] * per):np.searchsorted(keys, (sel[-1] + 1) * per)]
        b, rc = np.divmod(part, per)
        b -= sel[0]
    else:
        pos = np.full(P, -1)
        pos[sel] = np.arange(len(sel))
        b, rc = np.divmod(keys, per)
        b = pos[b]
        keep = np.flatnonzero(b >= 0)
        keep = keep[np.argsort(b[keep], kind="stable")]  # (sorted by pixel of sel; cells in order within)
        b, rc = b[keep], rc[keep]
    return (b, *np.divmod(rc, cells))


def _line_cells(index: np.ndarray, weight: np.ndarray, cells: int, block: int) -> np.ndarray:
    """``(B, cells)``: each pixel's line weights summed per cell (index -1: padding)."""
    out = np.zeros((len(index), cells))
    b = np.repeat(np.arange(len(index)), index.shape[1])
    np.add.at(out, (b, (np.maximum(index, 0) // block).ravel()), np.where(index >= 0, weight, 0).ravel())
    return out


def _separable_cells(matte, sel, channel, cells, block):
    """``(rows (B, q, cells), cols (B, q, cells), s (B, q, q))``: the separable part's line weights per backdrop
    cell, by segment (:mod:`extract.cells`; one segment of ratio 1 for a pixel without cells)."""
    ri, rw = matte.row_index[sel, channel], matte.row_weight[sel, channel].astype(float)
    ci, cw = matte.col_index[sel, channel], matte.col_weight[sel, channel].astype(float)
    q = matte.cell_ratio.shape[-1]
    if not q:
        return _line_cells(ri, rw, cells, block)[:, None], _line_cells(ci, cw, cells, block)[:, None], \
            np.ones((len(sel), 1, 1))
    rl, cl = matte.row_cell[sel, channel], matte.col_cell[sel, channel]
    S = ratios_or_one(rl, cl, matte.cell_ratio[sel, channel].astype(float))
    rl, cl = np.maximum(rl, 0), np.maximum(cl, 0)  # unused slots (and pixels without cells): segment 0
    rows = np.stack([_line_cells(ri, np.where(rl == a, rw, 0.0), cells, block) for a in range(q)], axis=1)
    cols = np.stack([_line_cells(ci, np.where(cl == a, cw, 0.0), cells, block) for a in range(q)], axis=1)
    return rows, cols, S


def ghost_weights(matte, T, channel: int = 0, which: np.ndarray | None = None, block: int = BLOCK,
                  chunk: int = 4096, lit: np.ndarray | None = None) -> np.ndarray:
    """Each matte pixel's ghost weight (module docstring) against the true transport ``T`` of ``channel``
    (``acq.transport(channel)``), ``(P,)``, or ``(len(which),)`` for the pixels ``which`` (indices into
    ``matte.pixels``); NaN where the truth or the matte has no light for it. ``lit``: :func:`lit_keys` of
    ``T`` and ``matte.pixels``, where the caller keeps them (default: found here).

    The matte's weight on cells is the separable part's product of its lines' cell sums, each box spread
    evenly over its texels; its weight on the lit cells is gathered at those cells only (they are sparse,
    the product is not: measured 36x faster than summing the dense cell grids, the same values).
    """
    n = matte.n
    cells = -(-n // block)
    T = T.tocsr()
    px = np.asarray(matte.pixels)
    which = np.arange(len(px)) if which is None else np.asarray(which, int)
    out = np.full(len(which), np.nan)
    for s in range(0, len(which), chunk):
        sel = which[s:s + chunk]
        B = len(sel)
        rows, cols, S = _separable_cells(matte, sel, channel, cells, block)
        total = np.einsum("ba,bac,bc->b", rows.sum(axis=2), S, cols.sum(axis=2))
        b, r, c = lit_cells(T, px[sel], n, block) if lit is None else _lit_of(lit, sel, len(px), cells)
        on_lit = np.bincount(b, np.einsum("ta,tac,tc->t", rows[b, :, r], S[b], cols[b, :, c]), minlength=B)
        bi, bw = matte.box_index[sel, channel], matte.box_weight[sel, channel].astype(float)
        p, j = np.nonzero((bi[..., 0] >= 0) & (bw > 0))
        if len(p):
            lit_keys = (b * cells + r) * cells + c  # sorted (lit_cells' order)
            for q, key, on in _box_cells(p, bi[p, j], bw[p, j], cells, block):
                total += np.bincount(p[q], on, minlength=B)
                if len(lit_keys):
                    at = np.minimum(np.searchsorted(lit_keys, key), len(lit_keys) - 1)
                    on_lit += np.bincount(p[q], np.where(lit_keys[at] == key, on, 0.0), minlength=B)
        seen = np.bincount(b, minlength=B) > 0
        ok = (total > 0) & seen
        out[s:s + B] = np.where(ok, (total - on_lit) / np.where(total > 0, total, 1.0), np.nan)
    return out


def ghost_map(matte, T, channel: int = 0, lit: np.ndarray | None = None) -> np.ndarray:
    """``(h, w)``: :func:`ghost_weights` as an image, NaN off the matte."""
    return pixel_image(matte, ghost_weights(matte, T, channel, lit=lit))


def pixel_image(matte, values: np.ndarray) -> np.ndarray:
    """``(h, w)``: one value per pixel of the matte (its ``pixels`` order) as an image, NaN off the matte."""
    h, w, _ = matte.shape
    img = np.full(h * w, np.nan)
    img[np.asarray(matte.pixels)] = values
    return img.reshape(h, w)
