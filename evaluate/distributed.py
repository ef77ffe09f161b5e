"""A sweep's runs on a Dask distributed cluster (``envmatte sweep --scheduler tcp://HOST:8786``).

Workers must share the sweep's output directory. Unique acquisitions are
built first, one task each, so no two workers simulate the same one; within
them, one acquisition per ground truth goes first and the others copy its
transport and truth. Then every run is a task; its stages find their inputs
in the cache.
"""

from __future__ import annotations

from envmatte.extract.methods import get_method

from .grid import run_plan
from .runs import acquisition_entry, named_row, run_one, simulate_stage, truth_key


def _simulate_task(scene, run, reuse, settings, mode, cache, versions) -> float:
    """:func:`simulate_stage` for a run, the plan made on the worker (a plug-in's plan may not pickle)."""
    return simulate_stage(scene, run_plan(run, scene), get_method(run["method"]), settings, mode, cache,
                          versions, reuse)


def run_distributed(todo, settings, mode, cache, versions, scheduler, progress) -> list[dict]:
    """Rows of ``todo`` (``(run, scene)`` pairs), in order, computed on the cluster at ``scheduler``."""
    from dask.distributed import Client, as_completed  # lazy: a second of start-up only a cluster run pays
    from tqdm.auto import tqdm

    with Client(scheduler) as client:
        unique = {}
        for run, scene in todo:
            key, path = acquisition_entry(scene, run_plan(run, scene), settings, mode, cache, versions)
            unique.setdefault(key, (run, scene, path))
        # first one acquisition per ground truth, then the others reuse it
        donors, rest = {}, []
        for run, scene, path in unique.values():
            tk = truth_key(scene, settings, mode, versions)
            if tk in donors:
                rest.append((run, scene, donors[tk][2]))
            else:
                donors[tk] = (run, scene, path)
        for batch in ([(r, s, None) for r, s, _ in donors.values()], rest):
            sims = client.map(_simulate_task, [s for _, s, _ in batch], [r for r, _, _ in batch],
                              [d for _, _, d in batch], settings=settings, mode=mode, cache=cache,
                              versions=versions, pure=False)
            # a failed simulation is retried, and its error recorded, by the run that needs it
            for _ in tqdm(as_completed(sims), total=len(sims), desc="simulating", disable=not progress):
                pass
        futures = client.map(run_one, [r for r, _ in todo], [s for _, s in todo], settings=settings, mode=mode,
                             cache=cache, versions=versions, pure=False)
        rows = []
        for (run, _), future in zip(todo, futures, strict=True):
            try:
                rows.append(future.result())
            except Exception as err:  # noqa: BLE001 - a worker that died (KilledWorker) loses its run only
                rows.append({**named_row(run), "status": "error", "reason": f"{type(err).__name__}: {err}"})
        return rows
