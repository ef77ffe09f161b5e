"""The environment matte: mask, ``F``, ``rho`` and sparse row/column weights (Eqs. (1), (4)).

Stored per foreground pixel and channel: the ``L`` strongest contributing
rows ``W_row`` and columns ``W_col`` (indices, weights summing to 1), so that
``W = W_row W_col`` (Eq. (4)) and a composite is
``C = F + rho sum_{r,c} W_row(r) W_col(c) B(r, c)`` (Eq. (1)).

File format (``docs/matte-format.md``): a zarr group, no pickle.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zarr

from envmatte.errors import MatteError
from envmatte.registry import check_format

FORMAT = "envmatte-matte"
VERSION = 1
#: A pixel whose frequency fit leaves more than this relative residual is low-confidence.
LOW_CONFIDENCE = 0.5
_ARRAYS = ("mask", "F", "rho", "pixels", "row_index", "row_weight", "col_index", "col_weight", "residual", "capped")




@dataclass
class EnvironmentMatte:
    """An environment matte of ``P`` foreground pixels, ``c`` channels, ``L`` lines each.

    Attributes
    ----------
    mask : (h, w) bool
    F, rho : (h, w, c) float32
    pixels : (P,) int64
        Flat indices ``y * w + x`` of the foreground pixels, in mask order.
    row_index, col_index : (P, c, L) int32
        Contributing rows / columns, -1 for unused slots.
    row_weight, col_weight : (P, c, L) float32
        ``W_row``, ``W_col``: each pixel's weights sum to 1 (or 0: nothing found).
    residual : (P, c, 2) float32
        Relative residual of the row and column frequency fits.
    capped : (P, c, 2) bool
        The fit still improved at the largest sparsity the frames determine.
    n : int
        Backdrop resolution.
    """

    mask: np.ndarray
    F: np.ndarray
    rho: np.ndarray
    pixels: np.ndarray
    row_index: np.ndarray
    row_weight: np.ndarray
    col_index: np.ndarray
    col_weight: np.ndarray
    residual: np.ndarray
    capped: np.ndarray
    n: int
    channels: list
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.F.shape

    @property
    def low_confidence(self) -> np.ndarray:
        """``(P, c)`` True where a fit explains the signal poorly or needed more
        unknowns than the frames determine (``M`` below the sparsity)."""
        return (self.residual.max(axis=-1) > LOW_CONFIDENCE) | self.capped.any(axis=-1)

    def _background(self, background) -> np.ndarray:
        B = np.asarray(background, dtype=np.float32)
        c = self.shape[2]
        if B.ndim == 2:
            B = np.repeat(B[..., None], c, axis=-1)
        if B.shape[:2] != (self.n, self.n):
            B = _resize(B, self.n, self.n)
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
        B = self._background(background)
        h, w, c = self.shape
        out = (_resize(B, h, w) if outside is None else np.asarray(outside, np.float32)).reshape(h * w, c).copy()
        F, rho = self.F.reshape(-1, c), self.rho.reshape(-1, c)
        L = self.row_index.shape[-1]
        # few lines per pixel: gather the L x L texels; many (an oracle): dense W_row^T B W_col
        dense = L * L > 4 * self.n
        chunk = max(1, budget // (self.n if dense else L * L))
        for p0 in range(0, len(self.pixels), chunk):
            sl = slice(p0, p0 + chunk)
            px = self.pixels[sl]
            for ch in range(c):
                ri, rw = self.row_index[sl, ch], self.row_weight[sl, ch]
                ci, cw = self.col_index[sl, ch], self.col_weight[sl, ch]
                if dense:
                    wr, wc = _dense_lines(ri, rw, self.n), _dense_lines(ci, cw, self.n)
                    wb = np.einsum("pc,pc->p", wr @ B[..., ch], wc)
                else:
                    vals = B[np.maximum(ri, 0)[:, :, None], np.maximum(ci, 0)[:, None, :], ch]
                    wb = np.einsum("pi,pj,pij->p", rw, cw, vals)
                out[px, ch] = F[px, ch] + rho[px, ch] * wb
        return out.reshape(h, w, c)

    def sources(self, y: int, x: int, channel: int = 0):
        """Contributing backdrop texels of pixel ``(y, x)``: ``(rows, cols, weights)`` of ``rho W``.

        For correspondences (e.g. reconstructing transparent objects); empty outside the mask.
        """
        h, w, _ = self.shape
        hit = np.nonzero(self.pixels == y * w + x)[0]
        if not hit.size:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
        p = hit[0]
        ri, rw = self.row_index[p, channel], self.row_weight[p, channel]
        ci, cw = self.col_index[p, channel], self.col_weight[p, channel]
        r, c = np.meshgrid(ri[ri >= 0], ci[ci >= 0], indexing="ij")
        wgt = np.outer(rw[ri >= 0], cw[ci >= 0]) * self.rho[y, x, channel]
        return r.ravel(), c.ravel(), wgt.ravel()

    def transport(self, channel: int = 0):
        """The matte as a sparse ``(h*w, n*n)`` transport ``rho W`` (comparable with the truth)."""
        import scipy.sparse as sp

        h, w, _ = self.shape
        ri, rw = self.row_index[:, channel], self.row_weight[:, channel]
        ci, cw = self.col_index[:, channel], self.col_weight[:, channel]
        wgt = (rw[:, :, None] * cw[:, None, :]) * self.rho.reshape(-1, self.shape[2])[self.pixels, channel][:, None, None]
        tex = np.maximum(ri, 0)[:, :, None] * self.n + np.maximum(ci, 0)[:, None, :]
        rows = np.broadcast_to(self.pixels[:, None, None], tex.shape)
        keep = wgt > 0
        return sp.csr_matrix((wgt[keep], (rows[keep], tex[keep])), shape=(h * w, self.n * self.n))

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write the matte as a zarr group (atomically: a temp directory renamed into place)."""
        path = Path(path)
        if path.exists() and not overwrite:
            msg = f"{path} already exists; pass --overwrite to replace it"
            raise FileExistsError(msg)
        tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        g = zarr.open_group(str(tmp), mode="w")
        for name in _ARRAYS:
            g.create_array(name, data=np.asarray(getattr(self, name)))
        g.attrs.update({"format": FORMAT, "version": VERSION, "n": int(self.n), "channels": list(self.channels),
                        "meta": json.loads(json.dumps(self.meta, default=_plain))})
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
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
    check_format(attrs, FORMAT, VERSION, str(path), "matte", MatteError)
    missing = [a for a in _ARRAYS if a not in g]
    if missing:
        msg = f"{path} is missing arrays {missing}"
        raise MatteError(msg)
    arrays = {a: g[a][:] for a in _ARRAYS}
    return EnvironmentMatte(**arrays, n=int(attrs["n"]), channels=list(attrs["channels"]), meta=attrs.get("meta", {}))


def _dense_lines(index: np.ndarray, weight: np.ndarray, n: int) -> np.ndarray:
    """``(P, L)`` sparse line weights to dense ``(P, n)``."""
    out = np.zeros((len(index), n), np.float32)
    p, j = np.nonzero(index >= 0)
    out[p, index[p, j]] = weight[p, j]
    return out


def _resize(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Nearest-neighbour resampling of ``(H, W, c)`` to ``(h, w, c)``."""
    H, W = img.shape[:2]
    ys = np.minimum((np.arange(h) + 0.5) * H / h, H - 1).astype(int)
    xs = np.minimum((np.arange(w) + 0.5) * W / w, W - 1).astype(int)
    return img[ys][:, xs]
