"""Offsets between an image and a model of it, to a fraction of a pixel, and a step in a run of offsets.

:func:`fit_shift` finds the offset ``s`` that best explains data ``z`` at camera positions ``p`` as ``alpha +
beta model(p - s)`` (``alpha`` and ``beta`` by least squares at every trial: variable projection): a grid of
trial offsets finds the basins, each refined (on grids narrowed around the least, each in one call), a basin
nearly as deep elsewhere makes the offset ambiguous, and its standard error must be small.
:func:`image_offset` does so between two images of one scene (scikit-image's ``phase_cross_correlation`` to
start), :func:`find_bump` finds where a run of offsets steps.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage.registration import phase_cross_correlation

#: A step in the offsets this large (px), and this many times their spread on each side, is a bumped tripod.
BUMP = 1.0
BUMP_SPREAD = 5.0
#: Most of a slide's contrast a photo may show (its black and white per pixel are estimates).
BETA_MAX = 1.5
#: Largest offset sought (px); a fit that ends beyond it found no offset (recorded as not measured).
MAX_SHIFT = 6.0
#: The pattern photos' search: offsets every GRID px within GRID_SPAN px (a bump of a few pixels included); a
#: second minimum further than 0.75 px within AMBIGUOUS of the best's misfit makes the offset ambiguous.
GRID = 0.25
GRID_SPAN = 4.0
AMBIGUOUS = 0.25
#: Pixels further than this many robust deviations from an offset's first fit are left out of its second.
TRIM = 6.0
#: Pixels of most detail an image offset is fitted to (at least; or a sixteenth of the image).
IMAGE_PIXELS = 1000
#: Pixels the grid's misfits are computed on (at most).
GRID_PIXELS = 400
#: Basins of the grid refined (the deepest).
BASINS = 4
#: An offset whose least squares standard error exceeds this (px) is not used.
SURE = 0.04
#: The refining Gauss-Newton: forward differences over DIFF px, steps until one is under STEP_TOL px (SURE is
#: 0.04 px), at most STEPS points.
DIFF = 1e-3
STEP_TOL = 1e-3
STEPS = 30


def affine_fit(z: np.ndarray, b: np.ndarray):
    """Least squares ``z ~ alpha + beta b``: ``(alpha, beta, residual sum of squares)`` (``beta`` 0 for a
    constant ``b``). In closed form: the fits ask for it tens of thousands of times per photo sequence."""
    alpha, beta, r = affine_residuals(z, b)
    return alpha, beta, float((r**2).sum())


def affine_residuals(z: np.ndarray, b: np.ndarray):
    """``(alpha, beta, alpha + beta b - z)`` of the least squares ``z ~ alpha + beta b``."""
    bm, zm = b.mean(), z.mean()
    db = b - bm
    var = float((db**2).sum())
    beta = float((db * (z - zm)).sum()) / var if var > 0 else 0.0
    alpha = zm - beta * bm
    return alpha, beta, alpha + beta * b - z


def _misfit(model, z, yx, axes, base, q):
    """Residuals of ``z ~ alpha + beta model(yx - s)`` with ``s`` = ``base`` moved to ``q`` along ``axes`` and
    ``alpha``, ``beta`` at their least squares (variable projection; ``beta`` within [0, :data:`BETA_MAX`]),
    and ``beta``."""
    s = base.copy()
    s[list(axes)] = q
    b = model(yx - s)
    bm, zm = b.mean(), z.mean()
    var = ((b - bm) ** 2).sum()
    # the photo keeps between none and a little more than all of the slide's contrast (its black and white
    # are estimates): an inverted or magnified slide is no explanation
    beta = float(np.clip(((b - bm) * (z - zm)).sum() / var, 0.0, BETA_MAX)) if var > 0 else 0.0
    return zm + beta * (b - bm) - z, beta


def _residuals(model, z, yx, axes, base, Q):
    """:func:`_misfit`'s residuals at each trial ``Q`` ``(G, len(axes))``, ``(G, P)``, in one call of ``model``."""
    S = np.repeat(base[None].astype(np.float64), len(Q), axis=0)
    S[:, list(axes)] = Q
    b = model((yx[None] - S[:, None]).reshape(-1, 2)).reshape(len(Q), len(z))
    db, dz = b - b.mean(axis=1, keepdims=True), z - z.mean()
    var = (db**2).sum(axis=1)
    beta = np.clip((db * dz).sum(axis=1) / np.where(var > 0, var, 1.0), 0.0, BETA_MAX) * (var > 0)
    return beta[:, None] * db - dz


def _grid_costs(model, z, yx, axes, base, Q):
    """:func:`_misfit`'s sum of squares at each trial ``Q`` ``(G, len(axes))``, all in one call of ``model``
    (the trials' points stacked: a grid of hundreds of trials costs one evaluation, not hundreds)."""
    return (_residuals(model, z, yx, axes, base, Q) ** 2).sum(axis=1)


def _descend(model, z, yx, axes, s0, q, bound=None):
    """The least squares offset from ``q`` (along ``axes``; within ``bound`` px of it if given): Gauss-Newton
    steps, each point evaluated with its forward differences in one call of ``model`` (:func:`_residuals`), a
    step that raises the misfit halved, until a step is under :data:`STEP_TOL` px.

    Evaluated together rather than one point at a time (as Brent or SciPy's least squares do): a model's
    cost is mostly its call, so a few calls of ``1 + k`` points replace about 20 calls of one.
    """
    k = len(axes)
    lo, hi = (q - bound, q + bound) if bound is not None else (-np.inf, np.inf)
    trial = np.vstack([np.zeros(k), DIFF * np.eye(k)])
    best, step = None, None
    for _ in range(STEPS):
        R = _residuals(model, z, yx, axes, s0, q + trial)
        cost = float((R[0] ** 2).sum())
        if best is not None and cost > best[0]:
            q, step = best[1] - step / 2, step / 2  # back to the last point, half the way
            if np.abs(step).max() < STEP_TOL:
                return best[1]
            q = np.clip(q, lo, hi)
            continue
        J = (R[1:] - R[0]) / DIFF
        A = J @ J.T
        try:
            step = -np.linalg.solve(A + 1e-12 * np.trace(A) * np.eye(k), J @ R[0])
        except np.linalg.LinAlgError:
            return q
        best = (cost, q)
        step = np.clip(q + step, lo, hi) - q
        if np.abs(step).max() < STEP_TOL:
            return q + step
        q = q + step
    return best[1]


def _refine(model, z, yx, axes, s0, errors: bool = True):
    """The offset near ``s0`` (:func:`_descend`: along one axis within a grid step of it, along two free),
    then again without the pixels it explains worst (beyond :data:`TRIM` robust deviations: pixels a large move
    has taken onto the object, say). Returns ``(misfit, offset, standard errors (None without ``errors``),
    beta)``."""
    keep = np.ones(len(z), bool)
    k = len(axes)
    q = s0[list(axes)].copy()
    for rnd in range(2):
        zk, yk = z[keep], yx[keep]
        q = _descend(model, zk, yk, axes, s0, q, GRID if k == 1 else None)
        r, beta = _misfit(model, zk, yk, axes, s0, q)
        if rnd == 0:
            out = np.abs(r) > max(TRIM * 1.4826 * np.median(np.abs(r)), 1e-12)
            if not out.any():
                break
            keep[keep] = ~out
    rss = float((r**2).sum())
    s = s0.copy()
    s[list(axes)] = q
    if not errors:
        return rss, s, None, beta
    # the standard errors from the residuals' central differences (Gauss-Newton), in one call of the model
    h = 0.01
    R = _residuals(model, zk, yk, axes, s0, q + h * np.vstack([np.eye(k), -np.eye(k)]))
    J = ((R[:k] - R[k:]) / (2 * h)).T
    try:
        sd = np.sqrt(np.abs(np.diag(np.linalg.inv(J.T @ J))) * rss / max(len(r) - k - 2, 1))
    except np.linalg.LinAlgError:
        sd = np.full(k, np.inf)
    return rss, s, sd, beta


def fit_shift(model, z: np.ndarray, yx: np.ndarray, axes: tuple[int, ...], start=None, grid: float = 0.0,
              sure: float | None = None):
    """The offset ``s`` (along ``axes``) that best explains ``z ~ alpha + beta model(yx - s)``; None if unsure.

    ``model(points)`` gives the prediction at ``(P, 2)`` camera positions. With ``grid``, offsets every
    :data:`GRID` px within ``grid`` px of ``start`` are tried and each of the deepest few basins (the grid's
    local minima, :data:`BASINS` of them) refined; when another refined basin further than 0.75 px lies
    within :data:`AMBIGUOUS` of the best's misfit (a periodic slide has one every period), the offset is
    ambiguous. Without, the fit starts at ``start``. Its standard error must be below ``sure`` px
    (:data:`SURE`). Returns ``[dy, dx]`` with NaN along an axis not fitted, or None.
    """
    k = len(axes)
    s0 = np.zeros(2) if start is None else np.asarray(start, float).copy()
    starts = [s0]
    if grid:
        step = GRID * k  # (a coarser grid in two dimensions: its cells hold as many offsets)
        steps = np.arange(-grid, grid + step / 2, step)
        pts = np.array(np.meshgrid(*([steps] * k), indexing="ij")).reshape(k, -1).T
        # (on a sample of the pixels: the grid only finds the basins)
        few = np.linspace(0, len(z) - 1, min(len(z), GRID_PIXELS)).astype(int)
        cost = _grid_costs(model, z[few], yx[few], axes, s0, s0[list(axes)] + pts).reshape([len(steps)] * k)
        low = ndimage.minimum_filter(cost, size=3, mode="nearest") == cost
        cells = np.argwhere(low)
        cells = cells[np.argsort(cost[tuple(cells.T)])][:BASINS]
        starts = []
        for cell in cells:
            s = s0.copy()
            s[list(axes)] += steps[cell]
            starts.append(s)
    if len(starts) > 1:
        # the basins compared on the grid's sample of the pixels; the deepest then refined on them all
        few = np.linspace(0, len(z) - 1, min(len(z), GRID_PIXELS)).astype(int)
        fits = [_refine(model, z[few], yx[few], axes, s, errors=False) for s in starts]
        costs = np.array([f[0] for f in fits])
        i = int(np.argmin(costs))
        # another basin nearly as deep: a period of the slide, or nothing that moves
        for (c, s, _, _) in fits:
            if np.linalg.norm(s - fits[i][1]) > 0.75 and c < (1 + AMBIGUOUS) * costs[i]:
                return None
        starts = [fits[i][1]]
    _, s_best, sd, beta = _refine(model, z, yx, axes, starts[0])
    if not np.all(sd < (SURE if sure is None else sure)) or abs(beta) < 1e-6 or np.any(np.abs(s_best) > MAX_SHIFT):
        return None
    out = [np.nan, np.nan]
    for ax in axes:
        out[ax] = float(s_best[ax])
    return out



def image_model(img: np.ndarray):
    """``img`` (``(h, w)``) between its pixels (a cubic spline), at ``(P, 2)`` positions."""
    coef = ndimage.spline_filter(np.asarray(img, np.float64), order=3, mode="nearest")
    return lambda p: ndimage.map_coordinates(coef, [p[:, 0], p[:, 1]], order=3, mode="nearest", prefilter=False)


def image_offset(ref: np.ndarray, img: np.ndarray, margin: int = 4, sure: float | None = None, model=None):
    """``img``'s offset from ``ref`` (two images of one scene, up to gain and level), or None if unsure:
    phase correlation to a tenth of a pixel (scikit-image), refined by :func:`fit_shift` over the image.
    ``model``: :func:`image_model` of ``ref``, when already made."""
    from skimage.filters import window

    win = window("hann", ref.shape)
    s, _, _ = phase_cross_correlation((ref - ref.mean()) * win, (img - img.mean()) * win, upsample_factor=10,
                                      normalization=None)
    h, w = ref.shape
    # the pixels where the image has detail (its edges) carry the offset; the others add only noise
    g = np.hypot(*np.gradient(ref))[margin:h - margin, margin:w - margin].ravel()
    pick = np.argsort(g)[::-1][:max(IMAGE_PIXELS, g.size // 16)]
    yy, xx = np.mgrid[margin:h - margin, margin:w - margin]
    yx = np.column_stack([yy.ravel(), xx.ravel()]).astype(np.float64)[pick]
    return fit_shift(model or image_model(ref), img[margin:h - margin, margin:w - margin].ravel()[pick], yx, (0, 1),
                     start=-np.asarray(s, float), sure=sure)


def find_bump(off: np.ndarray) -> tuple[int, int, float, float] | None:
    """Where the offsets ``(S, 2)`` (NaN: not measured) step by more than :data:`BUMP` px and
    :data:`BUMP_SPREAD` times their spread on each side: ``(last photo measured before, first photo measured
    after, dy, dx)``, or None.

    A change point: the split of the sequence that leaves the least absolute deviation of each axis's
    offsets from its side's median (an axis measured on one side only says nothing of the split). The bump
    happened after the last photo measured before it and by the first measured after.
    """
    ok = np.isfinite(off)
    seen = np.flatnonzero(ok.any(axis=1))
    if len(seen) < 6:
        return None

    def sides(k):
        cost, step, spread = 0.0, np.zeros(2), []
        for ax in (0, 1):
            a, b = off[:k, ax][ok[:k, ax]], off[k:, ax][ok[k:, ax]]
            if len(a) < 2 or len(b) < 2:
                v = off[ok[:, ax], ax]
                cost += np.abs(v - np.median(v)).sum() if len(v) else 0.0
                continue
            ma, mb = np.median(a), np.median(b)
            cost += np.abs(a - ma).sum() + np.abs(b - mb).sum()
            step[ax] = mb - ma
            spread += [np.abs(a - ma), np.abs(b - mb)]
        return cost, step, 1.4826 * np.median(np.concatenate(spread)) if spread else np.inf

    # one split per run between measured photos (the earliest: the bump can be no earlier than that)
    ks = [int(j) + 1 for j in seen[:-1]]
    costs = [sides(k)[0] for k in ks]
    k = ks[int(np.argmin(costs))]
    _, step, spread = sides(k)
    size = float(np.hypot(*step))
    if size <= BUMP or size <= BUMP_SPREAD * max(spread, 0.01):
        return None
    return int(seen[seen < k].max()), int(seen[seen >= k].min()), float(step[0]), float(step[1])
