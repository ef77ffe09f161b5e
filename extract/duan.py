"""Duan et al.'s compressive environment matting in the spatial domain (ICME 2011; The Visual Computer 2014).

Random on/off block backdrops; each pixel's transport over the backdrop's
blocks is recovered by sparse reconstruction with a group-clustering prior
(DGS, :mod:`extract.solvers.dgs`, over a 2-D grid of blocks instead of a
line of frequencies), hierarchically:

1. **coarse**: ``M_c`` patterns over a ``G x G`` grid. A pixel records, after
   removing its mean ``F + rho / 2``, ``y_j = sum_b rho w_b (phi_jb - 1/2)``
   for the weights ``w_b`` its transport puts on block ``b``; AdaDGS recovers
   the (non-negative, clustered) ``rho w``; the strongest blocks become the
   pixel's candidates.
2. **fine**: ``M_f`` patterns over the ``G f x G f`` grid that splits every
   coarse block into ``f x f``. Only the fine blocks inside a pixel's
   candidate coarse blocks are unknowns (one measurement matrix per pixel:
   :class:`~extract.operators.BlockOperator`); AdaDGS again.

The matte is the fine blocks' weights as boxes (:mod:`extract.boxes`): blocky
by construction, as the paper says. Choices the papers leave open, and ours
(``docs/methods/duan.md``): on/off patterns with probability 1/2; negative
weights clipped to 0; coarse candidates the ``max_coarse`` strongest blocks
above ``coarse_threshold`` times the strongest; fine blocks below
``threshold`` times a pixel's strongest dropped (the rule of Qian et al.'s
Section 4.3.2), the ``max_boxes`` strongest kept.
"""

from __future__ import annotations

import numpy as np

from envmatte.acquisition import plan as plan_mod
from envmatte.errors import AcquisitionError

from . import boxes, weights
from . import mask as mask_mod
from .frequency import noise_floor
from .matte import EnvironmentMatte
from .operators import BlockOperator
from .solvers import adadgs
from .stream import ambient_frames, stream_pixels

#: Fine-level pixels solved together (each holds its own M_f x candidates matrix), at most.
FINE_BATCH = 128
#: Memory a fine batch may take: each pixel holds its ``M_f x K`` matrix and the solver a ``K x K`` Gram
#: block (``K`` its fine unknowns; three copies counted). At the defaults (K = 256) all 128 pixels fit; at
#: ``max_coarse = 16``, ``fine = 16`` (K = 4096) and 1200 fine patterns 128 pixels took over 24 GB and were
#: killed (sweeps/duan-limits.toml): now 2 at a time.
FINE_BYTES = 2**30


def block_families(entries: list[dict]) -> dict:
    """``{'coarse': (frame positions, G, patterns (M, G*G)), 'fine': ...}`` of an acquisition's block frames.

    Raises
    ------
    AcquisitionError
        If a level is missing, mixes grids, or the fine grid does not refine the coarse one.
    """
    out = {}
    for level in ("coarse", "fine"):
        idx = [i for i, e in enumerate(entries) if e.get("family") == "blocks" and e.get("level") == level]
        if not idx:
            msg = f"method 'duan' needs {level} block frames (family 'blocks', level {level!r}); the acquisition has none"
            raise AcquisitionError(msg)
        grids = {int(entries[i]["blocks"]) for i in idx}
        if len(grids) != 1:
            msg = f"the {level} block frames mix grids {sorted(grids)}"
            raise AcquisitionError(msg)
        G = grids.pop()
        patterns = np.stack([plan_mod.profile(entries[i], 0)[1].ravel() for i in idx])
        out[level] = (np.array(idx), G, patterns)
    Gc, Gf = out["coarse"][1], out["fine"][1]
    if Gf % Gc:
        msg = f"the fine block grid ({Gf}) must split each coarse block ({Gc} per side) evenly"
        raise AcquisitionError(msg)
    return out


def candidates(xc: np.ndarray, Gc: int, f: int, max_coarse: int, threshold: float):
    """Each pixel's fine-block candidates: the fine blocks of its strongest coarse blocks.

    Returns ``(cand, valid)``, both ``(P, max_coarse * f * f)``: flat indices on
    the ``Gc f`` grid (laid out as ``(max_coarse, f, f)``), and which are real.
    """
    P = len(xc)
    w = np.maximum(xc, 0.0)
    C = min(max_coarse, w.shape[1])
    top = np.argsort(-w, axis=1)[:, :C]  # (P, C) strongest coarse blocks, strongest first
    strong = np.take_along_axis(w, top, 1)
    ok = (strong > 0) & (strong >= threshold * strong[:, :1])
    R, Cc = top // Gc, top % Gc
    i, j = np.meshgrid(np.arange(f), np.arange(f), indexing="ij")
    rows = R[:, :, None, None] * f + i  # (P, C, f, f)
    cols = Cc[:, :, None, None] * f + j
    cand = (rows * (Gc * f) + cols).reshape(P, -1)
    valid = np.repeat(ok, f * f, axis=1)
    return cand, valid


def fine_boxes(x: np.ndarray, cand: np.ndarray, Gf: int, n: int, threshold: float, R: int):
    """Fine-block weights -> the ``R`` strongest boxes per pixel, weights summing to 1 (Section 4.3.2's rule)."""
    w = weights.normalise_threshold(np.maximum(x, 0.0), threshold)
    idx, val = weights.top(w, min(R, w.shape[1]))
    block = np.take_along_axis(cand, np.maximum(idx, 0), axis=1)
    s = n // Gf
    r0, c0 = (block // Gf) * s, (block % Gf) * s
    box = np.full((len(x), R, 4), -1, np.int32)
    box[:, :idx.shape[1]] = np.stack([r0, r0 + s, c0, c0 + s], axis=-1)
    box[:, :idx.shape[1]][idx < 0] = -1
    out = np.zeros((len(x), R), np.float32)
    out[:, :idx.shape[1]] = val
    return box, out


def _noise(y: np.ndarray, level: np.ndarray, rho: np.ndarray, model):
    """Each pixel's relative residual the noise alone leaves (None without a noise model)."""
    return None if model is None else noise_floor(y, level, model, rho)


def solve_batch(sig: np.ndarray, fams: dict, ambient: tuple, n: int, opts: dict) -> dict:
    """Boxes of a batch of pixels ``(P, c, frames)``, every channel: the coarse fit, then the fine fit."""
    black, solid, b = ambient
    ic, Gc, Phi_c = fams["coarse"]
    jf, Gf, Phi_f = fams["fine"]
    f = Gf // Gc
    P, C, _ = sig.shape
    R = opts["max_boxes"]
    out = {"box_index": np.full((P, C, R, 4), -1, np.int32), "box_weight": np.zeros((P, C, R), np.float32),
           "residual": np.zeros((P, C, 2), np.float32), "capped": np.zeros((P, C, 2), bool)}
    coarse_op = BlockOperator(Phi_c - 0.5, (1, Gc, Gc))  # (M_c, Gc * Gc)
    A_f = Phi_f - 0.5  # (M_f, Gf * Gf)
    for ch in range(C):
        s = sig[:, ch]
        F, rho = mask_mod.ambient_and_attenuation(s[:, black], s[:, solid], b)
        dc = (F + rho / 2)[:, None]
        yc = s[:, ic] - dc
        rc = adadgs(coarse_op, yc, noise=_noise(yc, dc[:, 0], rho, opts["noise"]), **opts["solver_options"])
        cand, valid = candidates(rc.X, Gc, f, opts["max_coarse"], opts["coarse_threshold"])
        K = cand.shape[1]
        step = int(min(FINE_BATCH, max(1, FINE_BYTES // (3 * 8 * (len(jf) * K + K * K)))))
        for p0 in range(0, P, step):
            sl = slice(p0, p0 + step)
            # each pixel's candidates among the fine grid's columns (its matrix is never formed)
            op = BlockOperator(A_f, (K // (f * f), f, f), cols=np.where(valid[sl], cand[sl], -1))
            yf = s[sl][:, jf] - dc[sl]
            rf = adadgs(op, yf, noise=_noise(yf, dc[sl, 0], rho[sl], opts["noise"]), **opts["solver_options"])
            x = np.where(rho[sl, None] > 0, rf.X, 0.0)  # no light from the backdrop: W = 0
            out["box_index"][sl, ch], out["box_weight"][sl, ch] = fine_boxes(x, cand[sl], Gf, n, opts["threshold"], R)
            out["residual"][sl, ch] = np.stack([rc.residual[sl], rf.residual], axis=1)
            out["capped"][sl, ch] = np.stack([rc.capped[sl], rf.capped], axis=1)
    return out


def extract_blocks(acq, fg: np.ndarray, *, threshold: float, coarse_threshold: float, max_coarse: int,
                   max_boxes: int, solver_options: dict | None, noise=None, progress: bool = True,
                   workers: int | None = None, batch: int | None = None) -> EnvironmentMatte:
    """Duan et al.'s matte of the foreground pixels ``fg`` (see the module docstring)."""
    fams = block_families(acq.entries)
    ambient = ambient_frames(acq.entries)
    n = int(acq.manifest["n"])
    if n % fams["fine"][1]:
        msg = f"the fine block grid ({fams['fine'][1]}) does not tile the n = {n} monitor"
        raise AcquisitionError(msg)
    opts = {"threshold": threshold, "coarse_threshold": coarse_threshold, "max_coarse": int(max_coarse),
            "max_boxes": int(max_boxes), "solver_options": dict(solver_options or {}), "noise": noise}
    extra = {} if batch is None else {"batch": batch}
    F, rho, px, parts = stream_pixels(acq, fg, lambda sig: solve_batch(sig, fams, ambient, n, opts),
                                      desc="extracting (duan)", progress=progress, workers=workers, **extra)
    c = acq.shape[2]
    if not parts:
        idx, wgt = boxes.empty(0, c, int(max_boxes))
        parts = {"box_index": idx, "box_weight": wgt}
    meta = {"m": len(fams["coarse"][0]) + len(fams["fine"][0]), "M": [len(fams["coarse"][0]), len(fams["fine"][0])],
            "blocks": [fams["coarse"][1], fams["fine"][1]]}
    return EnvironmentMatte(mask=fg, F=F, rho=rho, pixels=px, n=n, channels=list(acq.manifest["channels"]),
                            meta=meta, **parts)
