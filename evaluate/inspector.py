"""Data for the report's pixel inspector: each pixel's recovered and true marginals, beside its pictures.

Clicking a pixel of a run's composite on a scene page shows its recovered row and column weights over the
backdrop beside the true transport's marginals, its residuals, its flags and its 1-D Wasserstein distance
(``evaluate/transport_metrics.py``). The data are plain scripts, one per 32 x 32 tile of the image
(``inspect/t_TY_TX.js``, each calling ``envmatteInspect(name, data)``), loaded by the page as they are
clicked: a script tag loads from ``file://`` where a fetch would be refused, and a page loads only the tiles
a person looks at.

Each marginal is stored sparsely (entries above ``KEEP`` of its largest, at most ``MOST``, three significant
digits): what a plot over the backdrop's ``n`` texels shows.
"""

from __future__ import annotations

import json

import numpy as np

from .transport_metrics import matte_marginals, true_marginals, wasserstein_1d

TILE = 32
KEEP, MOST = 0.005, 48


def _sparse(v: np.ndarray) -> list:
    """``[[texel, weight], ...]`` of a normalised marginal: the entries that show in a plot."""
    top = v.max() if v.size else 0.0
    if top <= 0:
        return []
    idx = np.flatnonzero(v >= KEEP * top)
    idx = idx[np.argsort(-v[idx])[:MOST]]
    return [[int(i), float(f"{v[i]:.3g}")] for i in np.sort(idx)]


def inspector_tiles(matte, acq, channel: int = 0, tile: int = TILE) -> dict[str, str]:
    """``{file name: script}`` for every tile of the image that holds foreground pixels."""
    h, w, _ = matte.shape
    n = matte.n
    px = np.asarray(matte.pixels)
    T = acq.transport(channel).tocsr()
    tiles: dict[str, dict] = {}
    low = matte.low_confidence  # (P, c)
    low = low[:, channel] if low.ndim == 2 else low
    for s0 in range(0, len(px), 2048):
        sel = np.arange(s0, min(s0 + 2048, len(px)))
        mr, mc = matte_marginals(matte, channel, sel)
        tr, tc = true_marginals(T[px[sel]], n)
        norm = [a / np.maximum(a.sum(1, keepdims=True), 1e-300) for a in (mr, mc, tr, tc)]
        found = (mr.sum(1) > 0) & (tr.sum(1) > 0)
        w1 = wasserstein_1d(norm[0], norm[2]) + wasserstein_1d(norm[1], norm[3])
        for j, i in enumerate(sel):
            y, x = divmod(int(px[i]), w)
            name = f"t_{y // tile}_{x // tile}"
            tiles.setdefault(name, {})[f"{y}_{x}"] = {
                "r": _sparse(norm[0][j]), "c": _sparse(norm[1][j]), "tr": _sparse(norm[2][j]),
                "tc": _sparse(norm[3][j]), "res": [float(f"{v:.3g}") for v in matte.residual[i, channel]],
                "low": bool(low[i]), "w1": float(f"{w1[j]:.3g}") if found[j] else None}
    return {f"{name}.js": f"envmatteInspect({json.dumps(name)}, "
                          f"{json.dumps({'n': n, 'px': data}, separators=(',', ':'))});\n"
            for name, data in tiles.items()}


def write_inspector(path, matte, acq) -> None:
    """Write :func:`inspector_tiles` into ``path/inspect/``."""
    from pathlib import Path

    out = Path(path) / "inspect"
    out.mkdir(parents=True, exist_ok=True)
    for name, text in inspector_tiles(matte, acq).items():
        (out / name).write_text(text)
