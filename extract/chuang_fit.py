"""Chuang et al.'s per-pixel fit: a sum of up to ``m`` oriented elliptical Gaussians from swept stripes.

Chuang, Zongker, Hindorff, Curless, Salesin & Szeliski, "Environment Matting Extensions" (SIGGRAPH 2000),
Section 3: a pixel's weighting function is a sum of ``m`` oriented elliptical Gaussians,
``W(x) = sum_i R_i G_i(x)``; here ``R_i = a_i`` with ``sum_i a_i = 1`` (``rho`` carries the pixel's
attenuation) and ``G_i = N(mu_i, Sigma_i)``. In front of the stripe ``exp(-(d - s)^2 / (2 w^2))`` at position
``s`` along unit direction ``u`` (``acquisition.backdrops.gaussian_stripe``) the pixel records

    z(s) = sum_i a_i  w / sqrt(t_i)  exp(-(s - u . mu_i)^2 / (2 t_i)),   t_i = w^2 + u^T Sigma_i u,

each Gaussian's 1-D projection convolved with the stripe (:func:`response`). The fit goes in the paper's
order: each sweep's response is fitted by 1-D Gaussians (:func:`fit_sweep`), the lobes of two sweeps are
paired into 2-D Gaussians whose orientation the other sweeps give, and the pairings the other sweeps confirm
are kept (:func:`candidates`, :func:`match`); then every frame is fitted jointly (:func:`refine`). How many
Gaussians, per sweep and per pixel, is chosen by BIC (:func:`bic`: our choice, not the paper's).
Names: ``a`` weights, ``mu`` centres ``(row, col)`` in texels, ``Sigma`` covariances, ``w`` the stripe's std.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from .chuang_lm import levenberg_marquardt
from .chuang_pairs import pair_candidates, responses

#: (The lobes' fit has no directions.)
_NO_U = np.zeros((0, 2))
#: Unit direction (row, column) of each sweep angle: the stripe moves along it.
DIRECTIONS = {0: (1.0, 0.0), 90: (0.0, 1.0), 45: (2**-0.5, 2**-0.5), 135: (2**-0.5, -(2**-0.5))}
#: Smallest Gaussian std fitted (texels): a point source is a third of a texel wide, so that sampling
#: its mass at cell centres still finds it.
MIN_STD = 0.3
#: Evaluations per parameter a fit may take (SciPy's default: 100). A fit still moving by then wanders over a
#: flat misfit (a Gaussian drifting off the monitor, a second one collapsing onto the first): on 100 sphere
#: pixels such fits took 85% of the time, and a cap of 20 left 99 of them unchanged (docs/methods/chuang.md).
MAX_EVALS = 20
#: A candidate pairing is kept when NNLS gives it at least this fraction of the candidates' total weight.
KEEP = 0.02
#: The fits stop when a step changes the misfit or the parameters by less than this fraction (SciPy's
#: ``ftol``/``xtol``; its default 1e-8 polishes the noise at several times the cost, and the tests' recovered
#: Gaussians are the same at either).
TOL = 1e-4


def response(params: np.ndarray, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """``z(s)`` of Gaussians ``params`` ``(G, 6)`` = ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)`` at every frame."""
    z = np.zeros(len(s))
    for a, mr, mc, srr, src, scc in params:
        m = u[:, 0] * mr + u[:, 1] * mc
        v = u[:, 0] ** 2 * srr + 2 * u[:, 0] * u[:, 1] * src + u[:, 1] ** 2 * scc
        t = w**2 + np.maximum(v, 0.0)
        z += a * w / np.sqrt(t) * np.exp(-((s - m) ** 2) / (2 * t))
    return z


def nearest_pd(S: np.ndarray) -> np.ndarray:
    """``S`` symmetrised, its eigenvalues raised to at least ``MIN_STD^2``."""
    lam, V = np.linalg.eigh((S + S.T) / 2)
    return (V * np.maximum(lam, MIN_STD**2)) @ V.T


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(np.clip(x - x.max(), -60, 0))
    return e / e.sum()


def unpack(x: np.ndarray, G: int) -> np.ndarray:
    """Unconstrained ``x`` -> Gaussians: Cholesky factors keep ``Sigma`` positive, a softmax the weights
    positive and summing to 1 (``x``: 5 entries per Gaussian, then ``G - 1`` log-weights against the last)."""
    a = _softmax(np.concatenate([x[5 * G:], [0.0]]))
    out = []
    for g in range(G):
        mr, mc, l1, l21, l2 = x[5 * g:5 * g + 5]
        # the optimiser may probe far out: clipped, a std stays finite (e^8 ~ 3000 texels)
        L = np.array([[np.exp(np.clip(l1, -20, 8)) + MIN_STD, 0.0], [l21, np.exp(np.clip(l2, -20, 8)) + MIN_STD]])
        S = L @ L.T
        out.append([a[g], mr, mc, S[0, 0], S[0, 1], S[1, 1]])
    return np.array(out)


def pack(params: np.ndarray) -> np.ndarray:
    """The inverse of :func:`unpack` (weights floored at ``1e-9``)."""
    x = []
    for _, mr, mc, srr, src, scc in params:
        L = np.linalg.cholesky(nearest_pd(np.array([[srr, src], [src, scc]])))
        x += [mr, mc, np.log(max(L[0, 0] - MIN_STD, 1e-6)), L[1, 0], np.log(max(L[1, 1] - MIN_STD, 1e-6))]
    a = np.maximum(params[:, 0], 1e-9)
    return np.array(x + list(np.log(a[:-1] / a[-1])))


def jacobian(x: np.ndarray, G: int, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """``d z(s) / d x`` ``(J, len(x))`` for :func:`unpack`'s parameters (the chain rule through
    ``m = u . mu``, ``t = w^2 + u^T L L^T u`` and the softmax): the reference the compiled fit's Jacobian
    (:mod:`extract.chuang_lm`) is tested against."""
    params = unpack(x, G)
    out = np.zeros((len(s), len(x)))
    ts = np.stack([u[:, 0] ** 2, 2 * u[:, 0] * u[:, 1], u[:, 1] ** 2], axis=1)
    fs = []
    for g in range(G):
        a, mr, mc, srr, src, scc = params[g]
        l1, L21, l2 = x[5 * g + 2:5 * g + 5]
        L11, L22 = np.exp(np.clip(l1, -20, 8)) + MIN_STD, np.exp(np.clip(l2, -20, 8)) + MIN_STD
        m = u[:, 0] * mr + u[:, 1] * mc
        t = w**2 + ts @ np.array([srr, src, scc])
        f = a * w / np.sqrt(t) * np.exp(-((s - m) ** 2) / (2 * t))
        fs.append(f)
        dm = f * (s - m) / t
        dt = f * (-1 / (2 * t) + (s - m) ** 2 / (2 * t**2))
        # t's derivatives by S_rr, S_rc, S_cc, then by L11, L21, L22
        dL11 = ts @ np.array([2 * L11, L21, 0.0])
        dL21 = ts @ np.array([0.0, L11, 2 * L21])
        dL22 = ts @ np.array([0.0, 0.0, 2 * L22])
        grow = lambda v: np.exp(v) if -20 < v < 8 else 0.0  # noqa: E731  (the clip is flat outside)
        out[:, 5 * g:5 * g + 5] = np.stack([dm * u[:, 0], dm * u[:, 1], dt * dL11 * grow(l1), dt * dL21,
                                            dt * dL22 * grow(l2)], axis=1)
    total = np.sum(fs, axis=0)
    for k in range(G - 1):  # softmax: d a_g / d x_k = a_g (delta_gk - a_k)
        out[:, 5 * G + k] = fs[k] - params[k, 0] * total
    return out


def moments(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float) -> np.ndarray:
    """One Gaussian ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)`` from each direction's response moments.

    Per direction ``d``: the mean position ``m_d = u_d . mu`` and the variance
    less the stripe's ``v_d = u_d^T Sigma u_d``; least squares over the directions.
    """
    rows_m, rhs_m, rows_v, rhs_v = [], [], [], []
    for d, _, m, var in direction_moments(z, u, s):
        rows_m.append(d)
        rhs_m.append(m)
        rows_v.append([d[0] ** 2, 2 * d[0] * d[1], d[1] ** 2])
        rhs_v.append(max(var - w**2, MIN_STD**2))
    if len(rows_m) < 2:
        return np.array([1.0, 0, 0, MIN_STD**2, 0, MIN_STD**2])
    mu = np.linalg.lstsq(np.array(rows_m), np.array(rhs_m), rcond=None)[0]
    srr, src, scc = np.linalg.lstsq(np.array(rows_v), np.array(rhs_v), rcond=None)[0]
    S = nearest_pd(np.array([[srr, src], [src, scc]]))
    return np.array([1.0, mu[0], mu[1], S[0, 0], S[0, 1], S[1, 1]])


def directions(u: np.ndarray):
    """``(direction, its frames)`` of each sweep direction among the frames' ``u``, in ``np.unique(u, axis=0)``'s
    order (rows sorted), found as complex numbers: a row-wise unique cost a tenth of a pixel's fit."""
    key = u[:, 0] + 1j * u[:, 1]
    for d in np.unique(key):
        yield np.array([d.real, d.imag]), key == d


def direction_moments(z: np.ndarray, u: np.ndarray, s: np.ndarray):
    """Per sweep direction with any light: ``(direction, its frames, mean position, variance)`` of the response."""
    for d, sel in directions(u):
        zz = np.maximum(z[sel], 0.0)
        if zz.sum() <= 0:
            continue
        m = (zz * s[sel]).sum() / zz.sum()
        yield d, sel, m, (zz * (s[sel] - m) ** 2).sum() / zz.sum()


def window(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float, spread: float = 5.0) -> np.ndarray:
    """The frames worth fitting: per direction, within ``spread`` response stds of its moment mean
    (elsewhere data and model are both ~0; a sweep of thousands of frames shrinks to a few hundred)."""
    keep = np.zeros(len(s), dtype=bool)
    for _, sel, m, var in direction_moments(z, u, s):
        keep[sel] = np.abs(s[sel] - m) <= spread * np.sqrt(max(var, w**2))
    return keep if keep.sum() >= 12 else np.ones(len(s), dtype=bool)


def bic(r: np.ndarray, k: int, floor: float) -> float:
    """Schwarz's criterion ``n log(sigma^2) + k log n`` of residuals ``r`` for ``k`` parameters, with
    ``sigma^2 = max(|r|^2 / n, floor^2)``: below ``floor`` (the model's own error, e.g. a texel-sampled
    Gaussian against the closed form) a further Gaussian buys nothing."""
    n = len(r)
    return n * np.log(max(float(r @ r) / n, floor**2, 1e-300)) + k * np.log(n)


def _peak(r: np.ndarray, s: np.ndarray, tmin: float) -> list:
    """A 1-D lobe ``(A, m, t)`` started at ``r``'s highest sample, its variance from the half-maximum width."""
    j = int(np.argmax(r))
    lo, hi = j, j
    while lo > 0 and r[lo - 1] >= r[j] / 2:
        lo -= 1
    while hi < len(r) - 1 and r[hi + 1] >= r[j] / 2:
        hi += 1
    return [r[j], s[j], max(((s[hi] - s[lo]) / 2.355) ** 2, tmin)]


def fit_sweep(z: np.ndarray, s: np.ndarray, w: float, max_lobes: int, floor: float) -> np.ndarray:
    """One sweep's response as a sum of 1-D Gaussians ``A exp(-(s - m)^2 / (2 t))``: rows ``(A, m, t)``.

    Lobes are added one at a time at the residual's peak and all refitted; their number is the one BIC
    prefers (at most ``max_lobes``). ``t >= w^2 + MIN_STD^2``: no lobe is narrower than the stripe.
    """
    order = np.argsort(s)
    z, s = z[order], s[order]
    tmin, top = w**2 + MIN_STD**2, max(float(z.max()), 1e-12)

    best, best_b, start = np.zeros((0, 3)), bic(z, 0, floor * top), [_peak(z, s, tmin)]
    for K in range(1, max_lobes + 1):
        x0 = np.array(start, dtype=float).ravel()
        lo = np.tile([0.0, -np.inf, tmin], K)
        x0 = np.maximum(x0, lo + 1e-9)
        x, fun, _ = levenberg_marquardt(1, x0, lo, np.full(3 * K, np.inf), 0, _NO_U, s, w, z, MIN_STD,
                                        MAX_EVALS * len(x0), TOL, TOL)
        b = bic(fun, 3 * K, floor * top)
        if b >= best_b:
            break
        best, best_b = x.reshape(-1, 3), b
        r = -fun
        if r.max() <= floor * top:  # nothing left above the floor to start another lobe on
            break
        start = [*best.tolist(), _peak(r, s, tmin)]
    return best


def candidates(lobes: dict, w: float) -> list[np.ndarray]:
    """2-D Gaussians ``(1, mu_r, mu_c, S_rr, S_rc, S_cc)`` from pairs of lobes of two sweeps.

    ``lobes`` maps each direction ``u`` (a tuple) to its :func:`fit_sweep` rows. A lobe of ``u_i`` at ``m_p``
    and one of ``u_j`` at ``m_q`` put a centre where ``u_i . mu = m_p`` and ``u_j . mu = m_q``; its
    covariance comes from their variances ``t - w^2 = u^T Sigma u`` and from the lobe of every other sweep
    that lies at the centre's projection (within 2 of its stds), which fixes the orientation. Every pair of
    sweeps is used, so two Gaussians told apart by one sweep only are still proposed; near-duplicate centres
    (within half a texel) are proposed once.
    """
    dirs = [d for d in lobes if len(lobes[d])]
    if not dirs:
        return []
    # compiled (extract/chuang_pairs.py): numpy's per-call overhead on the 2 x 2 and 3 x 3 systems was a
    # quarter of the extraction
    first = np.cumsum([0] + [len(lobes[d]) for d in dirs])
    out = pair_candidates(np.array(dirs, dtype=float), np.concatenate([lobes[d] for d in dirs]).astype(float),
                          first, float(w), MIN_STD)
    return list(out)


def match(cands: list[np.ndarray], z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float, m: int) -> np.ndarray:
    """The candidates every frame confirms: one non-negative least-squares fit of all their responses to ``z``
    (a pairing the other sweeps do not see gets no weight); the ``m`` strongest of those holding at least
    ``KEEP`` of the weight, weights renormalised, strongest first."""
    Phi = responses(np.array(cands), np.ascontiguousarray(u, np.float64), s, float(w))
    a = nnls(Phi, z, maxiter=50 * len(cands))[0]
    order = [i for i in np.argsort(-a) if a[i] > KEEP * max(a.sum(), 1e-300)][:m]
    out = np.array([cands[i] for i in order]).reshape(-1, 6)
    out[:, 0] = a[order] / max(a[order].sum(), 1e-300)
    return out


def refine(start: np.ndarray, z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float):
    """Every parameter of ``len(start)`` Gaussians fitted to all frames (compiled Levenberg-Marquardt,
    analytic Jacobian: :mod:`extract.chuang_lm`): ``(Gaussians, residuals)``."""
    G, x0 = len(start), pack(start)
    free = np.full(len(x0), np.inf)
    x, r, _ = levenberg_marquardt(0, x0, -free, free, G, np.ascontiguousarray(u, np.float64), s, w, z, MIN_STD,
                                  MAX_EVALS * len(x0), TOL, TOL)
    return unpack(x, G), r


def fit_pixel(z: np.ndarray, u: np.ndarray, s: np.ndarray, w: float, *, max_gaussians: int = 3,
              second: float = 0.05, floor: float = 0.003):
    """One pixel's Gaussians (rows ``(a, mu_r, mu_c, S_rr, S_rc, S_cc)``, 1 to ``max_gaussians``) and the
    relative misfit ``|z - z_fit| / |z|``.

    One Gaussian from the response moments first; where it leaves a relative misfit at most ``second`` it is
    kept (most pixels: no sweep fits). Otherwise each sweep is fitted by 1-D lobes, paired into candidates,
    matched to all frames, and 2 .. ``max_gaussians`` Gaussians are refined from the strongest matches; BIC,
    its residual std floored at ``floor`` times the pixel's peak response, picks the number.
    """
    keep = window(z, u, s, w)
    z, u, s = z[keep], u[keep], s[keep]
    norm, top = max(np.linalg.norm(z), 1e-12), max(float(z.max()), 1e-12)
    best, r = refine(moments(z, u, s, w)[None], z, u, s, w)
    if max_gaussians == 1 or np.linalg.norm(r) / norm <= second:
        return best, np.linalg.norm(r) / norm
    best_b = bic(r, 5, floor * top)
    lobes = {}
    for d, sel in directions(u):
        lobes[tuple(d)] = fit_sweep(z[sel], s[sel], w, max_gaussians, floor)
    cands = candidates(lobes, w)
    start = match(cands, z, u, s, w, max_gaussians) if len(cands) > 1 else np.zeros((0, 6))
    for G in range(2, len(start) + 1):
        sub = start[:G].copy()
        sub[:, 0] /= sub[:, 0].sum()
        params, rG = refine(sub, z, u, s, w)
        b = bic(rG, 6 * G - 1, floor * top)
        if b < best_b:
            best, r, best_b = params, rG, b
    return best, np.linalg.norm(r) / norm
