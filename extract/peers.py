"""Peers & Dutre's wavelet environment matting (EGSR 2003): Haar wavelet backdrops, refined adaptively.

Each backdrop shows one 2-D Haar wavelet ``psi`` (+-1 on a cell of the
``2^l`` grid) as ``(1 + psi) / 2``; a pixel records ``C = F + rho (1 + <W,
psi>) / 2``, so ``<W, psi> = 2 (C - F) / rho - 1`` is one coefficient of its
transport in the Haar basis. Acquisition is adaptive: starting from the
whole monitor's three wavelets, a cell's four children are shown next only
where some foreground pixel's coefficients on the cell reach ``threshold``
(:func:`refine`), down to ``max_level``. The simulator composes each
requested backdrop from the traced transport as it is asked for
(:mod:`simulate.extend`), so the feedback loop is real; a photographed
capture cannot replay it.

The matte: each pixel's transport rebuilt from its coefficients on the
quadtree of measured cells, descending only where its own coefficients reach
``threshold``, the leaves as boxes (:mod:`extract.boxes`).
"""

from __future__ import annotations

import numpy as np

from envmatte.errors import AcquisitionError

from . import mask as mask_mod
from .matte import EnvironmentMatte
from .stream import ambient_frames, compute_mask, stream_pixels

KINDS = ("h", "v", "d")
#: Signs of the h, v, d wavelets on a cell's quadrants TL, TR, BL, BR.
SIGNS = np.array([[1, 1, -1, -1], [1, -1, 1, -1], [1, -1, -1, 1]], dtype=float)


def haar_frames(entries: list[dict]) -> dict:
    """``{(level, row, col): [frame of h, v, d]}`` for every cell whose three wavelets were captured."""
    found = {}
    for i, e in enumerate(entries):
        if e.get("family") == "haar":
            found.setdefault((int(e["level"]), int(e["row"]), int(e["col"])), {})[e["kind"]] = i
    cells = {cell: [k[x] for x in KINDS] for cell, k in found.items() if set(k) == set(KINDS)}
    if (0, 0, 0) not in cells:
        msg = "method 'peers' needs the whole monitor's three Haar wavelets (family 'haar', level 0)"
        raise AcquisitionError(msg)
    return cells


def coefficients(sig: np.ndarray, F: np.ndarray, rho: np.ndarray, index: list[int]) -> np.ndarray:
    """``<W, psi>`` for the frames at ``index`` ``(P, len(index))``: ``2 (C - F) / rho - 1`` (0 where rho is 0)."""
    lit = rho > 0
    c = 2 * (sig[:, index] - F[:, None]) / np.where(lit, rho, 1.0)[:, None] - 1
    return np.where(lit[:, None], c, 0.0)


def refine(acq) -> list[dict]:
    """The next round: the children of every deepest measured cell some foreground pixel's coefficients mark."""
    plan = acq.manifest.get("plan", {})
    threshold, max_level = float(plan.get("threshold", 0.02)), int(plan.get("max_level", 5))
    cells = haar_frames(acq.entries)
    level = max(lv for lv, _, _ in cells)
    if level >= max_level:
        return []
    deepest = [cell for cell in cells if cell[0] == level]
    black, solid, b = ambient_frames(acq.entries)
    fg = compute_mask(acq)
    marked = np.zeros(len(deepest), dtype=bool)
    frames = acq.frames
    for y0 in range(0, acq.shape[0], 32):  # every channel, tile row by tile row
        tile = frames[y0:y0 + 32]
        sel = fg[y0:y0 + 32]
        if not sel.any():
            continue
        s = tile[sel].astype(float)  # (p, c, frames)
        for ch in range(s.shape[1]):
            F, rho = mask_mod.ambient_and_attenuation(s[:, ch, black], s[:, ch, solid], b)
            for j, cell in enumerate(deepest):
                if not marked[j]:
                    marked[j] = np.abs(coefficients(s[:, ch], F, rho, cells[cell])).max() >= threshold
    return [{"family": "haar", "level": level + 1, "row": 2 * r + dr, "col": 2 * c + dc, "kind": k}
            for (lv, r, c), m in zip(deepest, marked, strict=True) if m for dr in (0, 1) for dc in (0, 1)
            for k in KINDS]


def leaves(coef: dict, n: int, threshold: float, R: int) -> tuple[np.ndarray, np.ndarray]:
    """One pixel's transport rebuilt on the quadtree: its ``R`` heaviest leaf cells as boxes, weights summing to 1.

    ``coef``: ``{(level, row, col): (c_h, c_v, c_d)}`` of the measured cells. A cell's children have mean
    density ``mu + sum_k c_k s_k(q) / A`` (``A`` the cell's area); the pixel descends where its
    coefficients reach ``threshold``, else the cell is a leaf.
    """
    out_box, out_w = [], []
    stack = [((0, 0, 0), 1.0 / (n * n))]
    while stack:
        (lv, r, c), mu = stack.pop()
        size = n >> lv
        k = coef.get((lv, r, c))
        if k is None or np.abs(k).max() < threshold:
            out_box.append((r * size, (r + 1) * size, c * size, (c + 1) * size))
            out_w.append(mu * size * size)
            continue
        mus = mu + np.asarray(k) @ SIGNS / (size * size)
        for q, (dr, dc) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            stack.append(((lv + 1, 2 * r + dr, 2 * c + dc), mus[q]))
    w = np.maximum(np.array(out_w), 0.0)  # negative density is noise or an unresolved edge: no light
    order = np.argsort(-w)[:R]
    box = np.full((R, 4), -1, np.int32)
    wt = np.zeros(R, np.float32)
    total = w[order].sum()
    if total > 0:
        box[:len(order)] = np.array(out_box)[order]
        wt[:len(order)] = w[order] / total
    box[wt <= 0] = -1
    return box, wt


def extract_wavelets(acq, fg: np.ndarray, *, threshold: float, max_boxes: int, progress: bool = True,
                     workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Peers & Dutre's matte of the foreground pixels ``fg`` (see the module docstring)."""
    cells = haar_frames(acq.entries)
    black, solid, b = ambient_frames(acq.entries)
    n, R = int(acq.manifest["n"]), int(max_boxes)
    order = sorted(cells)
    index = [i for cell in order for i in cells[cell]]

    def solve(sig):
        P, C, _ = sig.shape
        out = {"box_index": np.full((P, C, R, 4), -1, np.int32), "box_weight": np.zeros((P, C, R), np.float32)}
        for ch in range(C):
            F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
            co = coefficients(sig[:, ch], F, rho, index).reshape(P, len(order), 3)
            for p in np.flatnonzero(rho > 0):
                out["box_index"][p, ch], out["box_weight"][p, ch] = leaves(dict(zip(order, co[p], strict=True)),
                                                                           n, threshold, R)
        return out

    extra = {} if batch is None else {"batch": batch}
    F, rho, px, parts = stream_pixels(acq, fg, solve, desc="extracting (peers)", progress=progress,
                                      workers=workers, **extra)
    c = acq.shape[2]
    if not parts:
        parts = {"box_index": np.full((0, c, R, 4), -1, np.int32), "box_weight": np.zeros((0, c, R), np.float32)}
    meta = {"m": 3 * len(cells), "levels": max(lv for lv, _, _ in cells) + 1}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
