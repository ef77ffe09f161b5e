"""``qian-diagonal``: the paper's future work (Section 6), diagonal frequency backdrops for non-separable pixels.

Row and column weights come from the row and column families exactly as ``qian`` (or ``qian-coherent``)
recovers them. Their product (Eq. (4)) is then reshaped by the diagonal frames, which see the lines
``r + c`` (and/or the anti-diagonals ``r - c + n - 1``) that rows and columns cannot:

- ``refit = "cells"`` (the default): every pixel's product is cut into ``q x q`` cells (``cells``
  segments of equal weight per axis, :mod:`extract.cells`), and weight moves between cells, the marginals
  kept, where the Bayesian information criterion prefers it. A tilted footprint loses its box's empty
  corners, two regions their cross terms (their lines fall in different segments), and within each cell
  the product's averaging of the paths stays.
- ``refit = "texels"`` (the first version): on the ambiguous pixels (:func:`extract.separability.ambiguous`:
  the rows and the columns both split into separate groups) the candidate texels are the cross product of
  the row and column supports, fitted to every frequency frame (rows, columns, diagonals) by non-negative
  least squares (``scipy.optimize.nnls``); such pixels' mattes are single-texel boxes (:mod:`extract.boxes`).
  The other pixels get cells as above.

Measured (docs/methods/qian-diagonal.md): cells everywhere beat texels on the ambiguous pixels on three of four scenes
(the texel fit reproduces a 64-path capture's sampling noise, which the truth renders do not have), and
equal them on the fourth within 2.5%.

Choices (texels): supports are the lines of weight at least ``REL`` of the pixel's largest, at most
``max_candidates`` texels (the strongest rows and columns first); the fit is in units of ``(C - F) /
rho`` (``F`` and ``rho`` from the black and solid frames, as ``qian``), its weights renormalised to sum
to one, the ``max_boxes`` largest kept; a refit replaces the product only where the Bayesian information
criterion prefers it (:func:`fit_texels`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from envmatte.acquisition import backdrops
from envmatte.acquisition.backdrops import DEFAULT_O
from envmatte.acquisition.phases import CANDIDATES
from envmatte.acquisition.plan import make_plan
from envmatte.errors import AcquisitionError

from .cells import CELLS, frame_tables, pixel_cells
from .separability import REL, ambiguous
from .stream import stream_pixels

DIAGONAL_AXES = {"diag": ("diag",), "anti": ("anti",), "both": ("diag", "anti")}


def diagonal_plan(n: int, seed: int = 0, k: int = 2, sigma: float = 0.1, o: int = DEFAULT_O,
                  phase_candidates: int = CANDIDATES, diagonals: str = "diag"):
    """``qian``'s plan plus the diagonal families ``diagonals`` names (:func:`acquisition.plan.make_plan`)."""
    return make_plan(n, k, sigma, seed=seed, o=o, phase_candidates=phase_candidates,
                     diagonals=DIAGONAL_AXES[diagonals])


def check_refit(v):
    if v not in ("cells", "texels"):
        raise ValueError(f"refit must be 'cells' or 'texels', got {v!r}")


def check_axes(v):
    if v not in DIAGONAL_AXES:
        raise ValueError(f"diagonals must be one of {sorted(DIAGONAL_AXES)}, got {v!r}")


#: Axes whose frames the fit uses, and the line a texel ``(r, c)`` lies on for each (``n`` the monitor's).
LINES = {"row": lambda r, c, n: r, "col": lambda r, c, n: c, "diag": lambda r, c, n: r + c,
         "anti": lambda r, c, n: r - c + n - 1}


def frame_profiles(entries: list[dict], n: int, only: tuple[str, ...] | None = None):
    """Every frequency frame: ``(frame positions, axes, profiles)``, a profile over the axis's lines (None for
    the frames of an axis not in ``only``, when given: the cells' refit reads the diagonal frames alone)."""
    idx = [i for i, e in enumerate(entries) if e.get("family") == "frequency"]
    axes = [entries[i]["axis"] for i in idx]
    if not {"diag", "anti"} & set(axes):
        msg = ("method 'qian-diagonal' needs diagonal frequency families (axis 'diag' or 'anti'); simulate with "
               "--method qian-diagonal")
        raise AcquisitionError(msg)
    if only is None:
        return np.array(idx), axes, _profiles([entries[i] for i in idx], n)
    some = [j for j, a in enumerate(axes) if a in only]
    profiles = [None] * len(idx)
    for j, prof in zip(some, _profiles([entries[idx[j]] for j in some], n), strict=True):
        profiles[j] = prof
    return np.array(idx), axes, profiles


def _profiles(freq: list[dict], n: int) -> list[np.ndarray]:
    """Each frequency frame's profile over its axis's lines (:func:`acquisition.plan.profile`'s), the frames of
    one family (axis, ``k``, phase setting, ``N``) in one :func:`backdrops.frequency_table` call: frame by
    frame it was a fifth of ``qian-diagonal``'s refit at ``n = 1024``."""
    groups: dict = {}
    for pos, e in enumerate(freq):
        key = (e["axis"], int(e.get("n", n)) if e["axis"] in ("diag", "anti") else n, e["k"],
               tuple(e["phases_deg"]), e["N"], e.get("f_offset", backdrops.F_OFFSET))
        groups.setdefault(key, []).append(pos)
    out: list = [None] * len(freq)
    for (axis, lines, k, phases, N, f_offset), where in groups.items():
        table = backdrops.frequency_table(lines, k, list(phases), [freq[p]["t"] for p in where], N, f_offset)
        for col, p in enumerate(where):
            out[p] = table[:2 * n - 1, col] if axis in ("diag", "anti") else table[:, col]
    return out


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
    wr = dict(zip(ri.tolist(), rw.tolist(), strict=True))
    wc = dict(zip(ci.tolist(), cw.tolist(), strict=True))
    prod = np.array([wr.get(int(r), 0.0) * wc.get(int(c), 0.0) for r, c in zip(R, C, strict=True)])
    prod *= 1.0 / max(prod.sum(), 1e-300)
    refit = _bic(rnorm**2, len(y), int((w > 0).sum())) < _bic(float(((A @ prod - y) ** 2).sum()), len(y),
                                                              len(rows) + len(cols))
    w = w if refit else prod
    s = w.sum()
    return R, C, (w / s if s > 0 else w), refit


def extract_diagonal(acq, fg: np.ndarray, base, *, max_candidates: int, max_boxes: int, cells: int = CELLS,
                     refit: str = "cells", progress: bool = True, workers: int | None = None,
                     batch: int | None = None):
    """``base`` (the row-and-column matte of ``fg``) with its products cut into ``cells`` segments per axis
    (``cells = 1``: products as they are); ``refit = "texels"`` refits the ambiguous pixels on texels
    instead (module docstring)."""
    check_refit(refit)
    n = int(acq.manifest["n"])
    idx, axes, profiles = frame_profiles(acq.entries, n, None if refit == "texels" else ("diag", "anti"))
    diag = [j for j, a in enumerate(axes) if a in ("diag", "anti")]
    tables = frame_tables([axes[j] for j in diag], [profiles[j] for j in diag])
    amb = ambiguous(base)
    texels = amb if refit == "texels" else np.zeros_like(amb)
    where = {int(p): i for i, p in enumerate(base.pixels)}
    c, L, q = base.F.shape[2], base.row_index.shape[-1], int(cells) if cells > 1 else 0
    R = int(max_boxes)
    F, rho = base.F.reshape(-1, c), base.rho.reshape(-1, c)

    def solve(sig, px):
        P = len(px)
        out = {"box_index": np.full((P, c, R, 4), -1, np.int32), "box_weight": np.zeros((P, c, R), np.float32),
               "refit": np.zeros((P, c), bool), "row_cell": np.full((P, c, L), -1, np.int8),
               "col_cell": np.full((P, c, L), -1, np.int8), "cell_ratio": np.ones((P, c, q, q), np.float32)}
        for b, p in enumerate(px):
            i = where[int(p)]
            for ch in range(c):
                if rho[p, ch] <= 0:
                    continue
                y = (sig[b, ch, idx] - F[p, ch]) / rho[p, ch]
                if not texels[i, ch]:
                    if q:
                        rl, cl, ratio, used = pixel_cells(y[diag], base.row_index[i, ch], base.row_weight[i, ch],
                                                          base.col_index[i, ch], base.col_weight[i, ch], q, tables, n)
                        if used:
                            out["row_cell"][b, ch], out["col_cell"][b, ch], out["cell_ratio"][b, ch] = rl, cl, ratio
                    continue
                r, cc, w, kept = fit_texels(y, base.row_index[i, ch], base.row_weight[i, ch],
                                            base.col_index[i, ch], base.col_weight[i, ch], axes, profiles, n,
                                            max_candidates)
                out["refit"][b, ch] = kept
                if not kept:
                    continue  # the product explains the frames: the lines stay
                top = np.argsort(-w)[:R]
                top = top[w[top] > 0]
                out["box_index"][b, ch, :len(top)] = np.stack([r[top], r[top] + 1, cc[top], cc[top] + 1], axis=1)
                out["box_weight"][b, ch, :len(top)] = w[top] / max(w[top].sum(), 1e-300)
        return out

    h, w, _ = acq.shape
    todo = np.zeros(h * w, bool)
    # every pixel when cutting cells (any pixel may be tilted), else only those refitted on texels
    todo[base.pixels[texels.any(axis=1) | bool(q)]] = True
    extra = {} if batch is None else {"batch": batch}
    _, _, px, parts = stream_pixels(acq, todo.reshape(h, w), solve, desc="refitting (qian-diagonal)",
                                    progress=progress, workers=workers, with_pixels=True, processes=True, **extra)
    P = len(base.pixels)
    box_index = np.full((P, c, R, 4), -1, np.int32)
    box_weight = np.zeros((P, c, R), np.float32)
    rows = np.array([where[int(p)] for p in px], dtype=np.int64)
    refitted = np.zeros_like(amb)
    row_cell, col_cell = np.full((P, c, L if q else 0), -1, np.int8), np.full((P, c, L if q else 0), -1, np.int8)
    cell_ratio = np.ones((P, c, q, q), np.float32)
    if len(rows):
        box_index[rows], box_weight[rows], refitted[rows] = parts["box_index"], parts["box_weight"], parts["refit"]
        if q:
            row_cell[rows], col_cell[rows], cell_ratio[rows] = parts["row_cell"], parts["col_cell"], parts["cell_ratio"]
    cut = (row_cell >= 0).any(axis=-1) & (col_cell >= 0).any(axis=-1) if q else np.zeros_like(amb)
    # a refitted pixel's transport is its boxes alone: its lines would add the cross terms back
    row_weight, col_weight = base.row_weight.copy(), base.col_weight.copy()
    row_weight[refitted], col_weight[refitted] = 0.0, 0.0
    # fractions of the pixels (the options refit and cells stay as given in the extraction's meta)
    meta = dict(base.meta, ambiguous=float(amb.mean()) if amb.size else 0.0,
                refitted=float(refitted.mean()) if refitted.size else 0.0,
                cut=float(cut.mean()) if cut.size else 0.0, m=len(idx))
    return type(base)(mask=base.mask, F=base.F, rho=base.rho, pixels=base.pixels, row_index=base.row_index,
                      row_weight=row_weight, col_index=base.col_index, col_weight=col_weight,
                      residual=base.residual, capped=base.capped, box_index=box_index, box_weight=box_weight,
                      row_cell=row_cell, col_cell=col_cell, cell_ratio=cell_ratio, n=base.n, channels=base.channels,
                      meta=meta)
