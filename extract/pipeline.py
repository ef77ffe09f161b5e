"""Acquisition -> environment matte: the one public arrow of ``extract``.

Frames are streamed tile by tile (the acquisition's pixel chunks) and solved
in batches of foreground pixels that share one measurement matrix per family.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from simulate.acquisition import Acquisition, AcquisitionError, open_acquisition

from . import mask as mask_mod
from . import phase, weights
from .families import families, phase_q
from .matte import EnvironmentMatte
from .methods import get_method
from .solvers import get_solver

#: Foreground pixels solved together.
BATCH = 4096
#: Lines (rows or columns) kept per pixel.
MAX_LINES = 64


def _index(entries, family, what):
    idx = [i for i, e in enumerate(entries) if e["family"] == family]
    if not idx:
        msg = f"the acquisition has no {family!r} frame, needed for {what}"
        raise AcquisitionError(msg)
    return idx[0]


def _finite(block: np.ndarray, y0: int, x0: int, where: str) -> None:
    bad = ~np.isfinite(block)
    if bad.any():
        y, x, c, f = np.argwhere(bad)[0]
        msg = (f"{where} hold NaN or Inf ({int(bad.sum())} values in this tile; first at pixel "
               f"({y0 + y}, {x0 + x}), channel {c}, frame {f})")
        raise AcquisitionError(msg)


def _tiles(shape, chunks):
    h, w = shape[:2]
    th, tw = chunks[:2]
    for y0 in range(0, h, th):
        for x0 in range(0, w, tw):
            yield y0, min(h, y0 + th), x0, min(w, x0 + tw)


def compute_mask(acq: Acquisition, threshold: float = mask_mod.MASK_THRESHOLD) -> np.ndarray:
    """Object mask from the stripe frames and their backdrop-only references (Section 3)."""
    ref = acq.reference
    ref_entries = acq.manifest.get("reference")
    if ref is None or not ref_entries:
        msg = (f"{acq.path} has no reference frames (reference.zarr): the stripe mask needs the "
               "backdrops captured without the object; use mask='all' to treat every pixel as foreground")
        raise AcquisitionError(msg)
    pairs = mask_mod.stripe_pairs(acq.entries, ref_entries)
    if not pairs:
        msg = f"{acq.path} has no stripe frames with matching references: cannot compute the mask"
        raise AcquisitionError(msg)
    fi, ri = (np.array(x) for x in zip(*pairs, strict=True))
    h, w, _ = acq.shape
    diff = np.zeros((h, w))
    for y0, y1, x0, x1 in _tiles(acq.frames.shape, acq.frames.chunks):
        a = acq.frames[y0:y1, x0:x1][..., fi]
        b = ref[y0:y1, x0:x1][..., ri]
        _finite(a, y0, x0, "frames")
        _finite(b, y0, x0, "reference frames")
        diff[y0:y1, x0:x1] = np.abs(a - b).max(axis=(2, 3))
    return mask_mod.object_mask(diff, threshold)


def extract(acquisition, method: str = "qian", solver: str = "dgs", threshold: float = weights.PAPER_THRESHOLD,
            mask: str | np.ndarray = "stripes", mask_threshold: float = mask_mod.MASK_THRESHOLD,
            max_lines: int = MAX_LINES, batch: int = BATCH, progress: bool = True,
            solver_options: dict | None = None, workers: int | None = None,
            noise: str | dict | None = "auto") -> EnvironmentMatte:
    """Extract an environment matte from an acquisition.

    Parameters
    ----------
    acquisition : path or Acquisition
    method : {'qian', 'dft'}
        The paper's CS method (any ``M``), or Zhu & Yang's DFT method (all ``N`` frames).
    solver : {'dgs', 'fista'}
        Solver of Eq. (3) for ``method='qian'``.
    threshold : float
        ``T`` of Section 4.3.2, relative to each pixel's largest line weight.
    mask : 'stripes', 'all' or ndarray of bool
        The stripe mask of Section 3, every pixel, or a given mask.
    solver_options : dict, optional
        Passed to the solver (e.g. ``{"K": 4}`` or ``{"lam": 0.02}``).
    workers : int, optional
        Pixel batches solved in parallel threads (default: all cores). Each
        thread's BLAS runs single-threaded: the batched small solves scale
        across cores far better than BLAS threads inside one of them.
    noise : 'auto', dict or None
        The camera's noise model (a ``[sensor]`` table, :mod:`simulate.devices`):
        the DGS solver stops growing a pixel's sparsity once its residual is
        down to what that noise alone leaves. ``'auto'`` reads the
        acquisition manifest's ``sensor`` (simulated acquisitions record it;
        pass ``sensor=...`` to ``write_acquisition`` for photographs); None
        fits until the residual stops falling.

    Returns
    -------
    EnvironmentMatte
    """
    t_start = time.perf_counter()
    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    fn = get_method(method)
    if method == "qian":
        get_solver(solver)
    weights.normalise_threshold(np.zeros((1, 1)), threshold)  # validates T up front
    entries = acq.entries
    fams = families(entries)
    Qs = {axis: phase_q(f) for axis, f in fams.items()}
    if method == "dft":
        for fl in fams.values():
            for fam in fl:
                fn(np.zeros((1, fam.M)), fam)  # raises if a family is incomplete
    black = _index(entries, "black", "F (the ambient term)")
    solid = _index(entries, "solid", "rho (the attenuation)")
    b = float(entries[solid].get("value", 1.0))
    if b <= 0:
        msg = f"the solid frame's value must be > 0, got {b}"
        raise AcquisitionError(msg)
    n = fams["row"][0].n
    h, w, c = acq.shape

    if isinstance(mask, str):
        if mask == "stripes":
            fg = compute_mask(acq, mask_threshold)
        elif mask == "all":
            fg = np.ones((h, w), dtype=bool)
        else:
            msg = f"mask must be 'stripes', 'all' or a boolean array, got {mask!r}"
            raise ValueError(msg)
    else:
        fg = np.asarray(mask, dtype=bool)
        if fg.shape != (h, w):
            msg = f"mask has shape {fg.shape}, the acquisition's images are {(h, w)}"
            raise ValueError(msg)
    t_mask = time.perf_counter()

    F = np.zeros((h, w, c), np.float32)
    rho = np.zeros((h, w, c), np.float32)
    pixels, futures = [], []
    pending, pending_px = [], []
    opts = dict(solver_options or {})
    sensor = acq.manifest.get("sensor") if noise == "auto" else noise
    if sensor is not None and not isinstance(sensor, dict):
        msg = f"noise must be 'auto', a sensor table or None, got {noise!r}"
        raise ValueError(msg)
    if sensor is not None:
        from simulate.devices import check_sensor, is_ideal_sensor

        check_sensor(sensor)
        sensor = None if is_ideal_sensor(sensor) or method != "qian" or solver != "dgs" else sensor
    tiles = list(_tiles(acq.frames.shape, acq.frames.chunks))
    workers = max(1, os.cpu_count() or 1) if workers is None else max(1, int(workers))
    pool = ThreadPoolExecutor(workers)
    limits = threadpool_limits(1) if workers > 1 else None
    # enough batches to keep every worker busy, none larger than `batch`
    batch = int(min(batch, max(256, -(-int(fg.sum()) // (2 * workers)))))
    with pool, tqdm(total=int(fg.sum()), desc=f"extracting ({method}" + (f"/{solver})" if method == "qian" else ")"),
                    unit="px", disable=not progress, leave=False) as bar:

        def solve(sig):
            out = _solve(sig, fams, Qs, black, solid, b, fn, solver, opts, threshold, max_lines, n, sensor)
            bar.update(len(sig))
            return out

        def flush():
            futures.append(pool.submit(solve, np.concatenate(pending)))
            pixels.append(np.concatenate(pending_px))
            pending.clear()
            pending_px.clear()
            # bound the batches read ahead of the solvers (memory)
            while sum(not f.done() for f in futures) > 2 * workers:
                next(f for f in futures if not f.done()).result()

        for y0, y1, x0, x1 in tiles:
            tile = acq.frames[y0:y1, x0:x1]
            _finite(tile, y0, x0, "frames")
            F[y0:y1, x0:x1], rho[y0:y1, x0:x1] = mask_mod.ambient_and_attenuation(
                tile[..., black], tile[..., solid], b)
            sel = fg[y0:y1, x0:x1]
            if not sel.any():
                continue
            ys, xs = np.nonzero(sel)
            pending.append(tile[ys, xs].astype(np.float64))  # (p, c, frames)
            pending_px.append((y0 + ys) * w + (x0 + xs))
            if sum(len(p) for p in pending) >= batch:
                flush()
        if pending:
            flush()
        try:
            results = [f.result() for f in futures]
        finally:
            if limits is not None:
                limits.restore_original_limits()

    L = max_lines
    if results:
        cat = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
        px = np.concatenate(pixels)
    else:
        cat = {"row_index": np.zeros((0, c, L), np.int32), "row_weight": np.zeros((0, c, L), np.float32),
               "col_index": np.zeros((0, c, L), np.int32), "col_weight": np.zeros((0, c, L), np.float32),
               "residual": np.zeros((0, c, 2), np.float32), "capped": np.zeros((0, c, 2), bool)}
        px = np.zeros(0, np.int64)
    order = np.argsort(px)
    t_end = time.perf_counter()
    meta = {"method": method, "solver": solver if method == "qian" else None, "threshold": threshold,
            "solver_options": opts, "noise_model": sensor, "k": fams["row"][0].k, "N": fams["row"][0].N,
            "M": [f.M for f in fams["row"]], "m": sum(f.M for fl in fams.values() for f in fl),
            "acquisition": str(acq.path), "foreground_pixels": int(fg.sum()),
            "seconds": {"mask": t_mask - t_start, "solve": t_end - t_mask, "total": t_end - t_start}}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px[order].astype(np.int64),
                            **{k: v[order] for k, v in cat.items()}, n=n,
                            channels=list(acq.manifest["channels"]), meta=meta)


def _noise_floor(y: np.ndarray, level: np.ndarray, sensor: dict) -> np.ndarray:
    """Relative residual ``sqrt(M) sigma / ||y||`` the camera's noise alone leaves in ``y`` (B, M)."""
    from simulate.devices import noise_std

    norm = np.linalg.norm(y, axis=1)
    return np.sqrt(y.shape[1]) * noise_std(level, sensor) / np.where(norm > 0, norm, np.inf)


def _solve(sig, fams, Qs, black, solid, b, fn, solver, opts, T, L, n, sensor=None):
    """Row and column weights of a batch of pixels, every channel: Eqs. (3)/(6)-(8), then (4)."""
    P, C, _ = sig.shape
    out = {"row_index": np.zeros((P, C, min(L, n)), np.int32), "row_weight": np.zeros((P, C, min(L, n)), np.float32),
           "col_index": np.zeros((P, C, min(L, n)), np.int32), "col_weight": np.zeros((P, C, min(L, n)), np.float32),
           "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool)}
    for ch in range(C):
        s = sig[:, ch]
        F, rho = mask_mod.ambient_and_attenuation(s[:, black], s[:, solid], b)
        dc = F + rho / 2  # the patterns' mean: sum_r W_row(r) = 1 and (cos + 1) / 2 averages 1/2
        for a, axis in enumerate(("row", "col")):
            Xq, res, cap = [], [], []
            for fam in fams[axis]:
                y = s[:, fam.index] - dc[:, None]
                extra = {"noise": _noise_floor(y, dc, sensor)} if sensor is not None else {}
                X, r, capped = fn(y, fam, solver=solver, **opts, **extra)
                Xq.append(X)
                res.append(r)
                cap.append(capped)
            alpha = phase.region_weights(np.stack(Xq, axis=-1), Qs[axis])
            lines = phase.rows_from_regions(alpha)
            lines[rho <= 0] = 0.0  # no light reaches the pixel from the backdrop: W = 0
            idx, val = weights.top(weights.normalise_threshold(lines, T), L)
            out[f"{axis}_index"][:, ch], out[f"{axis}_weight"][:, ch] = idx, val
            out["residual"][:, ch, a] = np.max(res, axis=0)
            out["capped"][:, ch, a] = np.any(cap, axis=0)
    return out
