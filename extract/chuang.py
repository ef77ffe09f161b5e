"""Chuang et al.'s environment matting extensions (SIGGRAPH 2000): oriented Gaussians from swept stripes.

Each pixel's transport is a sum of up to ``m`` oriented 2-D Gaussians on the backdrop (Section 3's weighting
function), ``W(x) = sum_i a_i N(x; mu_i, Sigma_i)`` with ``sum_i a_i = 1``. Its backdrops sweep a Gaussian
stripe of std ``w`` across the monitor, by default in the paper's three directions: horizontal, vertical and
one diagonal (``acquisition.plan.make_sweep_plan``). A pixel records ``C = F + rho z`` in front of each stripe;
:mod:`extract.chuang_fit` fits its Gaussians to ``z``: per-sweep 1-D fits, their lobes paired across sweeps,
a joint nonlinear fit, the number of Gaussians by BIC.

The matte holds each Gaussian as boxes (:mod:`extract.boxes`) on a grid of
``f x f`` texel cells, ``f`` the power of two at most its smallest std, over
``+-3`` std (the Gaussian's mass in each cell): a composite is then the
Gaussian-weighted mean of the background, as the paper composites.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envmatte.acquisition import backdrops
from envmatte.acquisition.plan import make_sweep_plan
from envmatte.errors import AcquisitionError
from envmatte.registry import Parameter

from . import mask as mask_mod
from .chuang_fit import DIRECTIONS, MIN_STD, fit_pixel, response  # noqa: F401  (response: the model, for its users)
from .chuang_pairs import eigen2
from .matte import EnvironmentMatte
from .params import check_fraction, check_positive
from .stream import ambient_frames, stream_pixels

#: Most cells a Gaussian's boxes are evaluated on: a fit that ran off to a huge, thin Gaussian (std far
#: beyond the monitor along one axis, texel-thin along the other) gets coarser cells instead of exhausting
#: memory (a 256 x 256 sphere was killed for it at 19.7 GB).
MAX_CELLS = 2**18


def sweep_angles(value) -> tuple[int, ...]:
    """The sweep directions a plan is given: ``"0,90,45"`` or a list of angles, each one of
    ``acquisition.backdrops.SWEEP_ANGLES``, at least three of them distinct (``Sigma`` has three entries).

    Raises
    ------
    ValueError
        Naming the offending value.
    """
    try:
        angles = tuple(int(a) for a in (value.split(",") if isinstance(value, str) else value))
    except (TypeError, ValueError):
        angles = ()
    if len(set(angles)) < 3 or len(set(angles)) != len(angles) or set(angles) - set(backdrops.SWEEP_ANGLES):
        msg = (f"angles must list at least 3 distinct sweep directions of {backdrops.SWEEP_ANGLES} "
               f"(e.g. '0,90,45'), got {value!r}")
        raise ValueError(msg)
    return angles


def sweep_plan(n: int, seed: int = 0, angles: str = "0,90,45", width: float = 4.0, step: float = 2.0):
    """The method's plan: :func:`acquisition.plan.make_sweep_plan` along ``angles`` (:func:`sweep_angles`)."""
    return make_sweep_plan(n, angles=sweep_angles(angles), width=width, step=step)


#: The method's parameters (its registry entry, :data:`extract.methods.CHUANG`): the sweeps, then the fit.
PARAMETERS = (
    Parameter("angles", "0,90,45", "sweep directions in degrees (0: down the rows, 90: along the columns, 45 / 135: "
              "the diagonals); '0,45,90,135' until issue 30", "capture", check=sweep_angles),
    Parameter("width", 4.0, "std of the swept Gaussian stripe, in texels", "capture"),
    Parameter("step", 2.0, "texels between successive stripe positions (1.5 until issue 30)", "capture"),
    Parameter("max_gaussians", 3, "most oriented Gaussians per pixel (the paper's m; BIC picks how many; 2 until "
              "issue 30)", check=check_positive("max_gaussians")),
    Parameter("second", 0.05, "relative misfit of one Gaussian above which more are tried",
              check=check_fraction("second")),
    Parameter("floor", 0.003, "model error, a fraction of a pixel's peak response, below which BIC counts no misfit",
              check=check_fraction("floor")),
    Parameter("max_boxes", 256, "cells kept per pixel to hold its Gaussians", check=check_positive("max_boxes")))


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


def gaussian_boxes(params: np.ndarray, n: int, R: int):
    """Gaussians as boxes: cells of ``f`` texels (``f`` a power of two <= the smallest std) over +-3 std,
    each holding the Gaussian's mass there (evaluated at the cell centre); the ``R`` strongest on the
    monitor, renormalised (``rho`` measures the monitor's light: a pixel's ``W`` sums to 1 over it).

    A fitted ``Sigma`` is positive (a Cholesky factor whose diagonal is at least ``MIN_STD``), but a long
    off-diagonal factor makes it a needle whose narrow variance rounds to zero or below: the variances are
    taken no narrower than ``MIN_STD`` (the fit's own floor) along any direction, and the density from the
    eigenvectors, not from ``inv(Sigma)`` (singular there: the extraction stopped; or NaN weights). Compiled
    (:func:`_boxes`): in numpy, a pixel's few small arrays cost 1.5 ms, a sixth of the extraction.
    """
    idx, wts = _boxes(np.ascontiguousarray(params, np.float64), int(n), int(R), MIN_STD**2, MAX_CELLS)
    out_i = np.full((R, 4), -1, np.int32)
    out_w = np.zeros(R, np.float32)
    out_i[:len(idx)] = idx
    out_w[:len(wts)] = wts
    return out_i, out_w


@njit(cache=True, nogil=True)
def _boxes(params, n, R, floor, max_cells):
    """:func:`gaussian_boxes`' cells: ``(at most R, 4)`` boxes and their weights, strongest first."""
    G = len(params)
    fs, spans = np.empty(G, np.int64), np.empty((G, 4), np.int64)
    lams, vecs = np.empty((G, 2)), np.empty((G, 2, 2))
    total = 0
    for g in range(G):
        mr, mc, srr, scc = params[g, 1], params[g, 2], params[g, 3], params[g, 5]
        small, big, V = eigen2(srr, params[g, 4], scc)
        lams[g, 0], lams[g, 1], vecs[g] = max(small, floor), max(big, floor), V
        f = int(2.0 ** np.floor(np.log2(max(1.0, np.sqrt(lams[g, 0])))))
        hr, hc = 3.0 * np.sqrt(srr), 3.0 * np.sqrt(scc)
        while (2.0 * hr / f + 2.0) * (2.0 * hc / f + 2.0) > max_cells:
            f *= 2
        fs[g] = f
        spans[g, 0], spans[g, 1] = int(np.floor((mr - hr) / f)), int(np.floor((mr + hr) / f)) + 1
        spans[g, 2], spans[g, 3] = int(np.floor((mc - hc) / f)), int(np.floor((mc + hc) / f)) + 1
        total += max(spans[g, 1] - spans[g, 0], 0) * max(spans[g, 3] - spans[g, 2], 0)
    idx, wts = np.empty((total, 4), np.int64), np.empty(total)
    count = 0
    for g in range(G):
        a, mr, mc, f = params[g, 0], params[g, 1], params[g, 2], fs[g]
        v00, v01, v10, v11 = vecs[g, 0, 0], vecs[g, 0, 1], vecs[g, 1, 0], vecs[g, 1, 1]
        mass, start = 0.0, count
        for i in range(spans[g, 0], spans[g, 1]):
            r0 = i * f
            dr = r0 + (f - 1) / 2.0 - mr
            for j in range(spans[g, 2], spans[g, 3]):
                c0 = j * f
                dc = c0 + (f - 1) / 2.0 - mc
                p0, p1 = dr * v00 + dc * v01, dr * v10 + dc * v11
                e = np.exp(-(p0 * p0 / lams[g, 0] + p1 * p1 / lams[g, 1]) / 2.0)
                mass += e
                r1, c1 = min(r0 + f, n), min(c0 + f, n)
                if r1 > max(r0, 0) and c1 > max(c0, 0):  # cells off the monitor: rho counts its light only
                    idx[count, 0], idx[count, 1], idx[count, 2], idx[count, 3] = max(r0, 0), r1, max(c0, 0), c1
                    wts[count] = e
                    count += 1
        scale = a / max(mass, 1e-300)
        for k in range(start, count):
            wts[k] *= scale
    keep = np.argsort(-wts[:count], kind="mergesort")[:R]
    kept = wts[keep]
    return idx[keep], kept / max(kept.sum(), 1e-300)


def extract_gaussians(acq, fg: np.ndarray, *, max_gaussians: int, second: float, floor: float, max_boxes: int,
                      progress: bool = True, workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Chuang et al.'s matte of the foreground pixels ``fg`` (see the module docstring).

    Reads the acquisition's frames and frame entries only: ``F`` and ``rho`` from its black and solid
    frames, ``z = (C - F) / rho`` from its swept stripes, fitted per pixel and channel
    (:func:`extract.chuang_fit.fit_pixel`); ``meta['gaussians']`` is the fraction of fitted pixels and
    channels with each number of Gaussians.
    """
    idx, u, s, w = sweep_frames(acq.entries)
    black, solid, b = ambient_frames(acq.entries)
    n, R, M = int(acq.manifest["n"]), int(max_boxes), int(max_gaussians)

    def solve(sig):
        P, C, _ = sig.shape
        out = {"box_index": np.full((P, C, R, 4), -1, np.int32), "box_weight": np.zeros((P, C, R), np.float32),
               "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool),
               "gaussians": np.zeros((P, C), np.int8)}
        for ch in range(C):
            F, rho = mask_mod.ambient_and_attenuation(sig[:, ch, black], sig[:, ch, solid], b)
            for p in np.flatnonzero(rho > 0):  # no light from the backdrop: W = 0
                z = (sig[p, ch, idx] - F[p]) / rho[p]
                params, res = fit_pixel(z, u, s, w, max_gaussians=M, second=second, floor=floor)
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
    fitted = counts[counts > 0]
    meta = {"m": len(idx), "max_gaussians": M,
            "gaussians": {str(g): float((fitted == g).mean()) if fitted.size else 0.0 for g in range(1, M + 1)}}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
