"""Wexler, Fitzgibbon & Zisserman's image-based environment matting (EGWR 2002): several natural backgrounds.

No designed backdrops: the object is photographed in front of ``K`` natural images ``B_1 .. B_K`` (here the
``natural`` frame family, :func:`envmatte.acquisition.backdrops.natural_image`, which a monitor shows, so the
backgrounds are known: the frame entries name them). Each pixel's colour is a weighted mixture of background
pixels, its footprint (the paper's receptive field) ``W``; with the seed paper's ``F`` and ``rho`` (its
Eq. (1), ``C = F + rho W B``),

    C_k = F + rho sum_q W(q) B_k(q),   W(q) >= 0,   sum_q W(q) = 1,

so the normalised signal ``z_k = (C_k - F) / rho`` is ``B W`` plus the camera's noise. The estimate is the
maximum a posteriori ``W`` under a Gaussian likelihood and independent Gaussian priors on the weights,
truncated to ``W >= 0``: the paper regularises the few-image case (its abstract); this form of the prior,
its weight and the solver are ours (``docs/methods/wexler.md`` lists which is which)::

    W = argmin_{W >= 0, 1'W = 1}  ||z - B W||^2 + sum_q lambda_q W(q)^2,

``lambda_q = lambda`` in the first pass; in the second, spatial coherence: a texel far from where the pixel's
neighbours draw their light is a priori unlikely, ``lambda_q = lambda (1 + coherence (d_q / s)^2)``, ``d_q``
its distance from the neighbours' median centre, ``s`` a cell of the coarsest grid.

The support is found coarse to fine over the whole monitor (the paper's footprints lie near the pixel; ours
may lie anywhere): the images' means over a ``G0 x G0`` grid of cells first; then at each finer grid the
children of the ``beam`` heaviest cells and one cell around them, down to single texels. Each fit is one
non-negative least-squares problem (the compiled NNLS of its Gram matrix, the sum held by a heavily
weighted row). The matte is each pixel's heaviest ``max_boxes`` texels as one-texel boxes
(:mod:`extract.boxes`). Names: ``K`` images, ``z`` normalised signal, ``W`` footprint, ``q`` texel, ``G``
cells per side of a level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envmatte.acquisition import plan as plan_mod
from envmatte.errors import AcquisitionError
from envmatte.registry import Parameter

from . import mask as mask_mod
from .matte import EnvironmentMatte
from .params import check_fraction, check_positive
from .solvers import nnls
from .stream import ambient_frames, stream_pixels

#: The frame family of the natural backdrops.
FAMILY = "natural"
#: Cells per side of the coarsest level of the support search (the whole monitor's cells, one fit).
G0 = 8
#: Weight of the row that holds ``sum W = 1`` in the NNLS (columns' norms are ~ sqrt(K) 0.2).
SUM_ROW = 1e3


def check_weight(name: str):
    """A check that a value is a number >= 0."""
    def check(value) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not value >= 0:
            msg = f"{name} must be a number >= 0, got {value!r}"
            raise ValueError(msg)
    return check


#: The registry entry's parameters (``extract.methods.WEXLER``); the paper's magnifying glass took 42 images.
PARAMETERS = (
    Parameter("images", 42, "natural backdrops shown (the paper's magnifying-glass sequence: 42)", "capture",
              check_positive("images")),
    Parameter("smooth", 0.003, "weight of the Gaussian prior on each texel's weight, a fraction of what one "
              "texel's signature weighs in the data term", check=check_fraction("smooth")),
    Parameter("coherence", 1.0, "spatial coherence: the prior's growth with the squared distance (in coarsest "
              "cells) from the neighbours' median source (0: one pass, none)", check=check_weight("coherence")),
    Parameter("beam", 12, "heaviest cells refined at each level of the coarse-to-fine support search",
              check=check_positive("beam")),
    Parameter("max_boxes", 32, "texels kept per pixel", check=check_positive("max_boxes")))


def natural_plan(n: int, seed: int = 0, images: int = 42):
    """The plan: the calibration frames, then ``images`` natural backdrops (:func:`acquisition.plan.make_natural_plan`)."""
    return plan_mod.make_natural_plan(n, images, seed)


def natural_frames(entries: list[dict]) -> np.ndarray:
    """Positions of the natural backdrops' frames.

    Raises
    ------
    AcquisitionError
        With fewer than two (one image cannot tell a mixture from its mean).
    """
    idx = np.array([i for i, e in enumerate(entries) if e.get("family") == FAMILY], dtype=np.int64)
    if len(idx) < 2:
        msg = f"method 'wexler' needs at least 2 natural backdrops (family '{FAMILY}'); the acquisition has {len(idx)}"
        raise AcquisitionError(msg)
    return idx


def edges(n: int, G: int) -> np.ndarray:
    """First texel of each of ``G`` cells along an axis, and ``n``: texel ``t`` lies in cell ``floor(t G / n)``."""
    return -(-(np.arange(G + 1) * n) // G)


@dataclass(frozen=True)
class Backgrounds:
    """The known backgrounds as the search reads them.

    Attributes
    ----------
    mean : (K,) float
        Each image's mean over the monitor (taken off ``z`` and every cell, :func:`levels`).
    levels : list of (G, S)
        :func:`levels`' grids, coarse to fine, the last one texels.
    n : int
    lam : float
        ``lambda``: ``smooth`` times ``K`` times the images' variance over the texels, so ``smooth`` is a
        fraction of what one texel's signature weighs in the data term.
    """

    mean: np.ndarray
    levels: list
    n: int
    lam: float


def backgrounds(entries: list[dict], idx: np.ndarray, n: int, smooth: float) -> Backgrounds:
    """The natural backdrops of frames ``idx`` (what the monitor showed: the frame entries name them)."""
    B = np.stack([np.asarray(plan_mod.image(entries[i], n), dtype=float) for i in idx])
    mean = B.mean(axis=(1, 2))
    B = B - mean[:, None, None]
    return Backgrounds(mean, levels(B), n, float(smooth) * len(idx) * float(np.mean(B**2)))


def levels(B: np.ndarray, G0: int = G0) -> list[tuple[int, np.ndarray]]:
    """The search's grids, coarse to fine: ``(G, S)`` with ``S`` ``(G * G, K)`` the centred images' cell means.

    ``B`` is ``(K, n, n)``, each image less its mean over the monitor: under ``sum W = 1`` the fit is the same,
    and the columns lose the component they all share (NNLS converges in fewer steps).
    """
    K, n, _ = B.shape
    out, G = [], min(G0, n)
    while True:
        e = edges(n, G)
        sums = np.add.reduceat(np.add.reduceat(B, e[:-1], axis=1), e[:-1], axis=2)  # (K, G, G)
        area = np.outer(np.diff(e), np.diff(e))
        out.append((G, (sums / area).reshape(K, G * G).T.copy()))
        if G == n:
            return out
        G = min(2 * G, n)


def children(cells: np.ndarray, G: int, G_next: int, n: int) -> np.ndarray:
    """Cells of the ``G_next`` grid under ``cells`` (flat indices of the ``G`` grid), and one cell around them."""
    e = edges(n, G)

    def spans(a):
        # the finer cells holding the cell's first and last texels, one more each way, clipped to the grid
        lo = np.maximum(e[a] * G_next // n - 1, 0)
        return lo, np.minimum((e[a + 1] - 1) * G_next // n + 1, G_next - 1) - lo + 1

    (r0, nr), (c0, nc) = spans(cells // G), spans(cells % G)
    step = np.arange(max(int(nr.max(initial=0)), int(nc.max(initial=0))))
    rows, cols = r0[:, None] + step, c0[:, None] + step
    inside = (step < nr[:, None])[:, :, None] & (step < nc[:, None])[:, None, :]
    return np.unique((rows[:, :, None] * G_next + cols[:, None, :])[inside])


def simplex_fit(A: np.ndarray, z: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, float]:
    """``argmin ||z - A W||^2 + sum lam W^2`` over ``W >= 0``, ``sum W = 1``, and its relative residual.

    Notes
    -----
    The MAP estimate of the module docstring: NNLS of ``[A; diag(sqrt(lam)); SUM_ROW 1'] W = [z; 0; SUM_ROW]``,
    then ``W / sum W`` (the heavy row leaves ``sum W`` within ~1e-6 of 1; the division makes it exact). Solved
    from its Gram matrix ``A'A + diag(lam) + SUM_ROW^2 11'`` by the compiled NNLS
    (:func:`extract.solvers.nnls.nnls_gram`): the prior makes the problem strictly convex, so its minimiser
    is unique and any active-set path reaches it (SciPy's NNLS of the stacked rows, the same minimiser, took
    three quarters of the extraction: docs/methods/wexler.md#run-time).
    """
    K, s = A.shape
    G = A.T @ A
    G[np.diag_indices(s)] += lam
    G += SUM_ROW**2
    g = A.T @ z + SUM_ROW**2
    W, zz = np.empty(s), float(z @ z)
    # every column allowed, up to all of them passive (the prior's rows give full rank), no warm start
    nnls.nnls_gram(G, g, zz + SUM_ROW**2, np.ones(s, np.bool_), W, s, s, 50 * s)
    total = W.sum()
    W = W / total if total > 0 else np.full(s, 1.0 / s)
    return W, float(np.linalg.norm(A @ W - z) / np.sqrt(zz)) if zz > 0 else 0.0


def search(z: np.ndarray, grids: list, n: int, beam: int, lam: float, start: int = 0, cells=None, centre=None,
           coherence: float = 0.0):
    """Coarse-to-fine support of one pixel: ``(texels, W, first residual, last residual)`` at the finest grid.

    From level ``start`` (its ``cells``; default the whole coarsest grid) down to texels. With ``centre`` (a
    ``(row, col)`` in texels), the prior of each cell grows with its centre's distance ``d`` from it:
    ``lam (1 + coherence (d / s)^2)``, ``s`` a cell of the coarsest grid.
    """
    cells = np.arange(grids[start][0] ** 2) if cells is None else cells
    scale = n / grids[0][0]
    first = None
    for i in range(start, len(grids)):
        G, S = grids[i]
        prior = lam
        if centre is not None:
            e = edges(n, G)
            mid = (e[:-1] + e[1:] - 1) / 2  # cell centres, in texels
            d2 = (mid[cells // G] - centre[0]) ** 2 + (mid[cells % G] - centre[1]) ** 2
            prior = lam * (1.0 + coherence * d2 / scale**2)
        W, res = simplex_fit(S[cells].T, z, prior)
        first = res if first is None else first
        if i == len(grids) - 1:
            return cells, W, first, res
        order = np.argsort(-W, kind="stable")
        kept = cells[order[:beam]][W[order[:beam]] > 0]
        cells = children(kept, G, grids[i + 1][0], n)


def centre(texels: np.ndarray, W: np.ndarray, n: int) -> np.ndarray:
    """``(row, col)`` the footprint's weight is centred on (texel centres)."""
    return np.array([W @ (texels // n), W @ (texels % n)]) / max(W.sum(), 1e-300)


def _pack(texels, W, R, n):
    """The ``R`` heaviest texels as one-texel boxes ``(R, 4)`` and their weights, summing to 1."""
    keep = np.argsort(-W, kind="stable")[:R]
    keep = keep[W[keep] > 0]
    t, w = texels[keep], W[keep] / W[keep].sum()
    index = np.full((R, 4), -1, np.int32)
    index[:len(t)] = np.stack([t // n, t // n + 1, t % n, t % n + 1], axis=1)
    weight = np.zeros(R, np.float32)
    weight[:len(t)] = w
    return index, weight


def first_batch(sig, idx, ambient, bg: Backgrounds, beam, R) -> dict:
    """Pass 1: every pixel's coarse-to-fine MAP footprint, equal priors on its weights."""
    black, solid, b = ambient
    P, C, _ = sig.shape
    out = {"box_index": np.full((P, C, R, 4), -1, np.int32), "box_weight": np.zeros((P, C, R), np.float32),
           "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool)}
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for p in np.flatnonzero(rho > 0):  # no light from the backdrop: W = 0
            z = (sig[p, ch, idx] - F[p]) / rho[p] - bg.mean
            texels, W, coarse, fine = search(z, bg.levels, bg.n, beam, bg.lam)
            out["box_index"][p, ch], out["box_weight"][p, ch] = _pack(texels, W, R, bg.n)
            out["residual"][p, ch] = coarse, fine
    return out


def _texels(index: np.ndarray, weight: np.ndarray, n: int):
    """A pixel's one-texel boxes ``(R, 4)`` as flat texels and weights, the used slots only."""
    used = (index[:, 0] >= 0) & (weight > 0)
    return index[used, 0] * n + index[used, 2], weight[used].astype(float)


def second_batch(sig, px, first: dict, idx, ambient, bg: Backgrounds, beam, R, coherence) -> dict:
    """Pass 2, spatial coherence: each pixel's search again from its own and its 8 neighbours' pass-1 texels
    (cells of a few texels), its prior centred on the neighbours' median source (module docstring).

    ``first``: pass 1's results over a window holding the batch's pixels and their neighbours
    (:func:`extract.stream.window`), ``px`` flat indices into its ``lookup``."""
    black, solid, b = ambient
    P, C, _ = sig.shape
    n, lookup = bg.n, first["lookup"]
    h, width = lookup.shape
    start = max(len(bg.levels) - 3, 0)
    G = bg.levels[start][0]
    out = {key: first[key][lookup.ravel()[px]].copy() for key in ("box_index", "box_weight", "residual", "capped")}
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for p in np.flatnonzero(rho > 0):
            y, x = divmod(int(px[p]), width)
            near = lookup[max(y - 1, 0):min(y + 2, h), max(x - 1, 0):min(x + 2, width)].ravel()
            near = near[(near >= 0) & (near != lookup[y, x])]
            found = [_texels(first["box_index"][j, ch], first["box_weight"][j, ch], n) for j in near]
            found = [(t, w) for t, w in found if len(t)]
            if not found:  # no lit neighbour: nothing to be coherent with
                continue
            m = np.median([centre(t, w, n) for t, w in found], axis=0)
            own, _ = _texels(out["box_index"][p, ch], out["box_weight"][p, ch], n)
            texels = np.concatenate([own, *(t for t, _ in found)])
            cells = np.unique((texels // n) * G // n * G + (texels % n) * G // n)
            z = (sig[p, ch, idx] - F[p]) / rho[p] - bg.mean
            texels, W, coarse, fine = search(z, bg.levels, n, beam, bg.lam, start, cells, m, coherence)
            out["box_index"][p, ch], out["box_weight"][p, ch] = _pack(texels, W, R, n)
            out["residual"][p, ch] = coarse, fine
    return out


def extract_natural(acq, fg: np.ndarray, *, beam: int, smooth: float, coherence: float, max_boxes: int,
                    progress: bool = True, workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Wexler et al.'s matte of the foreground pixels ``fg`` from the natural backdrops: pass 1, then (with
    ``coherence`` > 0) pass 2 (module docstring)."""
    n, R = int(acq.manifest["n"]), int(max_boxes)
    c = acq.shape[2]
    idx = natural_frames(acq.entries)
    bg = backgrounds(acq.entries, idx, n, smooth)
    ambient = ambient_frames(acq.entries)
    extra = {} if batch is None else {"batch": batch}
    # per-pixel SciPy NNLS holds the GIL: forked processes, not threads, use every core (both passes)
    second = None if coherence <= 0 else (
        lambda sig, p, first: second_batch(sig, p, first, idx, ambient, bg, beam, R, coherence))
    F, rho, px, parts = stream_pixels(acq, fg, lambda sig: first_batch(sig, idx, ambient, bg, beam, R),
                                      desc="extracting (wexler, pass 1)", progress=progress, workers=workers,
                                      processes=True, then=second, **extra)
    if not parts:
        parts = {"box_index": np.full((0, c, R, 4), -1, np.int32), "box_weight": np.zeros((0, c, R), np.float32)}
    meta = {"m": len(idx), "lambda": bg.lam, "coherence": float(coherence)}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
