"""One acquisition extracted on a Dask distributed cluster (``envmatte extract ACQ --scheduler tcp://HOST:8786``).

The acquisition is stored in pixel chunks with every frame of a pixel together, so pixel blocks are the
tasks: each task opens the acquisition at its path (the workers must share it, or reach the same store),
reads only its own block's chunks, computes ``F`` and ``rho`` there and solves its foreground pixels. What
is computed once for the whole acquisition is computed on the client and handed to every task with the
solver: the mask (itself block by block on the cluster: :func:`extract.stream.blockwise`), the noise
model (a few tiles), the method's tables. The solver goes to each worker once (scattered), not with every
task.

A neighbour pass (``qian-coherent``'s and ``wexler``'s second pass: :func:`extract.stream.stream_pixels`'
``then``) runs per block on the first pass's results of the block and of a one-pixel border around it: the
first pass's results stay on the workers that computed them, and only the border rows and columns of the
neighbouring blocks move. The client gathers ``F``, ``rho`` and the last pass's results; the matte is
assembled and written on the client (:meth:`EnvironmentMatte.save`, atomically) exactly as a local run's.

The matte is the local run's up to what the batches change, as between two local runs on different numbers
of cores: ``qian``'s compiled DGS starts a pixel's schedule from its predecessor's in the batch
(docs/extraction.md#speed), and a batched matrix product may round a row differently; on the tests'
acquisitions every array is the same bit for bit (``tests/test_cluster.py``, on a real ``dask scheduler``
and two ``dask worker`` processes).

Methods whose solvers hold the GIL (``qian-coherent``, ``qian-diagonal``, ``wexler``, ``chuang``)
run on workers of one thread each: ``dask worker ADDRESS --nworkers CORES --nthreads 1``.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError

from . import mask as mask_mod
from .stream import ambient_frames, batch_size, read_tile, window

#: Pixels of image a task covers (chunk-aligned squares): 64 x 64 at the format's 32-pixel chunks, the local
#: run's largest batch.
BLOCK = 4096


#: Seconds to wait for the scheduler to answer.
CONNECT_S = 10


def connect(scheduler):
    """A ``dask.distributed.Client`` for ``scheduler`` (an address, or a Client, returned as it is)."""
    from dask.distributed import Client  # lazy: a second of start-up only a cluster run pays

    return scheduler if isinstance(scheduler, Client) else Client(scheduler, timeout=CONNECT_S)


def blocks(shape, chunks, pixels: int) -> list[tuple[int, int, int, int]]:
    """``(y0, y1, x0, x1)`` of chunk-aligned square blocks of about ``pixels`` pixels (at least one chunk)."""
    h, w = shape[:2]
    side = max(1, math.isqrt(max(pixels, 1) // (chunks[0] * chunks[1])))
    bh, bw = side * chunks[0], side * chunks[1]
    return [(y0, min(h, y0 + bh), x0, min(w, x0 + bw)) for y0 in range(0, h, bh) for x0 in range(0, w, bw)]


def _open(path: str):
    """The acquisition at ``path``, opened once per worker process while its manifest is unchanged (an
    acquisition written again at the same path, ``--overwrite``, is opened again)."""
    try:
        stamp = os.stat(os.path.join(path, "manifest.json")).st_mtime_ns
    except OSError:
        stamp = None
    return _open_at(path, stamp)


@functools.lru_cache(maxsize=8)
def _open_at(path: str, stamp):
    try:
        return open_acquisition(path)
    except AcquisitionError as err:
        import socket

        msg = (f"on the worker at {socket.gethostname()}: {err} (the workers open the acquisition at the "
               "client's path: it must be shared with them)")
        raise AcquisitionError(msg) from err


def _batched(sig, px, solve, with_pixels: bool, batch: int) -> dict:
    """``solve`` over ``sig`` in batches of at most ``batch`` pixels, concatenated."""
    parts = [solve(sig[i:i + batch], px[i:i + batch]) if with_pixels else solve(sig[i:i + batch])
             for i in range(0, len(sig), batch)]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _first(path, bounds, fg, ambient, solve, with_pixels, batch) -> dict:
    """A block's ``F``, ``rho`` and its foreground pixels solved (the task of a first pass)."""
    acq = _open(path)
    y0, y1, x0, x1 = bounds
    w = acq.shape[1]
    black, solid, b = ambient
    tile = read_tile(acq, y0, y1, x0, x1)
    F, rho = mask_mod.ambient_and_attenuation(tile[..., black], tile[..., solid], b)
    ys, xs = np.nonzero(fg)
    px = ((y0 + ys) * w + (x0 + xs)).astype(np.int64)
    out = None
    if len(px):
        with threadpool_limits(1):  # as a local run's batches: one BLAS thread a task
            out = _batched(tile[ys, xs].astype(np.float64), px, solve, with_pixels, batch)
    return {"F": F, "rho": rho, "px": px, "out": out}


def _ambient(first: dict) -> dict:
    return {"F": first["F"], "rho": first["rho"]}


def _border(first: dict, width: int, bounds) -> tuple:
    """The pixels of a block's first pass that lie in ``bounds`` (a neighbour's window), and their results."""
    px, out = first["px"], first["out"]
    if out is None:
        return px[:0], None
    y, x = px // width, px % width
    y0, y1, x0, x1 = bounds
    sel = np.flatnonzero((y >= y0) & (y < y1) & (x >= x0) & (x < x1))
    return px[sel], {key: v[sel] for key, v in out.items()}


def _second(path, bounds, fg, then, batch, view, *parts) -> dict:
    """A block's neighbour pass over the first pass's results in its window ``view`` (the block and a one-
    pixel border): ``parts`` are the block's own first pass and its neighbours' borders."""
    acq = _open(path)
    y0, y1, x0, x1 = bounds
    w = acq.shape[1]
    ys, xs = np.nonzero(fg)
    px = ((y0 + ys) * w + (x0 + xs)).astype(np.int64)
    if not len(px):
        return {"px": px, "out": None}
    parts = [(p, o) for p, o in ((q["px"], q["out"]) if isinstance(q, dict) else q for q in parts) if o is not None]
    first = window(np.concatenate([p for p, _ in parts]),
                   {key: np.concatenate([o[key] for _, o in parts]) for key in parts[0][1]}, w, view)
    wy0, _, wx0, wx1 = view
    local = (y0 + ys - wy0) * (wx1 - wx0) + (x0 + xs - wx0)
    tile = read_tile(acq, y0, y1, x0, x1)
    with threadpool_limits(1):
        out = _batched(tile[ys, xs].astype(np.float64), local, lambda sig, p: then(sig, p, first), True, batch)
    return {"px": px, "out": out}


def _halo(bounds, shape) -> tuple[int, int, int, int]:
    y0, y1, x0, x1 = bounds
    return max(0, y0 - 1), min(shape[0], y1 + 1), max(0, x0 - 1), min(shape[1], x1 + 1)


def _meets(a, b) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


class DaskRunner:
    """Extraction's pixel work on a Dask cluster (:func:`extract.stream.running`; module docstring).

    Parameters
    ----------
    client : dask.distributed.Client
    block : int, optional
        Pixels of image a task covers (chunk-aligned squares; default :data:`BLOCK`).
    """

    def __init__(self, client, block: int | None = None):
        self.client, self.block = client, int(BLOCK if block is None else block)

    def _blocks(self, acq):
        return blocks(acq.frames.shape, acq.frames.chunks, self.block)

    def _collect(self, futures: list, counts: list[int], desc: str, progress: bool, take) -> None:
        """``take(i, result)`` for each of ``futures`` as it completes (``i`` its position), with a progress bar
        over their ``counts`` of pixels. The list is emptied: once taken, a result is forgotten by the cluster
        (a worker holds only what is in flight and what later tasks still need). A task's error is raised
        here (an AcquisitionError names the file), the other tasks cancelled."""
        from dask.distributed import as_completed

        index = {f.key: i for i, f in enumerate(futures)}
        pending = as_completed(futures)
        futures.clear()
        try:
            with tqdm(total=sum(counts), desc=desc, unit="px", disable=not progress, leave=False) as bar:
                for f in pending:
                    i = index[f.key]
                    take(i, f.result())
                    bar.update(counts[i])
        except BaseException:
            self.client.cancel(list(pending.futures))
            raise

    def blockwise(self, acq, fn, depth: int, *args) -> np.ndarray:
        """:func:`extract.stream.blockwise` on the cluster, a task per block."""
        h, w, _ = acq.shape
        bl = self._blocks(acq)
        out = np.zeros((h, w, depth), np.float32)

        def take(i, part):
            y0, y1, x0, x1 = bl[i]
            out[y0:y1, x0:x1] = part

        futures = self.client.map(_tile_task, [str(acq.path.absolute())] * len(bl), bl, fn=fn, args=args, pure=False)
        self._collect(futures, [(b[1] - b[0]) * (b[3] - b[2]) for b in bl], "reading the mask", False, take)
        return out

    def stream(self, acq, fg, solve, *, desc, progress, batch, with_pixels, then) -> tuple:
        """:func:`extract.stream.stream_pixels` on the cluster (module docstring)."""
        h, w, c = acq.shape
        path, ambient = str(acq.path.absolute()), ambient_frames(acq.entries)
        bl = self._blocks(acq)
        counts = [int(fg[y0:y1, x0:x1].sum()) for y0, y1, x0, x1 in bl]
        n_workers = max(1, len(self.client.nthreads()))
        batch = batch_size(int(fg.sum()), n_workers, batch)
        client = self.client
        F = np.zeros((h, w, c), np.float32)
        rho = np.zeros((h, w, c), np.float32)
        solved = []

        def take(i, result):
            """A block's first pass (or its ``F`` and ``rho`` alone: :func:`_ambient`), or its second pass."""
            if "F" in result:
                y0, y1, x0, x1 = bl[i]
                F[y0:y1, x0:x1], rho[y0:y1, x0:x1] = result["F"], result["rho"]
            if result.get("out") is not None:
                solved.append((result["px"], result["out"]))

        [solve_f] = client.scatter([solve], broadcast=True, hash=False)
        first = [client.submit(_first, path, b, fg[b[0]:b[1], b[2]:b[3]], ambient, solve_f, with_pixels, batch,
                               pure=False) for b in bl]
        if then is None or not sum(counts):
            self._collect(first, counts, desc, progress, take)
        else:
            # the second pass's tasks wait on their block's first pass and their neighbours' borders; the
            # first passes' results stay on the workers (never gathered) until no second pass needs them
            [then_f] = client.scatter([then], broadcast=True, hash=False)
            last = []
            for i, b in enumerate(bl):
                view = _halo(b, (h, w))
                borders = [client.submit(_border, first[j], w, view, pure=False)
                           for j, o in enumerate(bl) if j != i and counts[j] and _meets(o, view)]
                last.append(client.submit(_second, path, b, fg[b[0]:b[1], b[2]:b[3]], then_f, batch, view, first[i],
                                          *borders, pure=False))
            amb = [client.submit(_ambient, f, pure=False) for f in first]
            del first, borders
            # both as they finish (a second pass's results leave its worker at once), one bar over both passes
            self._collect(amb + last, counts + counts, desc.replace("pass 1", "passes 1 and 2"), progress,
                          lambda i, result: take(i % len(bl), result))
            del amb, last
        if not solved:
            return F, rho, np.zeros(0, np.int64), {}
        px = np.concatenate([p for p, _ in solved])
        order = np.argsort(px)
        return F, rho, px[order], {key: np.concatenate([o[key] for _, o in solved])[order] for key in solved[0][1]}


def _tile_task(path, bounds, fn, args):
    return fn(_open(path), *bounds, *args)
