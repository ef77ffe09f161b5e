"""``qian-diagonal``: the paper's future work (Section 6), diagonal frequency backdrops for non-separable pixels.

Row and column weights come from the row and column families exactly as ``qian`` recovers them (any
solver of :mod:`extract.solvers`). Where they are ambiguous (:func:`extract.separability.ambiguous`: the
rows and the columns both split into separate groups, so Eq. (4)'s product adds cross terms), the
candidate texels are the cross product of the row and column supports, and their weights are fitted to
every frequency frame of the pixel (rows, columns, diagonals ``r + c``, anti-diagonals ``r - c + n - 1``)
by non-negative least squares (``scipy.optimize.nnls``): a cross term lights a diagonal line that a real
pair does not, so the diagonal frames tell them apart. Such pixels' mattes are single-texel boxes
(:mod:`extract.boxes`); every other pixel keeps its row and column weights (the fast path).

Choices: supports are the lines of weight at least ``REL`` of the pixel's largest, at most
``max_candidates`` texels (the strongest rows and columns first); the fit is in units of ``(C - F) /
rho`` (``F`` and ``rho`` from the black and solid frames, as ``qian``), its weights renormalised to sum
to one, the ``max_boxes`` largest kept; a refit replaces the product only where the Bayesian information
criterion prefers it (:func:`fit_texels`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from envmatte.errors import AcquisitionError
from envmatte.simulate import plan as plan_mod
from envmatte.simulate.backdrops import DEFAULT_O
from envmatte.simulate.phases import CANDIDATES
from envmatte.simulate.plan import make_plan

from .separability import REL, ambiguous
from .stream import stream_pixels

DIAGONAL_AXES = {"diag": ("diag",), "anti": ("anti",), "both": ("diag", "anti")}


def diagonal_plan(n: int, seed: int = 0, k: int = 2, sigma: float = 0.1, o: int = DEFAULT_O,
                  phase_candidates: int = CANDIDATES, diagonals: str = "diag"):
    """``qian``'s plan plus the diagonal families ``diagonals`` names (:func:`simulate.plan.make_plan`)."""
    return make_plan(n, k, sigma, seed=seed, o=o, phase_candidates=phase_candidates,
                     diagonals=DIAGONAL_AXES[diagonals])


def check_base(v):
    if v not in ("qian", "qian-coherent"):
        raise ValueError(f"base must be 'qian' or 'qian-coherent', got {v!r}")


def check_axes(v):
    if v not in DIAGONAL_AXES:
        raise ValueError(f"diagonals must be one of {sorted(DIAGONAL_AXES)}, got {v!r}")


#: Axes whose frames the fit uses, and the line a texel ``(r, c)`` lies on for each (``n`` the monitor's).
LINES = {"row": lambda r, c, n: r, "col": lambda r, c, n: c, "diag": lambda r, c, n: r + c,
         "anti": lambda r, c, n: r - c + n - 1}


def frame_profiles(entries: list[dict], n: int):
    """Every frequency frame: ``(frame positions, axes, profiles)``, a profile over the axis's lines."""
    idx = [i for i, e in enumerate(entries) if e.get("family") == "frequency"]
    axes = [entries[i]["axis"] for i in idx]
    if not {"diag", "anti"} & set(axes):
        msg = ("method 'qian-diagonal' needs diagonal frequency families (axis 'diag' or 'anti'); simulate with "
               "--method qian-diagonal")
        raise AcquisitionError(msg)
    return np.array(idx), axes, [plan_mod.profile(entries[i], n)[1] for i in idx]


def design(rows: np.ndarray, cols: np.ndarray, axes, profiles, n: int) -> np.ndarray:
    """``A[j, t]``: frame ``j``'s pattern at candidate texel ``t`` (``rows[t]``, ``cols[t]``)."""
    A = np.empty((len(axes), len(rows)))
    for j, (axis, prof) in enumerate(zip(axes, profiles, strict=True)):
        A[j] = np.asarray(prof)[LINES[axis](rows, cols, n)]
    return A


def _support(index, weight, rel, most):
    w = np.where(index >= 0, weight, 0.0)
    keep = np.flatnonzero(w >= rel * w.max()) if w.max() > 0 else np.zeros(0, int)
    keep = keep[np.argsort(-w[keep])][:most]
    return index[keep].astype(np.int64)


def _bic(rss: float, frames: int, params: int) -> float:
    return frames * np.log(max(rss, 1e-300) / frames) + params * np.log(frames)


def fit_texels(y, ri, rw, ci, cw, axes, profiles, n, max_candidates, rel=REL):
    """One pixel's texel weights over its candidates: ``(rows, cols, weights, refit)``, weights summing to one.

    The refit is kept only where it explains the frames better than the product of the row and column
    weights by the Bayesian information criterion (its non-zeros against the product's rows plus columns):
    the product is a point of the same candidate set, so the refit always fits at least as well, and with
    hundreds of candidates against a few hundred frames it also fits the noise.
    """
    side = max(1, int(np.sqrt(max_candidates)))
    rows, cols = _support(ri, rw, rel, side), _support(ci, cw, rel, side)
    R, C = np.meshgrid(rows, cols, indexing="ij")
    R, C = R.ravel(), C.ravel()
    A = design(R, C, axes, profiles, n)
    w, rnorm = nnls(A, y, maxiter=50 * max(1, len(R)))
    wr = dict(zip(ri.tolist(), rw.tolist()))
    wc = dict(zip(ci.tolist(), cw.tolist()))
    prod = np.array([wr.get(int(r), 0.0) * wc.get(int(c), 0.0) for r, c in zip(R, C)])
    prod *= 1.0 / max(prod.sum(), 1e-300)
    refit = _bic(rnorm**2, len(y), int((w > 0).sum())) < _bic(float(((A @ prod - y) ** 2).sum()), len(y),
                                                              len(rows) + len(cols))
    w = w if refit else prod
    s = w.sum()
    return R, C, (w / s if s > 0 else w), refit


def extract_diagonal(acq, fg: np.ndarray, base, *, max_candidates: int, max_boxes: int, progress: bool = True,
                     workers: int | None = None, batch: int | None = None):
    """``base`` (the row-and-column matte of ``fg``), refitted on its ambiguous pixels (module docstring)."""
    n = int(acq.manifest["n"])
    idx, axes, profiles = frame_profiles(acq.entries, n)
    amb = ambiguous(base)
    where = {int(p): i for i, p in enumerate(base.pixels)}
    c = base.F.shape[2]
    R = int(max_boxes)
    F, rho = base.F.reshape(-1, c), base.rho.reshape(-1, c)

    def solve(sig, px):
        P = len(px)
        out = {"box_index": np.full((P, c, R, 4), -1, np.int32), "box_weight": np.zeros((P, c, R), np.float32),
               "refit": np.zeros((P, c), bool)}
        for b, p in enumerate(px):
            i = where[int(p)]
            for ch in range(c):
                if not amb[i, ch] or rho[p, ch] <= 0:
                    continue
                y = (sig[b, ch, idx] - F[p, ch]) / rho[p, ch]
                r, cc, w, refit = fit_texels(y, base.row_index[i, ch], base.row_weight[i, ch],
                                             base.col_index[i, ch], base.col_weight[i, ch], axes, profiles, n,
                                             max_candidates)
                out["refit"][b, ch] = refit
                if not refit:
                    continue  # the product explains the frames: the lines stay
                top = np.argsort(-w)[:R]
                top = top[w[top] > 0]
                out["box_index"][b, ch, :len(top)] = np.stack([r[top], r[top] + 1, cc[top], cc[top] + 1], axis=1)
                out["box_weight"][b, ch, :len(top)] = w[top] / max(w[top].sum(), 1e-300)
        return out

    h, w, _ = acq.shape
    refit = np.zeros(h * w, bool)
    refit[base.pixels[amb.any(axis=1)]] = True
    extra = {} if batch is None else {"batch": batch}
    _, _, px, parts = stream_pixels(acq, refit.reshape(h, w), solve, desc="refitting (qian-diagonal)",
                                    progress=progress, workers=workers, with_pixels=True, processes=True, **extra)
    P = len(base.pixels)
    box_index = np.full((P, c, R, 4), -1, np.int32)
    box_weight = np.zeros((P, c, R), np.float32)
    rows = np.array([where[int(p)] for p in px], dtype=np.int64)
    refit = np.zeros_like(amb)
    if len(rows):
        box_index[rows], box_weight[rows], refit[rows] = parts["box_index"], parts["box_weight"], parts["refit"]
    # a refitted pixel's transport is its boxes alone: its lines would add the cross terms back
    row_weight, col_weight = base.row_weight.copy(), base.col_weight.copy()
    row_weight[refit], col_weight[refit] = 0.0, 0.0
    meta = dict(base.meta, ambiguous=float(amb.mean()) if amb.size else 0.0,
                refit=float(refit.mean()) if refit.size else 0.0, m=len(idx))
    return type(base)(mask=base.mask, F=base.F, rho=base.rho, pixels=base.pixels, row_index=base.row_index,
                      row_weight=row_weight, col_index=base.col_index, col_weight=col_weight,
                      residual=base.residual, capped=base.capped, box_index=box_index, box_weight=box_weight,
                      n=base.n, channels=base.channels, meta=meta)
