"""``qian-coherent``: the paper's acquisition, recovered beyond the paper's heuristics.

The same frames as ``qian``; the recovery differs in four ways (issue 11):

1. **Candidates from the neighbourhood.** A first pass is the paper's method without its threshold
   (DGS per family, phase inference, every line kept). A pixel's candidate rows are the rows that pass
   found at it *and at its 8 neighbours* (neighbouring pixels see neighbouring rows: a row one pixel
   missed, its neighbours usually found), each with its ``k - 1`` siblings (the rows of the other phase
   regions that share its frequency: where the phase inference chose the wrong region, the right one is
   still a candidate).
2. **One fit across phase settings, in the row domain.** Eq. (1) for a row family reads
   ``C(t) - F = rho sum_r W_row(r) B(f_r, t, phi_p(r))`` with the pattern ``B`` known for every captured
   frame (Eq. (5)): one real linear system over all the axis's frames, every phase setting at once, so
   no setting's support can miss a frequency the others found and no phase inference (Eqs. (6)-(8))
   is needed. A free offset absorbs the error of ``F`` (a noisy black frame), fitted with the weights.
3. **Non-negative.** ``rho W >= 0`` is imposed in the fit itself (``scipy.optimize.nnls``).
4. **Support by what it explains, not by a fixed fraction.** Each weight the fit keeps must lower the
   residual by more than the Bayesian information criterion's price, ``sigma^2 log M``
   (``sigma^2`` the fit's residual variance, at least the camera noise's); the rest are dropped and
   the fit repeated on the survivors. No threshold ``T``.

The matte's line weights are the fitted ``rho W_row`` normalised to sum 1 (``rho`` is the solid frame's, as
for every method).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from envmatte.simulate import backdrops

from . import mask as mask_mod
from .frequency import empty_lines
from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels

AXES = ("row", "col")
SPREAD, SPREAD_WEIGHT, CAP, BIC = 1, 0.5, 0.8, 1.0


def line_patterns(fams: list) -> tuple[np.ndarray, np.ndarray]:
    """``(frame positions (M,), patterns (M, n))``: every frame of one axis's families and what each line showed."""
    idx = np.concatenate([f.index for f in fams])
    tab = np.concatenate([backdrops.frequency_table(f.n, f.k, f.phases_deg, f.omega, f.N, f.f_offset).T
                          for f in fams])
    return idx, tab


def candidate_rows(first: dict, px: np.ndarray, w: int, axis: str, channel: int, n: int, k: int,
                   cap: int) -> list[np.ndarray]:
    """Each pixel's candidate lines: every phase region's row of each frequency the first pass found at it or
    its neighbours, the frequencies ranked by the weight found for them there, at most ``cap`` rows."""
    lookup, index, weight = first["lookup"], first[f"{axis}_index"][:, channel], first[f"{axis}_weight"][:, channel]
    h, per = lookup.shape[0], n // k
    out = []
    for p in px:
        y, x = divmod(int(p), w)
        near = lookup[max(0, y - 1):y + 2, max(0, x - 1):x + 2].ravel()
        near = near[near >= 0]
        live = weight[near] > 0
        if not live.any():
            out.append(np.zeros(0, np.int64))
            continue
        score = np.bincount(index[near][live] % per, weight[near][live], minlength=per)
        if SPREAD:  # a frequency's neighbours too (DGS's group prior: the true one is often next to it)
            score = score + SPREAD_WEIGHT * sum(np.roll(score, s) for s in range(-SPREAD, SPREAD + 1) if s)
        top = np.argsort(-score)[:max(1, cap // k)]
        top = top[score[top] > 0]
        out.append(np.sort((top[None, :] + per * np.arange(k)[:, None]).ravel()))
    return out


def select(A: np.ndarray, y: np.ndarray, noise_var: float) -> tuple[np.ndarray, float]:
    """Non-negative fit of ``y ~ c + A v`` (``c`` free) whose every kept ``v_j`` pays for itself (BIC).

    Returns ``(v, relative residual)``.
    """
    M = len(y)
    ones = np.ones((M, 1))
    X = np.hstack([A, ones, -ones])
    coef, r = nnls(X, y, maxiter=50 * X.shape[1])
    v = coef[:A.shape[1]]
    live = v > 0
    var = max(noise_var, r**2 / max(M - live.sum() - 1, 1))
    # the residual a weight saves, to first order: its signal's energy
    saves = v**2 * np.einsum("mj,mj->j", A, A)
    keep = live & (saves > BIC * var * np.log(M))
    if keep.sum() < live.sum():
        v = np.zeros_like(v)
        if keep.any():
            sub = np.hstack([A[:, keep], ones, -ones])
            c2, r = nnls(sub, y, maxiter=50 * sub.shape[1])
            v[keep] = c2[:keep.sum()]
        else:
            r = np.linalg.norm(y - np.median(y))
    ny = np.linalg.norm(y)
    return v, (r / ny if ny > 0 else 0.0)


def solve_batch(sig, px, first, patterns, ambient, w, n, k, max_lines, noise) -> dict:
    """Line weights of a batch of pixels ``(P, c, frames)`` by the four steps of the module docstring."""
    black, solid, b = ambient
    P, C, _ = sig.shape
    out = empty_lines(P, C, max_lines)
    for ch in range(C):
        F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
        for a, axis in enumerate(AXES):
            idx, tab = patterns[axis]
            cands = candidate_rows(first, px, w, axis, ch, n, k, cap=max(4, int(CAP * len(idx))))
            for i in range(P):
                c = cands[i]
                if rho[i] <= 0 or not len(c):
                    continue
                y = sig[i, ch, idx] - F[i]
                level = F[i] + 0.5 * rho[i]
                v, res = select(tab[:, c], y, 0.0 if noise is None else float(noise.std(level)) ** 2)
                order = np.argsort(-v)[:max_lines]
                order = order[v[order] > 0]
                total = v[order].sum()
                if total > 0:
                    out[f"{axis}_index"][i, ch, :len(order)] = c[order]
                    out[f"{axis}_weight"][i, ch, :len(order)] = v[order] / total
                out["residual"][i, ch, a] = res
    return out


def extract_coherent(acq, fg: np.ndarray, first, *, max_lines: int, noise=None, progress: bool = True,
                     workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """``qian-coherent``'s matte from the first pass ``first`` (the paper's method at ``T = 0``)."""
    from .families import families

    fams = families(acq.entries)
    h, w, _ = acq.shape
    n, k = int(acq.manifest["n"]), fams["row"][0].k
    lookup = np.full((h, w), -1, np.int64)
    lookup.ravel()[first.pixels] = np.arange(len(first.pixels))
    prior = {"lookup": lookup, "row_index": first.row_index, "row_weight": first.row_weight,
             "col_index": first.col_index, "col_weight": first.col_weight}
    patterns = {axis: line_patterns(fams[axis]) for axis in AXES}
    ambient = ambient_frames(acq.entries)
    extra = {} if batch is None else {"batch": batch}
    F, rho, px, lines = stream_pixels(
        acq, fg, lambda sig, p: solve_batch(sig, p, prior, patterns, ambient, w, n, k, max_lines, noise),
        desc="extracting (qian-coherent)", progress=progress, workers=workers, with_pixels=True, **extra)
    lines = lines or empty_lines(0, acq.shape[2], max_lines)
    meta = {"k": k, "N": fams["row"][0].N, "M": [f.M for f in fams["row"]],
            "m": sum(f.M for fl in fams.values() for f in fl), "threshold": 0.0}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, **lines, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta)
