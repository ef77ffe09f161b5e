"""Compose captured frames from a light transport: ``C = F + T B`` (Eq. (1)).

Row- and column-based patterns are separable, so their frames need only the
transport's row and column marginals (``P x n``) times an ``n x M`` pattern
table; constant backdrops need only ``rho``; only 2-D backdrops
(checkerboards, photographs) touch the full ``P x n^2`` transport.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import plan as plan_mod


@dataclass
class Backdrops:
    """Frames grouped by how they are composed; ``order`` restores frame order."""

    const: np.ndarray  # (m_const,)
    row: np.ndarray  # (n, m_row)
    col: np.ndarray  # (n, m_col)
    image: np.ndarray  # (n*n, m_img)
    order: np.ndarray  # position of every frame in concat(const, row, col, image)


def group(entries: list[dict], n: int) -> Backdrops:
    """Sort frame entries into constant, row, column and image backdrops."""
    parts = {"const": [], "row": [], "col": [], "image": []}
    where = []
    for e in entries:
        kind, v = plan_mod.profile(e, n)
        where.append((kind, len(parts[kind])))
        parts[kind].append(v)
    offsets = {}
    acc = 0
    for kind in ("const", "row", "col", "image"):
        offsets[kind] = acc
        acc += len(parts[kind])
    order = np.array([offsets[k] + i for k, i in where], dtype=np.int64)

    def stack(vs, size):
        return np.stack(vs, axis=1) if vs else np.zeros((size, 0))

    return Backdrops(
        const=np.asarray(parts["const"], dtype=float),
        row=stack(parts["row"], n),
        col=stack(parts["col"], n),
        image=stack([b.ravel() for b in parts["image"]], n * n),
        order=order,
    )


def marginal_operators(n: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """``(n^2, n)`` matrices summing texels over columns (rows) and rows (columns)."""
    tex = np.arange(n * n)
    ones = np.ones(n * n)
    return (sp.csr_matrix((ones, (tex, tex // n)), shape=(n * n, n)),
            sp.csr_matrix((ones, (tex, tex % n)), shape=(n * n, n)))


def compose(T: sp.csr_matrix, F: np.ndarray, b: Backdrops, Tr=None, Tc=None) -> np.ndarray:
    """Frames ``F + T B`` for a block of pixels.

    Parameters
    ----------
    T : csr_matrix, shape (P, n*n)
        Transport of the block's pixels.
    F : ndarray, shape (P,)
        Ambient term.
    b : Backdrops
        From :func:`group`.
    Tr, Tc : csr_matrix, shape (P, n), optional
        Row and column marginals, if already computed.

    Returns
    -------
    ndarray, shape (P, n_frames)
    """
    n = b.row.shape[0]
    if Tr is None or Tc is None:
        R, C = marginal_operators(n)
        Tr, Tc = T @ R, T @ C
    rho = np.asarray(T.sum(axis=1)).ravel()
    blocks = [rho[:, None] * b.const[None, :], Tr @ b.row, Tc @ b.col]
    if b.image.shape[1]:
        blocks.append(T @ b.image)
    out = np.concatenate([np.asarray(x) for x in blocks], axis=1)
    return F[:, None] + out[:, b.order]
