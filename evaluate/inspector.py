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

import contextlib
import gc
import json

import numpy as np

from .transport_metrics import matte_marginals, true_marginals, wasserstein_1d

TILE = 32
KEEP, MOST = 0.005, 48


def _sparse(v: np.ndarray) -> list[list]:
    """Per row of ``v`` (normalised marginals), ``[[texel, weight], ...]``: the entries that show in a plot.

    An entry shows when it is at least ``KEEP`` of its row's largest (and positive), at most the ``MOST``
    largest of them, in texel order, weights to three significant digits.
    """
    top = v.max(axis=1, initial=0.0)[:, None]
    show = (v >= KEEP * top) & (top > 0)
    crowded = np.flatnonzero(show.sum(1) > MOST)
    if crowded.size:  # rare: keep only the MOST largest
        largest = np.argpartition(-v[crowded], MOST - 1, axis=1)[:, :MOST]
        show[crowded] = False
        show[crowded[:, None], largest] = True
    rows, texels = np.nonzero(show)  # row by row, in texel order
    ends = np.cumsum(show.sum(1)).tolist()
    texels, weights = texels.tolist(), _three_digits(v[rows, texels]).tolist()
    return [[[t, x] for t, x in zip(texels[a:b], weights[a:b], strict=True)]
            for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def _three_digits(x: np.ndarray) -> np.ndarray:
    """``x`` in ``[0, 1]`` to three significant digits: ``float(f"{x:.3g}")`` for a whole array.

    ``m / 10**k`` with ``m`` the rounded integer: both exact, and a division rounds correctly, so the result
    is the double nearest the decimal, as the text round trip gives.
    """
    x = np.asarray(x, dtype=float)
    pos = x > 0
    k = np.where(pos, 2 - np.floor(np.log10(np.where(pos, x, 1.0))), 0).astype(int)
    scale = 10.0 ** k
    return np.where(pos, np.round(x * scale) / scale, 0.0)


@contextlib.contextmanager
def _no_collection():
    """The cyclic garbage collector paused: the tiles are millions of small lists and dicts, none in a cycle,
    and the collections their allocation triggers cost a good part of the time."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def inspector_tiles(matte, acq, channel: int = 0, tile: int = TILE) -> dict[str, str]:
    """``{file name: script}`` for every tile of the image that holds foreground pixels."""
    with _no_collection():
        return _tiles(matte, acq, channel, tile)


def _tiles(matte, acq, channel: int, tile: int) -> dict[str, str]:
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
        r, c, tr, tc = (_sparse(a) for a in norm)
        res = matte.residual[sel, channel].tolist()
        for j, i in enumerate(sel.tolist()):
            y, x = divmod(int(px[i]), w)
            name = f"t_{y // tile}_{x // tile}"
            tiles.setdefault(name, {})[f"{y}_{x}"] = {
                "r": r[j], "c": c[j], "tr": tr[j], "tc": tc[j], "res": [float(f"{v:.3g}") for v in res[j]],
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
