"""``qian-coherent``: the paper's acquisition, recovered beyond the paper's heuristics (issue 11).

The same frames as ``qian``. For a row family, Eq. (1) with the patterns of Eq. (5) reads

    C(t) - F = sum_r rho W_row(r) B(f_r, t, phi_p(r)),

one real linear system in the row marginal ``rho W_row >= 0`` over *all* the axis's frames, every phase
setting at once, with the pattern ``B`` known for every captured frame. It holds for any transport (the row
frames see only its row marginal), so the recovery does not need the frequency domain at all:

1. **Non-negative, in the row domain, jointly over phase settings.** Non-negative least squares
   (``scipy.optimize.nnls``) over every row of the monitor. The patterns share a positive mean, so a
   sparse non-negative solution is unique (Bruckstein, Elad & Zibulevsky 2008): non-negativity does what
   the group-sparse prior and the phase inference (Eqs. (6)-(8)) do in the paper, and no setting's support
   can miss a frequency another found. A free offset, fitted with the weights, absorbs the error of ``F``
   (a noisy black frame): the DC is fitted, not taken from one black and one solid frame.
2. **Support by what it explains, not by a fixed fraction.** Each weight kept must lower the residual by
   more than the extended Bayesian information criterion's price (Chen & Chen 2008, ``gamma = 1``),
   ``sigma^2 (log M + 2 log J)`` (``sigma^2`` the residual variance, at least the camera noise's; ``J``
   the candidate lines, every row of the monitor): the weights are chosen among ``J >> M`` candidates, and
   under camera noise the plain BIC's ``log M`` let the best-correlated of them fit noise, a haze of weight
   over far rows (noise 0.02, 128 x 128, n = 1024: W1 29 / 37 / 75 px on the sphere, goblet, pie pan, with
   EBIC 8.5 / 15 / 27 px, docs/methods/qian-coherent.md). The others are dropped and the fit repeated. No threshold.
3. **Spatial coherence.** Neighbouring pixels see neighbouring rows. Where a pixel's marginal lies farther
   (1-D Wasserstein, median over its 8 neighbours) than ``FAR_PX`` texels plus twice as far as the
   neighbours lie from each other, it is solved again on the union of their supports, widened by that
   spacing; the new solution replaces the old where it explains the frames about as well
   (a transport too spread for its ``M`` frames has many exact non-negative fits; the neighbours pick the
   one that continues the surface).

The matte's line weights are the fitted ``rho W_row`` normalised to sum 1 (``rho`` is the solid frame's,
as for every method).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from envmatte.acquisition import backdrops
from envmatte.acquisition import plan as plan_mod

from . import mask as mask_mod
from .frequency import empty_lines
from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels

AXES = ("row", "col")
#: A pixel whose marginal lies farther than this (texels) from most neighbours' is solved again on theirs.
FAR_PX = 5.0
#: The neighbours' solution replaces a pixel's where its relative residual is at most this much larger.
ACCEPT = 0.005
#: The extended BIC's ``gamma`` (0: the plain BIC): each weight's price is ``var (log M + 2 gamma log J)``.
GAMMA = 1.0


def line_patterns(fams: list, entries: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """``(frame positions (M,), patterns (M, n))``: every frame that shows one axis's lines and what each
    line showed: the axis's frequency families (Eq. (5)) and its calibration stripes and solid frame (they
    see the same marginal, and their coarse levels say where its weight lies)."""
    axis, n = fams[0].axis, fams[0].n
    idx = [np.concatenate([f.index for f in fams])]
    tab = [np.concatenate([backdrops.frequency_table(f.n, f.k, f.phases_deg, f.omega, f.N, f.f_offset).T
                           for f in fams])]
    extra = [i for i, e in enumerate(entries)
             if (e["family"] == "stripes" and e["axis"] == axis) or e["family"] == "solid"]
    if extra:
        idx.append(np.array(extra))
        tab.append(np.stack([np.broadcast_to(plan_mod.image(entries[i], n)[:, 0] if axis == "row"
                                             else plan_mod.image(entries[i], n)[0], (n,)) for i in extra]))
    return np.concatenate(idx), np.concatenate(tab)


def nnls_working_set(X: np.ndarray, y: np.ndarray, fixed=(), start: int | None = None, grow: int = 32):
    """``scipy.optimize.nnls(X, y)``, solved on a working set of columns grown until no column outside it
    could lower the residual (the KKT conditions of the whole problem): the same solution, far fewer columns.

    The set starts with ``fixed`` and the ``start`` (default ``M / 3``: about twice a sparse marginal's
    support; measured 2x faster than the whole problem at ``n = 1024``) columns most correlated with ``y``.
    """
    M, J = X.shape
    start = min(J, max(16, M // 3) if start is None else start)
    if J <= start + len(fixed):
        return nnls(X, y, maxiter=20 * J)
    ws = np.zeros(J, bool)
    ws[list(fixed)] = True
    ws[np.argsort(-(X.T @ (y - y.mean())))[:start]] = True
    scale = np.linalg.norm(X, axis=0)
    while True:
        cols = np.flatnonzero(ws)
        c, r = nnls(X[:, cols], y, maxiter=20 * len(cols))
        g = X.T @ (y - X[:, cols] @ c)
        g[ws] = -np.inf
        viol = np.flatnonzero(g > 1e-9 * scale * max(r, 1e-300))
        if not len(viol):
            coef = np.zeros(J)
            coef[cols] = c
            return coef, r
        ws[viol[np.argsort(-g[viol])[:grow]]] = True


def fit(A: np.ndarray, y: np.ndarray, noise_var: float = 0.0, cols: np.ndarray | None = None,
        gamma: float = GAMMA):
    """Non-negative ``y ~ c + A v`` (offset ``c`` free) on columns ``cols`` (default all), pruned by the
    extended BIC.

    Returns ``(v, relative residual)`` with ``v`` over every column of ``A``. A weight stays where it explains
    more than ``var (log M + 2 gamma log J)`` of the residual (the extended BIC, ``J`` the candidate columns;
    ``gamma = 0``: the plain BIC).
    """
    M = len(y)
    cols = np.arange(A.shape[1]) if cols is None else np.asarray(cols)
    ones = np.ones((M, 1))

    def solve(c):
        X = np.hstack([A[:, c], ones, -ones])
        coef, r = nnls_working_set(X, y, fixed=[len(c), len(c) + 1])
        return coef[:len(c)], r

    v_c, r = solve(cols)
    live = v_c > 0
    var = max(noise_var, r**2 / max(M - live.sum() - 1, 1))
    saves = v_c**2 * np.einsum("mj,mj->j", A[:, cols], A[:, cols])  # to first order, what each weight explains
    keep = live & (saves > var * (np.log(M) + 2 * gamma * np.log(len(cols))))
    if keep.sum() < live.sum():
        v_c = np.zeros(len(cols))
        if keep.any():
            v_c[keep], r = solve(cols[keep])
        else:
            r = np.linalg.norm(y - np.median(y))
    v = np.zeros(A.shape[1])
    v[cols] = v_c
    ny = np.linalg.norm(y)
    return v, (r / ny if ny > 0 else 0.0)


def _lines(v: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(-v)[:L]
    order = order[v[order] > 0]
    return order, v[order] / max(v[order].sum(), 1e-300)


def first_batch(sig, patterns, ambient, max_lines, noise, gamma: float = GAMMA) -> dict:
    """Steps 1-2 for a batch of pixels ``(P, c, frames)``: each axis's marginal on its own."""
    black, solid, b = ambient
    P, C, _ = sig.shape
    out = empty_lines(P, C, max_lines)
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for a, axis in enumerate(AXES):
            idx, tab = patterns[axis]
            for i in np.flatnonzero(rho > 0):
                var = 0.0 if noise is None else float(noise.std(F[i] + 0.5 * rho[i], rho[i])) ** 2
                v, res = fit(tab, sig[i, ch, idx] - F[i], var, gamma=gamma)
                order, wts = _lines(v, max_lines)
                out[f"{axis}_index"][i, ch, :len(order)], out[f"{axis}_weight"][i, ch, :len(order)] = order, wts
                out["residual"][i, ch, a] = res
    return out


def _dense(index, weight, n):
    d = np.zeros((len(index), n))
    np.add.at(d, (np.repeat(np.arange(len(index)), index.shape[1]), np.maximum(index, 0).ravel()), weight.ravel())
    return d


def second_batch(sig, px, first, patterns, ambient, w, n, max_lines, noise, gamma: float = GAMMA) -> dict:
    """Step 3: pixels at odds with most of their neighbours solved again on the neighbours' supports."""
    black, solid, b = ambient
    lookup = first["lookup"]
    P, C, _ = sig.shape
    rows = lookup.ravel()[px]
    out = {key: first[key][rows].copy() for key in ("row_index", "row_weight", "col_index", "col_weight",
                                                      "residual")}
    out["capped"] = np.zeros((P, C, 2), bool)
    out["resolved"] = np.zeros((P, C, 2), bool)
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for a, axis in enumerate(AXES):
            idx, tab = patterns[axis]
            index, weight = first[f"{axis}_index"][:, ch], first[f"{axis}_weight"][:, ch]
            for i in np.flatnonzero(rho > 0):
                y, x = divmod(int(px[i]), w)
                near = lookup[max(0, y - 1):y + 2, max(0, x - 1):x + 2].ravel()
                near = near[(near >= 0) & (near != rows[i])]
                near = near[weight[near].sum(1) > 0]
                if len(near) < 3:
                    continue
                D = np.cumsum(_dense(index[near], weight[near], n), axis=1)
                own = np.cumsum(_dense(index[rows[i]][None], weight[rows[i]][None], n), axis=1)
                # neighbours differ by the local magnification: at odds means farther than they are apart
                apart = np.abs(D[:, None] - D[None]).sum(axis=2)[np.triu_indices(len(near), 1)]
                scale = float(np.median(apart))
                if np.median(np.abs(D - own).sum(axis=1)) <= 2 * scale + FAR_PX:
                    continue
                reach = int(np.ceil(scale)) + 1  # the neighbours' rows, and as far around them as they spread
                found = np.unique(index[near][weight[near] > 0])
                support = np.unique(np.clip(found[:, None] + np.arange(-reach, reach + 1), 0, n - 1))
                var = 0.0 if noise is None else float(noise.std(F[i] + 0.5 * rho[i], rho[i])) ** 2
                v, res = fit(tab, sig[i, ch, idx] - F[i], var, cols=support, gamma=gamma)
                if res <= first["residual"][rows[i], ch, a] + ACCEPT:
                    order, wts = _lines(v, max_lines)
                    out[f"{axis}_index"][i, ch] = 0
                    out[f"{axis}_weight"][i, ch] = 0
                    out[f"{axis}_index"][i, ch, :len(order)], out[f"{axis}_weight"][i, ch, :len(order)] = order, wts
                    out["residual"][i, ch, a] = res
                    out["resolved"][i, ch, a] = True
    return out


def extract_coherent(acq, fg: np.ndarray, *, max_lines: int, noise=None, progress: bool = True,
                     workers: int | None = None, batch: int | None = None, gamma: float = GAMMA) -> EnvironmentMatte:
    """``qian-coherent``'s matte (module docstring): two passes over the foreground pixels; ``gamma``: the
    extended BIC's (:func:`fit`)."""
    from .families import families

    fams = families(acq.entries)
    h, w, c = acq.shape
    n, k = int(acq.manifest["n"]), fams["row"][0].k
    patterns = {axis: line_patterns(fams[axis], acq.entries) for axis in AXES}
    ambient = ambient_frames(acq.entries)
    extra = {} if batch is None else {"batch": batch}
    # per-pixel SciPy NNLS holds the GIL: forked processes, not threads, use every core (both passes)
    F, rho, px, lines = stream_pixels(
        acq, fg, lambda sig: first_batch(sig, patterns, ambient, max_lines, noise, gamma),
        desc="extracting (qian-coherent, pass 1)", progress=progress, workers=workers, processes=True, **extra)
    lines = lines or empty_lines(0, c, max_lines)
    lookup = np.full((h, w), -1, np.int64)
    lookup.ravel()[px] = np.arange(len(px))
    first = {**lines, "lookup": lookup}
    _, _, px2, lines2 = stream_pixels(
        acq, fg, lambda sig, p: second_batch(sig, p, first, patterns, ambient, w, n, max_lines, noise, gamma),
        desc="extracting (qian-coherent, pass 2)", progress=progress, workers=workers, with_pixels=True,
        processes=True, **extra)
    resolved = lines2.pop("resolved") if lines2 else np.zeros((0, c, 2), bool)
    lines = lines2 or lines
    meta = {"k": k, "N": fams["row"][0].N, "M": [f.M for f in fams["row"]],
            "m": sum(f.M for fl in fams.values() for f in fl), "threshold": 0.0, "ebic_gamma": float(gamma),
            "resolved_fraction": float(resolved.any(axis=(1, 2)).mean()) if len(resolved) else 0.0}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, **lines, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta)
