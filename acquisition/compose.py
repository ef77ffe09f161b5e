"""Compose captured frames from a light transport: ``C = F + T B`` (Eq. (1)).

Row- and column-based patterns are separable, so their frames need only the
transport's row and column marginals (``P x n``) times an ``n x M`` pattern
table; constant backdrops need only ``rho``; only 2-D backdrops
(checkerboards, photographs) touch the full ``P x n^2`` transport.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from . import backdrops, devices
from . import plan as plan_mod


@dataclass
class Backdrops:
    """A frame list as one linear map from ``[rho, row marginal, column marginal]``.

    ``V`` is ``(1 + 2n, frames)``: a constant frame ``b`` has ``b`` in row 0, a
    row-based frame its profile in rows ``1..n``, a column-based frame in rows
    ``n+1..2n``. Block patterns need only the transport's block sums: for a
    ``G x G`` grid, ``blocks[G] = (frame index, values (G*G, m_G))``; patterns
    constant along diagonals only its diagonal marginals (:func:`diagonal_operators`),
    ``diagonal = (frame index, values (2 (2n - 1), m_d))``. Other 2-D frames
    (``image_index``) need the full transport and ``images`` ``(n*n, m_img)``; colour frames, one image per
    display primary, ``colour = (frame index, values (n*n, 3, m_c))``, each channel its mix of the three.
    """

    V: np.ndarray
    image_index: np.ndarray
    images: np.ndarray
    blocks: dict = field(default_factory=dict)
    diagonal: tuple | None = None
    colour: tuple | None = None


def group(entries: list[dict], n: int, display: dict | None = None) -> Backdrops:
    """Encode frame entries for :func:`compose`.

    ``display`` (a scene's ``[display]`` table) maps pattern values to the
    radiance the monitor emits (:func:`acquisition.devices.show`); it acts on each
    value, so a row pattern stays a row pattern.
    """
    V = np.zeros((1 + 2 * n, len(entries)))
    image_index, images, blocks, diag, colour = [], [], {}, [], []
    for j, e in enumerate(entries):
        kind, v = plan_mod.profile(e, n)
        v = devices.show(v, display)
        if kind == "const":
            V[0, j] = float(v)
        elif kind == "row":
            V[1:n + 1, j] = v
        elif kind == "col":
            V[n + 1:, j] = v
        elif kind in ("diag", "anti"):
            d = np.zeros(2 * (2 * n - 1))
            d[slice(0, 2 * n - 1) if kind == "diag" else slice(2 * n - 1, None)] = v
            diag.append((j, d))
        elif kind == "colour":
            colour.append((j, np.asarray(v, dtype=float).reshape(n * n, 3)))
        elif kind == "blocks":
            backdrops.check_blocks(n, v.shape[0])
            blocks.setdefault(v.shape[0], ([], []))
            blocks[v.shape[0]][0].append(j)
            blocks[v.shape[0]][1].append(np.asarray(v, dtype=float).ravel())
        else:
            image_index.append(j)
            images.append(np.asarray(v, dtype=float).ravel())
    imgs = np.stack(images, axis=1) if images else np.zeros((n * n, 0))
    blocks = {G: (np.asarray(idx, dtype=np.int64), np.stack(vals, axis=1)) for G, (idx, vals) in blocks.items()}
    diagonal = (np.array([j for j, _ in diag]), np.stack([d for _, d in diag], axis=1)) if diag else None
    rgb = (np.array([j for j, _ in colour]), np.stack([v for _, v in colour], axis=2)) if colour else None
    return Backdrops(V, np.asarray(image_index, dtype=np.int64), imgs, blocks, diagonal, rgb)


def _read_only(m: sp.csr_matrix) -> sp.csr_matrix:
    """``m`` with its arrays read-only: the operators below are cached and shared (across threads too), so an
    in-place edit by one caller would change them for all."""
    for a in (m.data, m.indices, m.indptr):
        a.flags.writeable = False
    return m


@lru_cache(maxsize=8)
def diagonal_operators(n: int) -> sp.csr_matrix:
    """``(n^2, 2 (2n - 1))`` matrix taking a transport row to its sums along the diagonals ``r + c`` and the
    anti-diagonals ``r - c + n - 1`` (the line indices of patterns constant along either)."""
    tex = np.arange(n * n)
    r, c = tex // n, tex % n
    cols = np.concatenate([r + c, 2 * n - 1 + r - c + n - 1])
    return _read_only(sp.csr_matrix((np.ones(2 * n * n), (np.concatenate([tex, tex]), cols)),
                                    shape=(n * n, 2 * (2 * n - 1))))


@lru_cache(maxsize=8)
def block_sums(n: int, G: int) -> sp.csr_matrix:
    """``(n^2, G^2)`` matrix taking a transport row to its sum over each of ``G x G`` backdrop blocks.

    Made once per ``(n, G)`` (as are the diagonal and marginal operators): every tile of every frame write
    takes it, and building its ``n^2`` entries was 15% of an adaptive capture's time. Read only.
    """
    backdrops.check_blocks(n, G)
    tex = np.arange(n * n)
    s = n // G
    block = (tex // n // s) * G + (tex % n) // s
    return _read_only(sp.csr_matrix((np.ones(n * n), (tex, block)), shape=(n * n, G * G)))


@lru_cache(maxsize=8)
def marginal_operators(n: int) -> sp.csr_matrix:
    """``(n^2, 1 + 2n)`` matrix taking a transport row to ``[rho, row marginal, column marginal]``."""
    tex = np.arange(n * n)
    rows = np.concatenate([tex, tex, tex])
    cols = np.concatenate([np.zeros(n * n, dtype=np.int64), 1 + tex // n, 1 + n + tex % n])
    return _read_only(sp.csr_matrix((np.ones(3 * n * n), (rows, cols)), shape=(n * n, 1 + 2 * n)))


def compose(T: sp.csr_matrix, F: np.ndarray, b: Backdrops, margins: sp.csr_matrix | None = None,
            mix: np.ndarray | None = None) -> np.ndarray:
    """Frames ``F + T B`` for a block of pixels (Eq. (1) with ``rho W = T``).

    Parameters
    ----------
    T : csr_matrix, shape (P, n*n)
        Transport of the block's pixels.
    F : ndarray, shape (P,)
        Ambient term.
    b : Backdrops
        From :func:`group`.
    margins : csr_matrix, shape (P, 1 + 2n), optional
        ``T @ marginal_operators(n)``, if already computed.
    mix : ndarray, shape (3,), optional
        How much of each display primary this channel sees (``simulate.testimages.channel_mix``); needed
        only for colour frames.

    Returns
    -------
    ndarray, shape (P, n_frames), float32
    """
    if margins is None:
        margins = T @ marginal_operators((b.V.shape[0] - 1) // 2)
    out = np.asarray(margins @ b.V, dtype=np.float32)
    n = (b.V.shape[0] - 1) // 2
    for G, (idx, vals) in b.blocks.items():
        out[:, idx] = np.asarray((T @ block_sums(n, G)) @ vals, dtype=np.float32)
    if b.diagonal is not None:
        idx, vals = b.diagonal
        out[:, idx] = np.asarray((T @ diagonal_operators(n)) @ vals, dtype=np.float32)
    if b.image_index.size:
        out[:, b.image_index] = np.asarray(T @ b.images, dtype=np.float32)
    if b.colour is not None:
        if mix is None:
            msg = "colour backdrops need the channel's mix of display primaries (mix=)"
            raise ValueError(msg)
        idx, vals = b.colour
        out[:, idx] = np.asarray(T @ np.einsum("tpm,p->tm", vals, np.asarray(mix, dtype=float)), dtype=np.float32)
    out += np.asarray(F, dtype=np.float32)[:, None]
    return out
