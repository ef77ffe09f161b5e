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

from envmatte.acquisition import backdrops
from envmatte.acquisition import plan as plan_mod

from . import marginals
from . import mask as mask_mod
from .frequency import empty_lines
from .matte import EnvironmentMatte
from .solvers import nnls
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


def gram(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`fit` needs of the patterns ``A`` ``(M, J)``, computed once per axis: the centred patterns,
    their Gram matrix (:func:`extract.solvers.nnls.centred`) and each column's squared norm."""
    Ac, G, _ = nnls.centred(A)
    return Ac, G, np.einsum("mj,mj->j", A, A)


def fit(A: np.ndarray, y: np.ndarray, noise_var: float = 0.0, cols: np.ndarray | None = None,
        gamma: float = GAMMA, prepared=None, g: np.ndarray | None = None):
    """Non-negative ``y ~ c + A v`` (offset ``c`` free) on columns ``cols`` (default all), pruned by the
    extended BIC.

    Returns ``(v, relative residual)`` with ``v`` over every column of ``A``. A weight stays where it explains
    more than ``var (log M + 2 gamma log J)`` of the residual (the extended BIC, ``J`` the candidate columns;
    ``gamma = 0``: the plain BIC). ``prepared``: :func:`gram` of ``A`` (computed here if not given); ``g``:
    the centred patterns times ``y`` (:func:`first_batch` computes a batch's at once).
    """
    M, J = A.shape
    Ac, G, colsq = gram(A) if prepared is None else prepared
    yc = y - y.mean()
    g = Ac.T @ yc if g is None else g
    yy = float(yc @ yc)
    allowed = np.ones(J, bool) if cols is None else np.isin(np.arange(J), cols)
    n_cols = int(allowed.sum())

    def solve(allow):
        v = np.zeros(J)
        nnls.nnls_gram(G, g, yy, allow, v, M + 2, max(16, M // 3), 3 * J + 10)
        nz = np.flatnonzero(v)
        return v, float(np.linalg.norm(yc - Ac[:, nz] @ v[nz]))

    v, r = solve(allowed)
    live = v > 0
    var = max(noise_var, r**2 / max(M - live.sum() - 1, 1))
    saves = v**2 * colsq  # to first order, what each weight explains
    keep = live & (saves > var * (np.log(M) + 2 * gamma * np.log(n_cols)))
    if keep.sum() < live.sum():
        if keep.any():
            v, r = solve(keep)
        else:
            v, r = np.zeros(J), float(np.linalg.norm(y - np.median(y)))
    ny = np.linalg.norm(y)
    return v, (r / ny if ny > 0 else 0.0)


def _prepared(pattern: tuple) -> tuple:
    """``(frame positions, patterns, gram(patterns))`` from :func:`line_patterns`' pair (or a prepared triple)."""
    return pattern if len(pattern) == 3 else (*pattern, gram(pattern[1]))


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
            idx, tab, prep = _prepared(patterns[axis])
            live = np.flatnonzero(rho > 0)
            Y = sig[live][:, ch][:, idx] - F[live, None]
            gs = Y @ prep[0]  # each pixel's A_c^T y in one product (A_c's columns sum to 0: no centring of y)
            for row, i in enumerate(live):
                var = 0.0 if noise is None else float(noise.std(F[i] + 0.5 * rho[i], rho[i])) ** 2
                v, res = fit(tab, Y[row], var, gamma=gamma, prepared=prep, g=gs[row])
                order, wts = _lines(v, max_lines)
                out[f"{axis}_index"][i, ch, :len(order)], out[f"{axis}_weight"][i, ch, :len(order)] = order, wts
                out["residual"][i, ch, a] = res
    return out


def second_batch(sig, px, first, patterns, ambient, n, max_lines, noise, gamma: float = GAMMA) -> dict:
    """Step 3: pixels at odds with most of their neighbours solved again on the neighbours' supports.

    ``first``: the first pass's results over a window holding the batch's pixels and their neighbours
    (:func:`extract.stream.window`), ``px`` flat indices into its ``lookup``."""
    black, solid, b = ambient
    lookup = first["lookup"]
    w = lookup.shape[1]
    P, C, _ = sig.shape
    rows = lookup.ravel()[px]
    out = {key: first[key][rows].copy() for key in ("row_index", "row_weight", "col_index", "col_weight",
                                                      "residual")}
    out["capped"] = np.zeros((P, C, 2), bool)
    out["resolved"] = np.zeros((P, C, 2), bool)
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for a, axis in enumerate(AXES):
            idx, tab, prep = _prepared(patterns[axis])
            index, weight = first[f"{axis}_index"][:, ch], first[f"{axis}_weight"][:, ch]
            live = np.flatnonzero(rho > 0)
            # neighbours differ by the local magnification: at odds means farther than they are apart
            own, apart, _ = marginals.neighbour_spread(px[live].astype(np.int64), rows[live], lookup, index,
                                                       weight, n)
            for i, scale in zip(live[own > 2 * apart + FAR_PX], apart[own > 2 * apart + FAR_PX], strict=True):
                y, x = divmod(int(px[i]), w)
                near = lookup[max(0, y - 1):y + 2, max(0, x - 1):x + 2].ravel()
                near = near[(near >= 0) & (near != rows[i])]
                near = near[weight[near].sum(1) > 0]
                reach = int(np.ceil(scale)) + 1  # the neighbours' rows, and as far around them as they spread
                found = np.unique(index[near][weight[near] > 0])
                support = np.unique(np.clip(found[:, None] + np.arange(-reach, reach + 1), 0, n - 1))
                var = 0.0 if noise is None else float(noise.std(F[i] + 0.5 * rho[i], rho[i])) ** 2
                v, res = fit(tab, sig[i, ch, idx] - F[i], var, cols=support, gamma=gamma, prepared=prep)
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
    c = acq.shape[2]
    n, k = int(acq.manifest["n"]), fams["row"][0].k
    patterns = {axis: _prepared(line_patterns(fams[axis], acq.entries)) for axis in AXES}
    ambient = ambient_frames(acq.entries)
    extra = {} if batch is None else {"batch": batch}
    # the per-pixel Python around the compiled NNLS holds the GIL: forked processes, not threads, use every
    # core (both passes)
    F, rho, px, lines = stream_pixels(
        acq, fg, lambda sig: first_batch(sig, patterns, ambient, max_lines, noise, gamma),
        desc="extracting (qian-coherent, pass 1)", progress=progress, workers=workers, processes=True,
        then=lambda sig, p, first: second_batch(sig, p, first, patterns, ambient, n, max_lines, noise, gamma),
        **extra)
    resolved = lines.pop("resolved") if lines else np.zeros((0, c, 2), bool)
    lines = lines or empty_lines(0, c, max_lines)
    meta = {"k": k, "N": fams["row"][0].N, "M": [f.M for f in fams["row"]],
            "m": sum(f.M for fl in fams.values() for f in fl), "threshold": 0.0, "ebic_gamma": float(gamma),
            "resolved_fraction": float(resolved.any(axis=(1, 2)).mean()) if len(resolved) else 0.0}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, **lines, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta)
