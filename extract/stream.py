"""Reading an acquisition the way every method does: tile by tile, batches of foreground pixels in threads.

Frames are stored in pixel chunks with every frame of a pixel together
(``docs/acquisition-format.md``), so a reader streams tiles, computes ``F``
and ``rho`` for all their pixels (Section 3) and hands the foreground pixels,
every frame and channel, to a method's batch solver: many pixels share one
measurement matrix per family, so a batch costs little more than one pixel.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from contextvars import ContextVar

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from envmatte.errors import AcquisitionError

from . import mask as mask_mod

#: Foreground pixels solved together.
BATCH = 4096
#: Where the pixels are solved, when not on this machine's cores: a runner with ``blockwise`` and ``stream``
#: (:class:`extract.cluster.DaskRunner`), set by :func:`running` around one extraction.
RUNNER: ContextVar = ContextVar("envmatte.extract.runner", default=None)


@contextmanager
def running(runner):
    """Solve every extraction's pixels inside the block with ``runner`` (None: on this machine's cores)."""
    token = RUNNER.set(runner)
    try:
        yield runner
    finally:
        RUNNER.reset(token)


def frame_index(entries: list[dict], family: str, what: str) -> int:
    """Position of the first frame of ``family``; an AcquisitionError says what it was needed for."""
    idx = [i for i, e in enumerate(entries) if e["family"] == family]
    if not idx:
        msg = f"the acquisition has no {family!r} frame, needed for {what}"
        raise AcquisitionError(msg)
    return idx[0]


def ambient_frames(entries: list[dict]) -> tuple[int, int, float]:
    """``(black, solid, b)``: the frames that give ``F`` and ``rho`` (Section 3), and the solid level."""
    black = frame_index(entries, "black", "F (the ambient term)")
    solid = frame_index(entries, "solid", "rho (the attenuation)")
    b = float(entries[solid].get("value", 1.0))
    if b <= 0:
        msg = f"the solid frame's value must be > 0, got {b}"
        raise AcquisitionError(msg)
    return black, solid, b


def check_finite(block: np.ndarray, y0: int, x0: int, where: str) -> None:
    """Raise an AcquisitionError naming the first NaN or Inf of a ``(h, w, c, frames)`` tile."""
    bad = ~np.isfinite(block)
    if bad.any():
        y, x, c, f = np.argwhere(bad)[0]
        msg = (f"{where} hold NaN or Inf ({int(bad.sum())} values in this tile; first at pixel "
               f"({y0 + y}, {x0 + x}), channel {c}, frame {f})")
        raise AcquisitionError(msg)


def tiles(shape, chunks):
    """``(y0, y1, x0, x1)`` of every chunk-aligned tile of an image stack."""
    h, w = shape[:2]
    th, tw = chunks[:2]
    for y0 in range(0, h, th):
        for x0 in range(0, w, tw):
            yield y0, min(h, y0 + th), x0, min(w, x0 + tw)


def read_tile(acq, y0: int, y1: int, x0: int, x1: int, where: str = "frames") -> np.ndarray:
    """The frames (or ``where='reference frames'``) of a tile, checked finite."""
    tile = np.asarray((acq.frames if where == "frames" else acq.reference)[y0:y1, x0:x1])
    check_finite(tile, y0, x0, where)
    return tile


def stripe_difference(acq, y0: int, y1: int, x0: int, x1: int, fi, ri, levels: bool) -> np.ndarray:
    """A tile's largest difference between the stripe frames ``fi`` and their references ``ri``: per stripe
    pair ``(h, w, pairs)`` with ``levels``, else over them ``(h, w, 1)``."""
    a = read_tile(acq, y0, y1, x0, x1)[..., fi]
    b = read_tile(acq, y0, y1, x0, x1, "reference frames")[..., ri]
    d = np.abs(a - b).max(axis=2).astype(np.float32)
    return d if levels else d.max(axis=2, keepdims=True)


def blockwise(acq, fn, depth: int, *args) -> np.ndarray:
    """``fn(acq, y0, y1, x0, x1, *args)`` (an ``(y1 - y0, x1 - x0, depth)`` float32 array) over every tile,
    as one ``(h, w, depth)`` image: here, tile by tile, or on the :data:`RUNNER`."""
    if RUNNER.get() is not None:
        return RUNNER.get().blockwise(acq, fn, depth, *args)
    h, w, _ = acq.shape
    out = np.zeros((h, w, depth), np.float32)
    for y0, y1, x0, x1 in tiles(acq.frames.shape, acq.frames.chunks):
        out[y0:y1, x0:x1] = fn(acq, y0, y1, x0, x1, *args)
    return out


def compute_mask(acq, threshold: float = mask_mod.MASK_THRESHOLD) -> np.ndarray:
    """Object mask from the stripe frames and their backdrop-only references (Section 3); for a camera the
    import found moving, over the stripe levels whose passes agree on the background
    (:func:`extract.mask.agreeing`)."""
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
    # each stripe level's difference only when the camera moved (then only the levels both passes agree on
    # away from the object count); else their largest, a 20th of the memory
    moved = mask_mod.camera_moved(acq.manifest)
    diff = blockwise(acq, stripe_difference, len(pairs) if moved else 1, fi, ri, moved).astype(np.float64)
    resolved = (mask_mod.agreeing(diff, [int(ref_entries[r]["level"]) for r in ri], threshold) if moved
                else np.ones(diff.shape[2], bool))
    return mask_mod.object_mask(diff[..., resolved].max(axis=2), threshold)


#: The batch solver a forked worker process runs (set in the parent before the fork: never pickled).
_FORKED_SOLVE = None


def _forked_init(solve) -> None:
    global _FORKED_SOLVE  # one solver per worker process, inherited through the fork
    _FORKED_SOLVE = solve


def _forked_call(sig, px, with_pixels: bool):
    return _FORKED_SOLVE(sig, px) if with_pixels else _FORKED_SOLVE(sig)


def check_workers(workers) -> int:
    """``workers`` as a count of cores (a positive integer), or a ValueError naming it."""
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        msg = f"workers must be a positive integer (cores to work on), got {workers!r}"
        raise ValueError(msg)
    return int(workers)


def _executor(workers: int, processes: bool, solve):
    """Threads, or forked processes for a solver that holds the GIL (where the platform can fork)."""
    if processes and workers > 1 and "fork" in multiprocessing.get_all_start_methods():
        # fork: the workers inherit `solve` and everything it closes over (tables, a first pass's results)
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                   initializer=_forked_init, initargs=(solve,)), True
    return ThreadPoolExecutor(workers), False


def batch_size(total: int, workers: int, batch: int) -> int:
    """Enough batches to keep every worker busy to the end (the last batch's time is the idle tail of the
    others; measured at the paper's scale, qian, two threads: 34.1 s solving in batches of 4096, 31.3 in 2048,
    31.0 in 1024), none larger than ``batch``."""
    return int(min(batch, max(256, -(-total // (16 * workers)))))


def window(px: np.ndarray, out: dict, width: int, bounds: tuple[int, int, int, int]) -> dict:
    """A neighbour pass's view of a first pass's results (:func:`stream_pixels`' ``then``): ``out``'s rows
    for the pixels ``px`` (flat image indices, image ``width`` wide) that lie in ``bounds`` ``(y0, y1, x0,
    x1)``, and ``lookup``: the window's image of those rows (-1 where none)."""
    y0, y1, x0, x1 = bounds
    y, x = px // width, px % width
    sel = np.flatnonzero((y >= y0) & (y < y1) & (x >= x0) & (x < x1))
    lookup = np.full((y1 - y0, x1 - x0), -1, np.int64)
    lookup[y[sel] - y0, x[sel] - x0] = np.arange(len(sel))
    if len(sel) == len(px):  # (the whole image: the results themselves, not a copy of them)
        return {**out, "lookup": lookup}
    return {**{key: v[sel] for key, v in out.items()}, "lookup": lookup}


def stream_pixels(acq, fg: np.ndarray, solve, *, desc: str = "extracting", progress: bool = True,
                  workers: int | None = None, batch: int = BATCH, with_pixels: bool = False,
                  processes: bool = False, then=None):
    """``F``, ``rho`` of every pixel, and ``solve`` over the foreground pixels in batches.

    Parameters
    ----------
    acq : Acquisition
    fg : ndarray of bool, shape (h, w)
    solve : callable
        ``solve(signals)`` with ``signals`` of shape ``(P, c, frames)``
        (float64, every frame of the acquisition in its order) returns a dict
        of arrays whose first axis is the ``P`` pixels. A pixel's results must not depend on the
        other pixels of its batch (batches differ between runs, machines and clusters).
    workers : int, optional
        Batches solved in parallel threads (default: all cores): the cores used. Each thread's
        BLAS runs single-threaded: the batched small solves scale across cores
        far better than BLAS threads inside one of them.
    batch : int
        Largest batch; smaller when that keeps every worker busy.
    with_pixels : bool
        Call ``solve(signals, pixels)`` with the batch's flat pixel indices (for methods that look at a
        pixel's neighbours).
    processes : bool
        Solve in forked worker processes instead of threads: for solvers that hold the GIL (per-pixel
        SciPy calls), which threads cannot run on two cores at once. Batches and results are pickled;
        ``solve`` is inherited through the fork. Threads where the platform cannot fork.
    then : callable, optional
        A neighbour pass over ``solve``'s results: ``then(signals, pixels, first)``, ``first`` the first
        pass's results (:func:`window`) over a window that holds every batch pixel's 8 neighbours, and
        ``pixels`` the batch's flat indices into ``first['lookup']``. Its results are returned (``F`` and
        ``rho`` are the first pass's). Here the window is the whole image; on a cluster each tile's own
        with a one-pixel border, so that the tiles exchange only their borders.

    Returns
    -------
    F, rho : ndarray, shape (h, w, c), float32
    pixels : ndarray of int64, shape (P,)
        Flat indices ``y * w + x`` of the foreground pixels, ascending.
    results : dict
        ``solve``'s outputs (``then``'s, if given), concatenated and ordered like ``pixels``; empty
        when there is no foreground pixel.
    """
    runner = RUNNER.get()
    if runner is not None:
        return runner.stream(acq, fg, solve, desc=desc, progress=progress, batch=batch, with_pixels=with_pixels,
                             then=then)
    F, rho, px, out = _stream_here(acq, fg, solve, desc, progress, workers, batch, with_pixels, processes)
    if then is None or not len(px):
        return F, rho, px, out
    h, w, _ = acq.shape
    first = window(px, out, w, (0, h, 0, w))
    _, _, px, out = _stream_here(acq, fg, lambda sig, p: then(sig, p, first), desc.replace("pass 1", "pass 2"),
                                 progress, workers, batch, True, processes)
    return F, rho, px, out


def _stream_here(acq, fg, solve, desc, progress, workers, batch, with_pixels, processes):
    """:func:`stream_pixels` on this machine's cores (one pass)."""
    black, solid, b = ambient_frames(acq.entries)
    h, w, c = acq.shape
    F = np.zeros((h, w, c), np.float32)
    rho = np.zeros((h, w, c), np.float32)
    pixels, futures, pending, pending_px = [], [], [], []
    workers = max(1, os.cpu_count() or 1) if workers is None else check_workers(workers)
    total = int(fg.sum())
    batch = batch_size(total, workers, batch)
    # one BLAS thread per worker: the batched small solves scale across workers far better than BLAS threads
    limits = threadpool_limits(1)
    pool, forked = _executor(workers, processes, solve)
    with pool, tqdm(total=total, desc=desc, unit="px", disable=not progress, leave=False) as bar:

        def run(sig, px):
            out = solve(sig, px) if with_pixels else solve(sig)
            bar.update(len(sig))
            return out

        def flush():
            pixels.append(np.concatenate(pending_px))
            sig = np.concatenate(pending)
            if forked:
                futures.append(pool.submit(_forked_call, sig, pixels[-1], with_pixels))
                count = len(sig)
                futures[-1].add_done_callback(lambda _: bar.update(count))
            else:
                futures.append(pool.submit(run, sig, pixels[-1]))
            pending.clear()
            pending_px.clear()
            # bound the batches read ahead of the solvers (memory)
            while sum(not f.done() for f in futures) > 2 * workers:
                next(f for f in futures if not f.done()).result()

        try:
            for y0, y1, x0, x1 in tiles(acq.frames.shape, acq.frames.chunks):
                tile = read_tile(acq, y0, y1, x0, x1)
                F[y0:y1, x0:x1], rho[y0:y1, x0:x1] = mask_mod.ambient_and_attenuation(
                    tile[..., black], tile[..., solid], b)
                ys, xs = np.nonzero(fg[y0:y1, x0:x1])
                if not len(ys):
                    continue
                pending.append(tile[ys, xs].astype(np.float64))  # (p, c, frames)
                pending_px.append((y0 + ys) * w + (x0 + xs))
                if sum(len(p) for p in pending) >= batch:
                    flush()
            if pending:
                flush()
            results = [f.result() for f in futures]
        finally:
            limits.restore_original_limits()
    if not results:
        return F, rho, np.zeros(0, np.int64), {}
    px = np.concatenate(pixels)
    order = np.argsort(px)
    cat = {key: np.concatenate([r[key] for r in results])[order] for key in results[0]}
    return F, rho, px[order].astype(np.int64), cat
