"""Chuang et al.'s environment matting extensions (SIGGRAPH 2000): oriented Gaussians from swept stripes.

Each pixel's transport is one or two oriented 2-D Gaussians on the backdrop,
``W(x) = sum_g a_g N(x; mu_g, Sigma_g)`` with ``sum_g a_g = 1``. Its backdrops
sweep a Gaussian stripe of std ``w`` across the monitor in four directions
(``acquisition.backdrops.gaussian_stripe``); in front of the stripe at position
``s`` along unit direction ``u`` a pixel records ``C = F + rho z`` with

    z(s) = sum_g a_g  w / sqrt(w^2 + v_g)  exp(-(s - m_g)^2 / (2 (w^2 + v_g))),
    m_g = u . mu_g,   v_g = u^T Sigma_g u,

the stripe convolved with each Gaussian's projection. One Gaussian is
initialised from each direction's response moments (means give ``mu``,
variances less ``w^2`` give ``Sigma``: rows, columns and the two diagonals
over-determine its three entries), then every pixel's parameters are fitted
to all its frames by nonlinear least squares (``scipy.optimize.least_squares``);
where one Gaussian leaves a large misfit, a second is tried, split along the
first one's major axis, and kept when it at least halves the misfit.

The matte holds each Gaussian as boxes (:mod:`extract.boxes`) on a grid of
``f x f`` texel cells, ``f`` the power of two at most its smallest std, over
``+-3`` std (the Gaussian's mass in each cell): a composite is then the
Gaussian-weighted mean of the background, as the paper composites.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from envmatte.errors import AcquisitionError

from . import mask as mask_mod
from .matte import EnvironmentMatte
from .stream import ambient_frames, stream_pixels

#: Unit direction (row, column) of each sweep angle: the stripe moves along it.
DIRECTIONS = {0: (1.0, 0.0), 90: (0.0, 1.0), 45: (2**-0.5, 2**-0.5), 135: (2**-0.5, -(2**-0.5))}
#: Smallest Gaussian std fitted (texels): a point source is a third of a texel wide, so that sampling
#: its mass at cell centres still finds it.
MIN_STD = 0.3
#: Starts of the two-Gaussian fit: the one-Gaussian fit split along its major or minor axis by these stds.
SPLITS = ((-1, 0.7), (-1, 1.2), (-1, 1.8), (0, 1.2))
#: Most cells a Gaussian's boxes are evaluated on: a fit that ran off to a huge, thin Gaussian (std far
#: beyond the monitor along one axis, texel-thin along the other) gets coarser cells instead of exhausting
#: memory (a 256 x 256 sphere was killed for it at 19.7 GB).
MAX_CELLS = 2**18
#: Evaluations per parameter a fit may take (SciPy's default: 100). A fit still moving by then wanders over a
#: flat misfit (a Gaussian drifting off the monitor, a second one collapsing onto the first): on 100 sphere
#: pixels such fits took 85% of the time, and a cap of 20 left 99 of them unchanged (docs/methods.md).
MAX_EVALS = 20


def sweep_frames(entries: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(frame positions, unit directions (J, 2), stripe positions (J,), width)`` of the swept stripes.

    Raises
    ------
    AcquisitionError
        Without sweeps along at least three directions (``Sigma`` has three entries), or mixed widths.
    """
    idx = [i for i, e in enumerate(entries) if e.get("family") == "sweep"]
    angles = {int(entries[i]["angle"]) for i in idx}
    if len(angles) < 3:
        msg = (f"method 'chuang' needs swept Gaussian stripes (family 'sweep') along at least 3 directions; "
               f"the acquisition has {sorted(angles) or 'none'}")
        raise AcquisitionError(msg)
    widths = {float(entries[i]["width"]) for i in idx}
    if len(widths) != 1:
        msg = f"the swept stripes mix widths {sorted(widths)}"
        raise AcquisitionError(msg)
    u = np.array([DIRECTIONS[int(entries[i]["angle"])] for i in idx])
    s = np.array([float(entries[i]["position"]) for i in idx])
    return np.array(idx), u, s, widths.pop()


def response(params: np.ndarray, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """``z(s)`` of Gaussians ``params`` ``(G, 6)`` = ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)`` at every frame."""
    z = np.zeros(len(s))
    for a, mr, mc, srr, src, scc in params:
        m = u[:, 0] * mr + u[:, 1] * mc
        v = u[:, 0] ** 2 * srr + 2 * u[:, 0] * u[:, 1] * src + u[:, 1] ** 2 * scc
        t = w**2 + np.maximum(v, 0.0)
        z += a * w / np.sqrt(t) * np.exp(-((s - m) ** 2) / (2 * t))
    return z


def direction_moments(z: np.ndarray, u: np.ndarray, s: np.ndarray):
    """Per sweep direction with any light: ``(direction, its frames, mean position, variance)`` of the response."""
    for d in np.unique(u, axis=0):
        sel = np.all(u == d, axis=1)
        zz = np.maximum(z[sel], 0.0)
        if zz.sum() <= 0:
            continue
        m = (zz * s[sel]).sum() / zz.sum()
        yield d, sel, m, (zz * (s[sel] - m) ** 2).sum() / zz.sum()


def moments(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """One Gaussian ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)`` from each direction's response moments.

    Per direction ``d``: the mean position ``m_d = u_d . mu`` and the variance
    less the stripe's ``v_d = u_d^T Sigma u_d``; least squares over the directions.
    """
    rows_m, rhs_m, rows_v, rhs_v = [], [], [], []
    for d, _, m, var in direction_moments(z, u, s):
        v = var - w**2
        rows_m.append(d)
        rhs_m.append(m)
        rows_v.append([d[0] ** 2, 2 * d[0] * d[1], d[1] ** 2])
        rhs_v.append(max(v, MIN_STD**2))
    if len(rows_m) < 2:
        return np.array([0.0, 0, 0, MIN_STD**2, 0, MIN_STD**2])
    mu = np.linalg.lstsq(np.array(rows_m), np.array(rhs_m), rcond=None)[0]
    srr, src, scc = np.linalg.lstsq(np.array(rows_v), np.array(rhs_v), rcond=None)[0]
    S = _nearest_pd(np.array([[srr, src], [src, scc]]))
    return np.array([1.0, mu[0], mu[1], S[0, 0], S[0, 1], S[1, 1]])


def _nearest_pd(S: np.ndarray) -> np.ndarray:
    lam, V = np.linalg.eigh((S + S.T) / 2)
    return (V * np.maximum(lam, MIN_STD**2)) @ V.T


def _unpack(x: np.ndarray, G: int) -> np.ndarray:
    """Unconstrained ``x`` -> Gaussians: Cholesky factors keep ``Sigma`` positive, a logistic the weights in (0, 1)."""
    out = []
    t = 1 / (1 + np.exp(-np.clip(x[-1], -30, 30)))
    a = [1.0] if G == 1 else [t, 1 - t]
    for g in range(G):
        mr, mc, l1, l21, l2 = x[5 * g:5 * g + 5]
        # the optimiser may probe far out: clipped, a std stays finite (e^8 ~ 3000 texels)
        L = np.array([[np.exp(np.clip(l1, -20, 8)) + MIN_STD, 0.0], [l21, np.exp(np.clip(l2, -20, 8)) + MIN_STD]])
        S = L @ L.T
        out.append([a[g], mr, mc, S[0, 0], S[0, 1], S[1, 1]])
    return np.array(out)


def jacobian(x: np.ndarray, G: int, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """``d z(s) / d x`` ``(J, len(x))`` for :func:`_unpack`'s parameters (the chain rule through
    ``m = u . mu``, ``t = w^2 + u^T L L^T u`` and the logistic weight), so the fit needs no finite differences."""
    params = _unpack(x, G)
    out = np.zeros((len(s), len(x)))
    for g in range(G):
        a, mr, mc, srr, src, scc = params[g]
        l1, L21, l2 = x[5 * g + 2:5 * g + 5]
        L11, L22 = np.exp(np.clip(l1, -20, 8)) + MIN_STD, np.exp(np.clip(l2, -20, 8)) + MIN_STD
        m = u[:, 0] * mr + u[:, 1] * mc
        t = w**2 + u[:, 0] ** 2 * srr + 2 * u[:, 0] * u[:, 1] * src + u[:, 1] ** 2 * scc
        f = a * w / np.sqrt(t) * np.exp(-((s - m) ** 2) / (2 * t))
        dm = f * (s - m) / t
        dt = f * (-1 / (2 * t) + (s - m) ** 2 / (2 * t**2))
        # t's derivatives by S_rr, S_rc, S_cc, then by L11, L21, L22
        ts = np.stack([u[:, 0] ** 2, 2 * u[:, 0] * u[:, 1], u[:, 1] ** 2], axis=1)
        dL11 = ts @ np.array([2 * L11, L21, 0.0])
        dL21 = ts @ np.array([0.0, L11, 2 * L21])
        dL22 = ts @ np.array([0.0, 0.0, 2 * L22])
        grow = lambda v: np.exp(v) if -20 < v < 8 else 0.0  # noqa: E731  (the clip is flat outside)
        out[:, 5 * g:5 * g + 5] = np.stack([dm * u[:, 0], dm * u[:, 1], dt * dL11 * grow(l1), dt * dL21,
                                            dt * dL22 * grow(l2)], axis=1)
        if G == 2:
            sig = params[0, 0]
            out[:, -1] += f / a * sig * (1 - sig) * (1 if g == 0 else -1)
    return out


def _pack(params: np.ndarray) -> np.ndarray:
    x = []
    for _, mr, mc, srr, src, scc in params:
        L = np.linalg.cholesky(_nearest_pd(np.array([[srr, src], [src, scc]])))
        x += [mr, mc, np.log(max(L[0, 0] - MIN_STD, 1e-6)), L[1, 0], np.log(max(L[1, 1] - MIN_STD, 1e-6))]
    if len(params) == 2:
        x.append(np.log(params[0, 0] / params[1, 0]))
    return np.array(x)


def window(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float, spread: float = 5.0) -> np.ndarray:
    """The frames worth fitting: per direction, within ``spread`` response stds of its moment mean
    (elsewhere data and model are both ~0; a sweep of thousands of frames shrinks to a few hundred)."""
    keep = np.zeros(len(s), dtype=bool)
    for _, sel, m, var in direction_moments(z, u, s):
        keep[sel] = np.abs(s[sel] - m) <= spread * np.sqrt(max(var, w**2))
    return keep if keep.sum() >= 12 else np.ones(len(s), dtype=bool)


def fit_pixel(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float, two: float = 0.05):
    """One pixel's Gaussians (1 or 2, rows of ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)``) and relative misfit."""
    keep = window(z, u, s, w)
    z, u, s = z[keep], u[keep], s[keep]
    norm = max(np.linalg.norm(z), 1e-12)

    def fit(start):
        G = len(start)
        x0 = _pack(start)
        with np.errstate(all="ignore"):  # trial steps far out overflow harmlessly; the fit rejects them
            r = least_squares(lambda x: response(_unpack(x, G), u, s, w) - z, x0, method="trf",
                              jac=lambda x: jacobian(x, G, u, s, w), max_nfev=MAX_EVALS * len(x0))
        return _unpack(r.x, G), np.linalg.norm(r.fun) / norm

    one, res1 = fit(moments(z, u, s, w)[None])
    if res1 <= two:
        return one, res1
    a, mr, mc, srr, src, scc = one[0]
    lam, V = np.linalg.eigh(np.array([[srr, src], [src, scc]]))
    best, res2 = None, np.inf
    for axis, k in SPLITS:  # a local fit: several starts, the best kept
        step = k * np.sqrt(lam[axis]) * V[:, axis]
        small = max(lam[0] / 2, MIN_STD**2)
        pair, r = fit(np.array([[0.5, mr + step[0], mc + step[1], small, 0, small],
                                [0.5, mr - step[0], mc - step[1], small, 0, small]]))
        if r < res2:
            best, res2 = pair, r
        if res2 < 0.5 * res1 and res2 <= two:  # good enough: no more starts
            break
    return (best, res2) if res2 < 0.5 * res1 else (one, res1)


def gaussian_boxes(params: np.ndarray, n: int, R: int):
    """Gaussians as boxes: cells of ``f`` texels (``f`` a power of two <= the smallest std) over +-3 std,
    each holding the Gaussian's mass there (evaluated at the cell centre); the ``R`` strongest on the
    monitor, renormalised (``rho`` measures the monitor's light: a pixel's ``W`` sums to 1 over it)."""
    idx, wts = [], []
    for a, mr, mc, srr, src, scc in params:
        S = np.array([[srr, src], [src, scc]])
        lam = np.linalg.eigvalsh(S)
        f = int(2 ** np.floor(np.log2(max(1.0, np.sqrt(lam[0])))))
        hr, hc = 3 * np.sqrt(srr), 3 * np.sqrt(scc)
        while (2 * hr / f + 2) * (2 * hc / f + 2) > MAX_CELLS:
            f *= 2
        r0s = np.arange(np.floor((mr - hr) / f), np.floor((mr + hr) / f) + 1) * f
        c0s = np.arange(np.floor((mc - hc) / f), np.floor((mc + hc) / f) + 1) * f
        R0, C0 = np.meshgrid(r0s, c0s, indexing="ij")
        d = np.stack([R0 + (f - 1) / 2 - mr, C0 + (f - 1) / 2 - mc], axis=-1)
        q = np.einsum("...i,ij,...j->...", d, np.linalg.inv(S), d)
        mass = np.exp(-q / 2) * f * f
        R1, C1 = np.minimum(R0 + f, n), np.minimum(C0 + f, n)
        R0, C0 = np.maximum(R0, 0), np.maximum(C0, 0)
        ok = (R1 > R0) & (C1 > C0)  # cells off the monitor: rho counts the monitor's light only
        total = np.exp(-q / 2).sum() * f * f
        idx.append(np.stack([R0, R1, C0, C1], axis=-1)[ok])
        wts.append(a * mass[ok] / max(total, 1e-300))
    idx, wts = np.concatenate(idx), np.concatenate(wts)
    keep = np.argsort(-wts)[:R]
    out_i = np.full((R, 4), -1, np.int32)
    out_w = np.zeros(R, np.float32)
    out_i[:len(keep)] = idx[keep]
    out_w[:len(keep)] = wts[keep] / max(wts[keep].sum(), 1e-300)
    return out_i, out_w


def extract_gaussians(acq, fg: np.ndarray, *, second: float, max_boxes: int, progress: bool = True,
                      workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Chuang et al.'s matte of the foreground pixels ``fg`` (see the module docstring)."""
    idx, u, s, w = sweep_frames(acq.entries)
    black, solid, b = ambient_frames(acq.entries)
    n, R = int(acq.manifest["n"]), int(max_boxes)

    def solve(sig):
        P, C, _ = sig.shape
        out = {"box_index": np.full((P, C, R, 4), -1, np.int32), "box_weight": np.zeros((P, C, R), np.float32),
               "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool),
               "gaussians": np.zeros((P, C), np.int8)}
        for ch in range(C):
            F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
            for p in np.flatnonzero(rho > 0):  # no light from the backdrop: W = 0
                z = (sig[p, ch, idx] - F[p]) / rho[p]
                params, res = fit_pixel(z, u, s, w, second)
                out["box_index"][p, ch], out["box_weight"][p, ch] = gaussian_boxes(params, n, R)
                out["residual"][p, ch] = res
                out["gaussians"][p, ch] = len(params)
        return out

    extra = {} if batch is None else {"batch": batch}
    # per-pixel SciPy fits hold the GIL: forked processes, not threads, use every core
    F, rho, px, parts = stream_pixels(acq, fg, solve, desc="extracting (chuang)", progress=progress, workers=workers,
                                      processes=True, **extra)
    c = acq.shape[2]
    counts = parts.pop("gaussians", np.zeros((0, c), np.int8))
    if not parts:
        parts = {"box_index": np.full((0, c, R, 4), -1, np.int32), "box_weight": np.zeros((0, c, R), np.float32)}
    meta = {"m": len(idx), "two_gaussians": float((counts == 2).mean()) if counts.size else 0.0}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
