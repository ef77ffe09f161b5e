"""The environment matte: mask, ``F``, ``rho`` and each foreground pixel's light transport ``W`` (Eqs. (1), (4)).

``W`` has two parts, each pixel's weights summing to 1 over both (a method
fills one of them per pixel):

- separable lines, the frequency methods': the ``L`` strongest contributing
  rows ``W_row`` and columns ``W_col`` (indices, weights), ``W = W_row W_col``
  (Eq. (4)), so ``C = F + rho sum_{r,c} W_row(r) W_col(c) B(r, c)`` (Eq. (1));
- boxes (:mod:`extract.boxes`), the other methods': weighted axis-aligned
  backdrop boxes, each filled evenly (a rectangle, a block, one texel).

A separable part may be cut into cells (:mod:`extract.cells`, ``qian-diagonal``): each line slot has a
segment, and the pair ``(r, c)`` of segments ``(a, b)`` holds ``s_ab W_row(r) W_col(c)``; the ratios keep
the marginals, so everything that reads ``W_row`` and ``W_col`` alone stays exact.

File format (``docs/matte-format.md``): a zarr group, no pickle.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zarr

from envmatte.errors import MatteError
from envmatte.registry import check_format

from . import boxes, cells, compositing

FORMAT = "envmatte-matte"
VERSION = 3
#: Versions this envmatte reads: version 1 had no boxes, version 2 no cells.
READS = (1, 2, 3)
#: A pixel whose frequency fit leaves more than this relative residual is low-confidence.
LOW_CONFIDENCE = 0.5
_ARRAYS = ("mask", "F", "rho", "pixels", "row_index", "row_weight", "col_index", "col_weight", "residual", "capped",
           "box_index", "box_weight", "row_cell", "col_cell", "cell_ratio")
_ADDED = {"box_index": 2, "box_weight": 2, "row_cell": 3, "col_cell": 3, "cell_ratio": 3}  # array -> version



@dataclass
class EnvironmentMatte:
    """An environment matte of ``P`` foreground pixels, ``c`` channels, ``L`` lines and ``R`` boxes each.

    Attributes
    ----------
    mask : (h, w) bool
    F, rho : (h, w, c) float32
    pixels : (P,) int64
        Flat indices ``y * w + x`` of the foreground pixels, in mask order.
    n : int
        Backdrop resolution.
    channels : list of str
    row_index, col_index : (P, c, L) int32
        Contributing rows / columns, -1 for unused slots (``L = 0``: no separable part).
    row_weight, col_weight : (P, c, L) float32
        ``W_row``, ``W_col``: a pixel's separable part is ``W_row W_col``.
    box_index : (P, c, R, 4) int32
        ``(r0, r1, c0, c1)`` of each box, ``r0 = -1`` for unused slots (``R = 0``: none).
    box_weight : (P, c, R) float32
        The weight each box holds, spread evenly over its texels.
    row_cell, col_cell : (P, c, L) int8
        Each line slot's segment, -1 for unused slots and pixels without cells (``L = 0``: no cells).
    cell_ratio : (P, c, q, q) float32
        ``s_ab`` of the cell of row segment ``a`` and column segment ``b`` (``q = 0``: no cells).
    residual : (P, c, 2) float32
        Relative residual of the method's two fits (rows and columns, coarse and fine, ...).
    capped : (P, c, 2) bool
        The fit still improved at the largest sparsity the frames determine.
    """

    mask: np.ndarray
    F: np.ndarray
    rho: np.ndarray
    pixels: np.ndarray
    n: int
    channels: list
    row_index: np.ndarray | None = None
    row_weight: np.ndarray | None = None
    col_index: np.ndarray | None = None
    col_weight: np.ndarray | None = None
    residual: np.ndarray | None = None
    capped: np.ndarray | None = None
    box_index: np.ndarray | None = None
    box_weight: np.ndarray | None = None
    row_cell: np.ndarray | None = None
    col_cell: np.ndarray | None = None
    cell_ratio: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        P, c = len(self.pixels), self.F.shape[2]
        for name, dt in (("row_index", np.int32), ("row_weight", np.float32), ("col_index", np.int32),
                         ("col_weight", np.float32)):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros((P, c, 0), dt))
        if self.box_index is None or self.box_weight is None:
            self.box_index, self.box_weight = boxes.empty(P, c)
        if self.row_cell is None or self.col_cell is None or self.cell_ratio is None:
            self.row_cell, self.col_cell = np.zeros((P, c, 0), np.int8), np.zeros((P, c, 0), np.int8)
            self.cell_ratio = np.zeros((P, c, 0, 0), np.float32)
        if self.residual is None:
            self.residual = np.zeros((P, c, 2), np.float32)
        if self.capped is None:
            self.capped = np.zeros((P, c, 2), bool)

    def mass(self, channel: int = 0) -> np.ndarray:
        """``(P,)`` total weight of each pixel's ``W`` (1, or 0 where nothing was found)."""
        lines = self.row_weight[:, channel].sum(axis=1) * self.col_weight[:, channel].sum(axis=1)
        return lines + self.box_weight[:, channel].sum(axis=1)

    def centroids(self, channel: int = 0) -> np.ndarray:
        """``(P, 2)`` weighted centre ``(row, col)`` of each pixel's ``W`` on the backdrop (NaN where empty)."""
        ri, rw = self.row_index[:, channel], self.row_weight[:, channel]
        ci, cw = self.col_index[:, channel], self.col_weight[:, channel]
        # W_row and W_col each sum to 1 where found, so their index-weighted sums are the centre
        lines = np.stack([(np.maximum(ri, 0) * rw).sum(1), (np.maximum(ci, 0) * cw).sum(1)], axis=1)
        lm = rw.sum(1).astype(float) * cw.sum(1)
        bm = self.box_weight[:, channel].sum(1).astype(float)
        if not bm.any():
            return np.where(lm[:, None] > 0, lines, np.nan)
        box_c = boxes.centroids(self.box_index[:, channel], self.box_weight[:, channel])
        mixed = (lm[:, None] * lines + bm[:, None] * box_c) / np.maximum(lm + bm, 1e-300)[:, None]
        out = np.where((bm > 0)[:, None], np.where((lm > 0)[:, None], mixed, box_c), lines)
        return np.where((lm + bm > 0)[:, None], out, np.nan)

    def covers(self, channel: int, pixel: np.ndarray, row: np.ndarray, col: np.ndarray,
               chunk: int = 1 << 20) -> np.ndarray:
        """Whether ``W`` of matte pixel ``pixel[i]`` (an index into :attr:`pixels`) is > 0 at texel ``(row[i], col[i])``."""
        P = len(self.pixels)
        out = np.zeros(len(pixel), dtype=bool)
        if self.row_index.shape[-1]:
            row_in, col_in = np.zeros((P, self.n), bool), np.zeros((P, self.n), bool)
            for idx, wgt, table in ((self.row_index, self.row_weight, row_in), (self.col_index, self.col_weight, col_in)):
                p, j = np.nonzero((idx[:, channel] >= 0) & (wgt[:, channel] > 0))
                table[p, idx[p, channel, j]] = True
            lines = row_in[pixel, row] & col_in[pixel, col]
            if self.cell_ratio.shape[-1]:  # a cell of ratio 0 holds nothing
                a, b = (self._segment_of(idx, seg, channel, pixel, at) for idx, seg, at in
                        ((self.row_index, self.row_cell, row), (self.col_index, self.col_cell, col)))
                ratio = self.cell_ratio[pixel, channel, np.maximum(a, 0), np.maximum(b, 0)]
                lines &= (a < 0) | (b < 0) | (ratio > 0)
            out |= lines
        if self.box_index.shape[-2]:
            step = max(1, chunk // self.box_index.shape[-2])
            for i in range(0, len(pixel), step):
                sl = slice(i, i + step)
                out[sl] |= boxes.covers(self.box_index[:, channel], self.box_weight[:, channel], pixel[sl], row[sl],
                                        col[sl])
        return out

    def _segment_of(self, index, segment, channel, pixel, line):
        """The cell segment of line ``line[i]`` of matte pixel ``pixel[i]`` (-1: none)."""
        table = np.full((len(self.pixels), self.n), -1, np.int8)
        p, j = np.nonzero(segment[:, channel] >= 0)
        table[p, index[p, channel, j]] = segment[p, channel, j]
        return table[pixel, line]

    def pair_weights(self, sel, channel: int, L: int | None = None) -> np.ndarray:
        """``(p, L, L)``: ``W_row W_col`` of pixels ``sel`` over their first ``L`` slots, cells' ratios applied."""
        L = self.row_index.shape[-1] if L is None else L
        rw, cw = self.row_weight[sel, channel, :L], self.col_weight[sel, channel, :L]
        w = rw[:, :, None] * cw[:, None, :]
        if self.cell_ratio.shape[-1]:
            w = w * cells.pair_ratios(self.row_cell[sel, channel, :L], self.col_cell[sel, channel, :L],
                                      self.cell_ratio[sel, channel])
        return w

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.F.shape

    @property
    def low_confidence(self) -> np.ndarray:
        """``(P, c)`` True where a fit explains the signal poorly or needed more
        unknowns than the frames determine (``M`` below the sparsity)."""
        return (self.residual.max(axis=-1) > LOW_CONFIDENCE) | self.capped.any(axis=-1)

    def composite(self, background, outside=None, budget: int = 1 << 24) -> np.ndarray:
        """The object in front of a new background, Eq. (1) with Eq. (4).

        Parameters
        ----------
        background : array_like, shape (n, n) or (n, n, c) (other sizes are resampled)
            Linear intensities, row 0 at the top of the monitor.
        outside : array_like, shape (h, w, c), optional
            Pixels outside the mask. Default: the background resampled to the
            image, as if the camera saw the monitor straight on.
        budget : int
            Array elements built at once (bounds memory).

        Returns
        -------
        ndarray, shape (h, w, c), float32
        """
        return compositing.composite(self, background, outside, budget)

    def sources(self, y: int, x: int, channel: int = 0):
        """Contributing backdrop texels of pixel ``(y, x)``: ``(rows, cols, weights)`` of ``rho W``.

        For correspondences (e.g. reconstructing transparent objects); empty outside the mask.
        """
        h, w, _ = self.shape
        hit = np.nonzero(self.pixels == y * w + x)[0]
        if not hit.size:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
        p = hit[0]
        ri, ci = self.row_index[p, channel], self.col_index[p, channel]
        r, c = np.meshgrid(ri[ri >= 0], ci[ci >= 0], indexing="ij")
        wgt = self.pair_weights(slice(p, p + 1), channel)[0][np.ix_(ri >= 0, ci >= 0)]
        _, tex, bw = boxes.texels(self.box_index[p:p + 1, channel], self.box_weight[p:p + 1, channel], self.n)
        rows, cols = np.concatenate([r.ravel(), tex // self.n]), np.concatenate([c.ravel(), tex % self.n])
        return rows, cols, np.concatenate([wgt.ravel(), bw]) * self.rho[y, x, channel]

    def transport(self, channel: int = 0):
        """The matte as a sparse ``(h*w, n*n)`` transport ``rho W`` (comparable with the truth)."""
        import scipy.sparse as sp

        h, w, _ = self.shape
        ri, ci = self.row_index[:, channel], self.col_index[:, channel]
        rho = self.rho.reshape(-1, self.shape[2])[self.pixels, channel]
        wgt = self.pair_weights(slice(None), channel) * rho[:, None, None]
        tex = np.maximum(ri, 0)[:, :, None] * self.n + np.maximum(ci, 0)[:, None, :]
        rows = np.broadcast_to(self.pixels[:, None, None], tex.shape)
        keep = wgt > 0
        bp, btex, bw = boxes.texels(self.box_index[:, channel], self.box_weight[:, channel], self.n)
        data = np.concatenate([wgt[keep], bw * rho[bp]]).astype(wgt.dtype)
        ij = (np.concatenate([rows[keep], self.pixels[bp]]), np.concatenate([tex[keep], btex]))
        return sp.csr_matrix((data, ij), shape=(h * w, self.n * self.n))

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write the matte as a zarr group (atomically: a temp directory renamed into place)."""
        path = Path(path)
        if path.exists() and not overwrite:
            msg = f"{path} already exists; pass --overwrite to replace it"
            raise FileExistsError(msg)
        from envmatte.acquisition.store import staged

        # the old matte is moved aside, not deleted, until the new one is in place; a failure (a full disk)
        # leaves nothing behind and the old matte as it was
        with staged(path, overwrite=True, make=False) as tmp:
            g = zarr.open_group(str(tmp), mode="w")
            for name in _ARRAYS:
                g.create_array(name, data=np.asarray(getattr(self, name)))
            g.attrs.update({"format": FORMAT, "version": VERSION, "n": int(self.n), "channels": list(self.channels),
                            "meta": json.loads(json.dumps(self.meta, default=_plain))})
        return path


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def load_matte(path: str | os.PathLike) -> EnvironmentMatte:
    """Read a matte written by :meth:`EnvironmentMatte.save`."""
    path = Path(path)
    try:
        g = zarr.open_group(str(path), mode="r")
        attrs = dict(g.attrs)
    except Exception as err:  # noqa: BLE001 - zarr raises several types for broken stores
        msg = f"{path} is not a readable matte: {err}"
        raise MatteError(msg) from err
    version = attrs.get("version") if attrs.get("version") in READS else VERSION
    check_format(attrs, FORMAT, version, str(path), "matte", MatteError)
    wanted = [a for a in _ARRAYS if _ADDED.get(a, 1) <= version]
    missing = [a for a in wanted if a not in g]
    if missing:
        msg = f"{path} is missing arrays {missing}"
        raise MatteError(msg)
    arrays = {a: g[a][:] for a in wanted}  # older versions: the later parts stay empty
    return EnvironmentMatte(**arrays, n=int(attrs["n"]), channels=list(attrs["channels"]), meta=attrs.get("meta", {}))
