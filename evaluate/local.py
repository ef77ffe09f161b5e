"""Running a sweep on this machine: every extraction alone, then the scoring on every core.

The acquisitions and mattes are made one after another (:func:`evaluate.sweep.extract_run`), so each
extraction's seconds (Fig. 2b) are its own; the metrics and pictures (:func:`evaluate.sweep.score_run`),
single-threaded numpy, then run in a process per core. :mod:`evaluate.distributed` is the same on a Dask
cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from envmatte.cores import usable_cores

from .cache import acquisition_path
from .runs import extract_run, score_run, truth_key

#: Below this many pixels to score in all (0.3 ms each), the default is this process alone: spawning the
#: workers costs about 3 s, more than they save (e.g. 2 runs at 128 x 128 or 32 at 32 x 32 reach it).
POOL_MIN_PIXELS = 2**15


def run_local(todo, settings, mode, cache, versions, progress, workers: int | None = None) -> list[dict]:
    """Acquisitions and mattes one after another (the first acquisition of each ground truth is the donor of
    the rest), then their metrics and pictures on ``workers`` processes (default: one per core).

    Extraction runs alone, so its seconds (Fig. 2b) are not shared with scoring; scoring is single-threaded
    numpy, so it runs a process per core.
    """
    from tqdm.auto import tqdm

    donors, done, rank, seen = {}, [], [], {}
    for run, scene in tqdm(todo, desc="sweep: extracting", unit="run", disable=not progress):
        key = truth_key(scene, settings, mode, versions)
        row = extract_run(run, scene, settings, mode, cache, versions, reuse=donors.get(key))
        if row["status"] == "ok":
            donors.setdefault(key, acquisition_path(cache, row["acquisition"]))
        done.append(row)
        rank.append(seen.get(key, 0))  # the run's place among its truth's runs
        seen[key] = rank[-1] + 1
    if workers is None:
        workers = usable_cores()
        # a spawned process starts in seconds (it imports numpy, zarr, Mitsuba's bindings); runs this small
        # score in less than that in this one (a 24 x 24 run: about 0.2 s)
        if sum(int(np.prod(scene.resolution)) for (_, scene), r in zip(todo, done, strict=True)
               if r["status"] == "ok") < POOL_MIN_PIXELS:
            workers = 1
    # each truth's first run early: its oracle, computed once on disk, is then ready for the runs after it;
    # the runs not extracted have nothing to score
    order = [i for i in sorted(range(len(done)), key=rank.__getitem__) if done[i]["status"] == "ok"]
    with tqdm(total=len(order), desc="sweep: scoring", unit="run", disable=not progress) as bar:
        if workers == 1 or len(order) < 2:  # a process of its own would cost more than it saves
            for i in order:
                done[i] = score_run(done[i], cache, versions)
                bar.update()
            return done
        scored = score_processes([done[i] for i in order], score_run, (cache, versions), workers, bar.update)
    for i, row in zip(order, scored, strict=True):
        done[i] = row
    return done


def score_processes(rows: list[dict], score, args: tuple, workers: int, tick=lambda: None) -> list[dict]:
    """``score(row, *args)`` for every row on ``workers`` spawned processes; a row whose process died (the
    system kills the largest process when memory runs out) is an error row, and only that row.

    A process that dies breaks its whole pool, and every run still pending fails with it (10 of
    ``sweeps/methods.toml``'s 48 runs once, for one run that took 16 GB), so the runs the pool lost are
    scored again, each in a process of its own: the one that dies again is the one that died.
    """
    out, lost = _pool(rows, score, args, workers, tick)
    if lost:
        # a pool of one process per lost run, ``workers`` at a time: a death takes only its own run
        with cf.ThreadPoolExecutor(workers) as threads:
            for i, row in zip(lost, threads.map(lambda i: _alone(rows[i], score, args), lost), strict=True):
                out[i] = row
                tick()
    return out


def _pool(rows, score, args, workers, tick):
    """The rows scored on one pool, and the indices of those lost to a broken pool (``None`` in the list)."""

    out, lost = [None] * len(rows), []
    # spawn: the parent holds drjit's and numba's threads, which a fork would copy mid-flight
    with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(score, row, *args): i for i, row in enumerate(rows)}
        for future in cf.as_completed(futures):
            i = futures[future]
            try:
                out[i] = future.result()
            except BrokenProcessPool:
                lost.append(i)
                continue
            except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
                out[i] = _error(rows[i], err)
            tick()
    return out, sorted(lost)


def _alone(row, score, args):
    """``score(row, *args)`` in a process of its own: its row, or an error row if the process died."""

    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        try:
            return pool.submit(score, row, *args).result()
        except BrokenProcessPool:
            return {**row, "status": "error",
                    "reason": "its scoring process died (killed by the system: out of memory?); the other runs "
                              "were scored"}
        except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
            return _error(row, err)


def _error(row, err):
    return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}
