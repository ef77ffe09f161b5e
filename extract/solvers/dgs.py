"""Dynamic group sparsity (Huang, Huang & Metaxas 2009), batched over pixels.

DGS is CoSaMP with a pruning step that rewards clustered support: a
coefficient's score is its energy plus the weighted energy of its neighbours,

    z_i = x_i^2 + sum_t w_t^2 x_{N(i,t)}^2,

so isolated noise peaks lose to groups of adjacent frequencies (adjacent rows
of the backdrop, Section 4.2's group prior). A complex coefficient is one group
member (its energy is ``|X_f|^2``). :func:`adadgs` grows the sparsity ``K``
when it is unknown (AdaDGS).
"""

from __future__ import annotations

import inspect

import numpy as np

from . import dgs_compiled
from .common import RIDGE, SolverResult, lstsq_support, noise_target, one_blas_thread


def group_scores(energy: np.ndarray, weight: float = 0.5, radius: int = 1, grid: tuple | None = None) -> np.ndarray:
    """DGS pruning scores: ``z_i = e_i + sum_{0 < |t| <= radius} w^2 e_{i+t}`` over the groups' neighbours.

    ``grid`` None: the groups lie on a line (axis 1). Otherwise ``energy``'s
    axis 1 is laid out as ``grid`` and neighbours are taken along its last
    two axes (up, down, left, right: a 2-D cluster of backdrop blocks).
    """
    if grid is None or len(grid) == 1:
        z = energy.copy()
        for t in range(1, radius + 1):
            z[:, t:] += weight**2 * energy[:, :-t]
            z[:, :-t] += weight**2 * energy[:, t:]
        return z
    e = energy.reshape(len(energy), *grid)
    z = e.copy()
    for axis in (e.ndim - 1, e.ndim - 2):
        for t in range(1, radius + 1):
            head, tail = [slice(None)] * e.ndim, [slice(None)] * e.ndim
            head[axis], tail[axis] = slice(t, None), slice(None, -t)
            z[tuple(head)] += weight**2 * e[tuple(tail)]
            z[tuple(tail)] += weight**2 * e[tuple(head)]
    return z.reshape(len(energy), -1)


def _top(z: np.ndarray, k: int) -> np.ndarray:
    """Boolean mask of the ``k`` largest scores per row."""
    k = min(k, z.shape[1])
    idx = np.argpartition(-z, k - 1, axis=1)[:, :k]
    mask = np.zeros(z.shape, dtype=bool)
    np.put_along_axis(mask, idx, True, axis=1)
    return mask & (z > 0)


def dgs(op, y: np.ndarray, K: int, neighbor_weight: float = 0.5, radius: int = 1,
        max_iter: int = 30, tol: float = 1e-9, patience: int = 2, X0: np.ndarray | None = None,
        prune_neighbors: bool = False, noise: np.ndarray | None = None,
        allowed: np.ndarray | None = None, Aty: np.ndarray | None = None) -> SolverResult:
    """Recover ``K``-group-sparse ``X`` from ``y = Re(E X)`` for a batch of pixels.

    Parameters
    ----------
    op : FrequencyOperator
    y : ndarray, shape (B, M)
    K : int
        Groups kept per pixel.
    neighbor_weight, radius : float, int
        ``w_t`` and the neighbourhood ``|t| <= radius`` of the DGS scores.
    max_iter : int
    tol : float
        A pixel stops when its relative residual falls below ``tol`` (or its
        ``noise``: the residual the camera's noise alone leaves, relative to ``||y||``)...
    patience : int
        ...or has not improved for this many iterations (CoSaMP-type
        iterations are not monotone, so one bad step is no reason to stop).
    X0 : ndarray, optional
        Warm start (e.g. the solution for a smaller ``K``).
    allowed : ndarray of bool, shape (B, K_band), optional
        Groups each pixel may select (a hierarchy's candidates); all by default.
    prune_neighbors : bool
        Huang et al. prune with the neighbour scores too. That favours a
        cluster's empty neighbours over its weak members, so exact recovery
        then needs ``K`` above the true sparsity; by default the group prior
        steers only the candidate selection and pruning keeps the ``K``
        strongest least-squares coefficients (CoSaMP's rule).
    Aty : ndarray, shape (B, g K_band), optional
        ``op.real_adjoint(y)`` if already computed (AdaDGS computes it once for every ``K``).

    Returns
    -------
    SolverResult
        ``X``: the iterate with the smallest residual; ``residual`` and
        ``iterations`` per pixel.
    """
    y = np.asarray(y, dtype=float)
    B = y.shape[0]
    tol = noise_target(noise, B, tol)
    # compiled where the operator offers its Gram matrices (every built-in one); numpy for a user's operator
    solve = _dgs_compiled if hasattr(op, "gram_rows") else _dgs_batched
    return solve(op, y, K, neighbor_weight, radius, max_iter, tol, patience, X0, prune_neighbors, allowed, Aty)


#: :func:`dgs`'s defaults, which the compiled AdaDGS's inner DGS takes as :func:`dgs` would
_DGS_DEFAULTS = {name: p.default for name, p in inspect.signature(dgs).parameters.items()
                 if p.default is not inspect.Parameter.empty}


def _compiled_args(op, y, neighbor_weight, radius, prune_neighbors, allowed):
    """What both compiled kernels take besides the pixels' ``A^T y``: Gram matrices, the group prior's layout,
    the allowed groups, the ridge, the frames and the operator's frames' side (empty where it has none)."""
    gram, rows = op.gram_rows(len(y))
    allowed = np.zeros((0, 0), bool) if allowed is None else np.ascontiguousarray(allowed, dtype=bool)
    # the group prior's layout: a line, or planes whose last two axes are the backdrop's block rows and columns
    grid = (1, op.shape[1]) if op.grid is None or len(op.grid) == 1 else tuple(op.grid[-2:])
    prune_w2 = neighbor_weight**2 if prune_neighbors else 0.0
    # frequency operators also offer the frames' side of a least squares (cheaper for a support wider than M)
    ctab, omega, AT = getattr(op, "frame_parts", (np.zeros((0, 0)), np.zeros(0, np.int64), np.zeros((0, 0))))
    # and the Gram matrix's entries from two short tables (the least squares' gathers read those)
    T, fr = getattr(op, "gram_tables", (np.zeros((2, 0)), np.zeros(0, np.int64)))
    return dict(gram=gram, rows=rows, T=T, fr=fr, w2=float(neighbor_weight**2), radius=int(radius),
                grid_rows=int(grid[0]), grid_cols=int(grid[1]), allowed=allowed, prune_w2=float(prune_w2),
                g=op.group_size, ridge=RIDGE * y.shape[1], y=np.ascontiguousarray(y, dtype=float), ctab=ctab, omega=omega, AT=AT)


def _complex(Xr: np.ndarray, g: int) -> np.ndarray:
    return Xr[:, 0::2] + 1j * Xr[:, 1::2] if g == 2 else Xr


def _dgs_compiled(op, y, K, neighbor_weight, radius, max_iter, tol, patience, X0, prune_neighbors, allowed, Aty):
    """:func:`dgs` by :func:`extract.solvers.dgs_compiled.dgs_pixels`: each pixel to the end in compiled code."""
    g = op.group_size
    Aty = np.ascontiguousarray(op.real_adjoint(y) if Aty is None else Aty, dtype=float)
    yy = np.einsum("bm,bm->b", y, y)
    X0r = np.zeros_like(Aty)
    if X0 is not None:
        X0r[:, 0::g] = X0.real
        if g == 2:
            X0r[:, 1::2] = X0.imag
    args = _compiled_args(op, y, neighbor_weight, radius, prune_neighbors, allowed)
    with one_blas_thread():  # LAPACK's own threads on a 100-column factorisation only contend
        best, res, iters = dgs_compiled.dgs_pixels(Aty=Aty, yy=yy, X0=X0r, K=int(K), max_iter=int(max_iter),
                                                   tol=np.ascontiguousarray(tol, dtype=float),
                                                   patience=int(patience), **args)
    return SolverResult.of(_complex(best, g), res, iters)


def _dgs_batched(op, y, K, neighbor_weight, radius, max_iter, tol, patience, X0, prune_neighbors, allowed, Aty):
    """:func:`dgs` in numpy over the whole batch (any group grid, any operator with ``residual_correlation``)."""
    B = y.shape[0]
    X = np.zeros((B, op.shape[1]), dtype=op.dtype) if X0 is None else X0.copy()
    best = np.zeros_like(X)
    res = np.where(np.linalg.norm(y, axis=1) > 0, 1.0, 0.0)
    iters = np.zeros(B, dtype=int)
    stale = np.zeros(B, dtype=int)
    active = res > tol
    Aty = op.real_adjoint(y) if Aty is None else Aty
    yy = np.einsum("bm,bm->b", y, y)
    for _ in range(max_iter):
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        ya, Xa, opa = y[idx], X[idx], op.take(idx)
        proxy = group_scores(np.abs(opa.residual_correlation(Aty[idx], Xa)) ** 2, neighbor_weight, radius, op.grid)
        if allowed is not None:
            proxy = np.where(allowed[idx], proxy, 0.0)
        # CoSaMP's 2K new candidates. Capping them so the merged least squares stays determined (3K g <= M)
        # was measured 15% faster on the goblet's pixels and left a larger residual (mean 0.063 against 0.048)
        merged = _top(proxy, 2 * K) | (Xa != 0)
        b = lstsq_support(opa, ya, merged, Aty=Aty[idx], yy=yy[idx])
        keep = _top(group_scores(np.abs(b) ** 2, neighbor_weight if prune_neighbors else 0.0, radius, op.grid), K)
        Xn, rn = lstsq_support(opa, ya, keep, with_residual=True, Aty=Aty[idx], yy=yy[idx])
        X[idx] = Xn
        better = rn < res[idx] * (1 - 1e-9)
        best[idx[better]], res[idx[better]] = Xn[better], rn[better]
        stale[idx] = np.where(better, 0, stale[idx] + 1)
        iters[idx] += 1
        active[idx[(res[idx] <= tol[idx]) | (stale[idx] >= patience)]] = False
    return SolverResult.of(best, res, iters)


def k_schedule(k_max: int, growth: float = 1.5) -> list[int]:
    """1, 2, 3, 4, 6, 9, ... up to ``k_max`` (``growth`` per step), every step at least ``sqrt(growth)``.

    A last step within ``sqrt(growth)`` of ``k_max`` (21 before 25 at ``M = 102``, 48 before 51 at ``M = 205``)
    is left out: it costs nearly what ``k_max`` costs (the least squares grow as ``K^3``) and its gain is the
    smallest. Measured at the paper's scale (goblet 512 x 512, ``n = 1024``): 17% less solving, MSE 0.015866 ->
    0.015917 (+0.3%).
    """
    out, k = [], 1
    while k < k_max:
        out.append(k)
        k = max(k + 1, int(round(k * growth)))
    if len(out) > 1 and out[-1] * growth**0.5 > k_max:
        out.pop()
    out.append(k_max)
    return out


def adadgs(op, y: np.ndarray, K: int | None = None, K_max: int | None = None, tol: float = 1e-5,
           stall: float = 0.9, patience: int = 3, growth: float = 1.5, inner_patience: int = 1,
           noise: np.ndarray | None = None, scan_order: bool = False, **kw) -> SolverResult:
    """DGS with adaptive sparsity (AdaDGS) when ``K`` is None.

    ``K`` grows along :func:`k_schedule` (``growth`` per step) for every
    pixel whose residual is above ``tol``; a pixel keeps a larger ``K`` only
    if its residual drops below ``stall`` times the best so far, and stops
    growing after ``patience`` steps without such a gain (noise is not worth
    more groups; a single step can fail on an unlucky support). Each ``K``
    runs DGS from a cold start until ``inner_patience`` iterations bring no
    improvement. ``noise`` (per pixel, relative to ``||y||``): the residual the
    camera's noise alone leaves; a pixel whose residual reaches it stops
    growing (the discrepancy principle: more groups would fit noise), and in
    the compiled form its DGS at that ``K`` stops there too (23% fewer
    iterations on the sphere at ``n = 2048``; the residuals' mean ratio 1.0005).

    ``scan_order``: ``y``'s rows are pixels in scan order (neighbours mostly
    follow each other), so a pixel follows the rule from one schedule step
    below the ``K`` the pixel before it used instead of from 1; where that
    first step is the one chosen (a smaller ``K`` may be enough) it runs the
    whole schedule, reusing the steps computed, and gets what it gets without
    ``scan_order``. A spread pixel beside spread pixels skips the small ``K``
    it would outgrow. Measured at the paper's scale (26 031 goblet problems,
    ``benchmarks/dgs_replay.py``): 16% less solving, the same support on
    99.97% of the problems. Operators without Gram rows run the whole schedule.

    Returns
    -------
    SolverResult
        ``residual``, ``iterations``, ``capped`` (True where the residual was
        still falling at ``K_max``: too few frames) and ``info["K"]``, the
        groups used per pixel.
    """
    y = np.asarray(y, dtype=float)
    M, band = op.shape
    if K is not None:
        r = dgs(op, y, K, patience=inner_patience, noise=noise, **kw)
        return SolverResult.of(r.X, r.residual, r.iterations, K=np.full(len(y), K))
    # K groups are g K reals (g = 2 for complex frequencies): beyond M / 2g the fit is no longer overdetermined
    K_max = max(1, min(band, M // (2 * op.group_size))) if K_max is None else int(K_max)
    B = len(y)
    tol = noise_target(noise, B, tol)
    if hasattr(op, "gram_rows"):
        # every K of every pixel in compiled code: the loop below, without its per-step gathers
        inner = ("neighbor_weight", "radius", "max_iter", "prune_neighbors")
        kw = {name: _DGS_DEFAULTS[name] for name in inner} | kw
        args = _compiled_args(op, y, kw.pop("neighbor_weight"), kw.pop("radius"), kw.pop("prune_neighbors"),
                              kw.pop("allowed", None))
        max_iter = kw.pop("max_iter")
        if kw:
            msg = f"adadgs: unknown options {sorted(kw)}"
            raise TypeError(msg)
        with one_blas_thread():
            Xr, res, iters, used, stale = dgs_compiled.adadgs_pixels(
                Aty=np.ascontiguousarray(op.real_adjoint(y), dtype=float), yy=np.einsum("bm,bm->b", y, y),
                schedule=np.array(k_schedule(K_max, growth), np.int64), stall=float(stall), patience=int(patience),
                tol=np.ascontiguousarray(tol, dtype=float), max_iter=int(max_iter),
                inner_patience=int(inner_patience), inner_tol=float(_DGS_DEFAULTS["tol"]), scan=bool(scan_order),
                **args)
        X = _complex(Xr, op.group_size)
        return SolverResult.of(X, res, iters, _capped(used, res, tol, stale, patience, K_max, M, op.group_size),
                               K=used)
    return _adadgs_loop(op, y, K_max, tol, stall, patience, growth, inner_patience, **kw)


def load_kernels() -> None:
    """Load the compiled kernels (numba's start-up, then each kernel from its cache): 0.3-0.5 s once per
    process, which a registry entry's ``load`` lets the pipeline time apart from the solve."""
    from ..operators import FrequencyOperator

    op = FrequencyOperator(np.arange(8), np.arange(1, 3), 8)
    y = op.forward(np.array([[1.0 + 0.5j, 0.0]]))
    adadgs(op, y, scan_order=True)
    dgs(op, y, 1)
    lstsq_support(op, y, np.array([[True, False]]))


def _adadgs_loop(op, y, K_max, tol, stall, patience, growth, inner_patience, **kw) -> SolverResult:
    """:func:`adadgs` as a loop over ``K`` of :func:`dgs` on every active pixel: for operators without Gram
    rows, and the reference the compiled form is tested against."""
    M, band = op.shape
    allowed = kw.get("allowed")
    B = len(y)
    X = np.zeros((B, band), dtype=op.dtype)
    res = np.where(np.linalg.norm(y, axis=1) > 0, 1.0, 0.0)
    used = np.zeros(B, dtype=int)
    iters = np.zeros(B, dtype=int)
    stale = np.zeros(B, dtype=int)
    active = res > tol
    Aty = op.real_adjoint(y)  # once for every K: it does not depend on K
    for k in k_schedule(K_max, growth):
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        # cold start: a wrong smaller-K support can trap a warm one
        sub = {**kw, "allowed": allowed[idx]} if allowed is not None else kw
        # each step stops at the pixel's target too, as the compiled form's (noise_target's max with dgs's tol)
        r = dgs(op.take(idx), y[idx], k, patience=inner_patience, Aty=Aty[idx], noise=tol[idx], **sub)
        Xk, rk = r.X, r.residual
        iters[idx] += r.iterations
        gain = rk < stall * res[idx]
        X[idx[gain]], res[idx[gain]], used[idx[gain]] = Xk[gain], rk[gain], k
        stale[idx] = np.where(gain, 0, stale[idx] + 1)
        active[idx[(res[idx] <= tol[idx]) | (stale[idx] >= patience)]] = False
    return SolverResult.of(X, res, iters, _capped(used, res, tol, stale, patience, K_max, M, op.group_size), K=used)


def _capped(used, res, tol, stale, patience, K_max, M, g):
    """Still improving at K_max: the signal wants more groups than M frames can determine; or as many unknowns
    as frames (M below any sparsity worth the name): every signal fits exactly, so the fit proves nothing."""
    return ((used >= K_max) & (res > tol) & (stale < patience)) | ((used * g >= M) & (used > 0))
