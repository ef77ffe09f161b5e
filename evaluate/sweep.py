"""Running a sweep: every run's stages (acquisition, matte, metrics, pictures), cached, locally or on Dask.

The grid and its skip reasons are :mod:`evaluate.grid`; each run's stages
:mod:`evaluate.runs`, run by :mod:`evaluate.local` or :mod:`evaluate.distributed`; the cache is
:mod:`evaluate.cache`; the results table :mod:`evaluate.results`; Fig. 6's
pair scoring :mod:`evaluate.pairs`. What a run captures and which
parameters its extraction takes come from the method registry
(:data:`envmatte.extract.methods.METHODS`), never from the method's name.

Runs that differ only in what their method captures or extracts share one
light transport and ground truth (copied, not traced again), so a sweep over
``k``, ``sigma`` and methods costs one trace per scene and variant.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

from envmatte.extract.methods import get_method  # noqa: F401  (the sweep's public API)
from envmatte.extract.stream import check_workers

from .cache import git_commit, versions, write_json
from .distributed import run_distributed
from .grid import (  # noqa: F401
    RUN_KEYS,
    VARIANT_KEYS,
    Sweep,
    SweepError,
    expand,
    load_sweep,
    method_args,
    plan_run,
    run_plan,
    skip_reason,
)
from .local import run_local
from .pairs import score_dispersion_pairs
from .results import read_results, write_results  # noqa: F401  (the sweep's public API)
from .runs import extract_run, named_row, run_one, score_run  # noqa: F401  (the sweep's public API)
from .two_region import two_region_panels


def plan_runs(sweep: Sweep, settings: dict) -> tuple[list, list]:
    """Rows for the runs that are skipped or fail before starting, and ``(index, run, scene)`` for the rest."""
    runs = expand(sweep)
    rows, todo, seen = [None] * len(runs), [], set()
    for i, run in enumerate(runs):
        try:
            scene, reason = plan_run(run, settings, seen)
        except Exception as err:  # noqa: BLE001 - e.g. an unknown scene: record it, go on
            rows[i] = named_row(run) | {"status": "error", "reason": f"{type(err).__name__}: {err}"}
            continue
        if reason:
            rows[i] = named_row(run) | {"status": "skipped", "reason": reason}
        else:
            todo.append((i, run, scene))
    return rows, todo


def run_sweep(sweep: Sweep, out: str | os.PathLike, progress: bool = True, scheduler: str | None = None,
              workers: int | None = None) -> Path:
    """Run every run of a sweep (cached), write ``OUT/results.csv``, ``OUT/results.parquet``, ``OUT/provenance.json``.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``): runs go
        to its workers, which must share ``OUT``. Acquisitions are built first,
        one task each, so no two workers simulate the same one.
    workers : int, optional
        Without a scheduler: processes that score the runs once every matte
        is extracted (default: one per core; extraction runs alone).

    Returns
    -------
    Path
        ``OUT/results.parquet`` (read it with :func:`read_results`).
    """
    if workers is not None:
        check_workers(workers)  # before any run starts
    out, settings = Path(out), dict(sweep.settings)
    mode = settings.pop("mode", "transport")
    cache, vers = _cache_dirs(out), versions()
    rows, todo = plan_runs(sweep, settings)
    pairs = [(run, scene) for _, run, scene in todo]
    if scheduler:
        done = run_distributed(pairs, settings, mode, cache, vers, scheduler, progress)
    else:
        done = run_local(pairs, settings, mode, cache, vers, progress, workers)
    for (i, _, _), row in zip(todo, done, strict=True):
        rows[i] = row
    score_dispersion_pairs(rows, cache, list(named_row(dict.fromkeys([*RUN_KEYS, *sweep.params]))))
    two_region_panels(rows, cache)
    results = write_results(rows, out)
    write_json(out / "provenance.json", _provenance(sweep, vers, scheduler, len(rows)))
    return results


def _cache_dirs(out: Path) -> Path:
    cache = out / "cache"
    for sub in ("acquisitions", "mattes", "metrics", "images", "pairs"):
        (cache / sub).mkdir(parents=True, exist_ok=True)
    return cache


def _provenance(sweep: Sweep, vers: dict, scheduler: str | None, runs: int) -> dict:
    """Where the numbers come from: the sweep file, versions, commit, machine."""
    return {"sweep": str(sweep.path), "sweep_file": sweep.source, "settings": sweep.settings, "versions": vers,
            "scheduler": scheduler or "local", "git_commit": git_commit(), "machine": platform.platform(),
            "python": sys.version.split()[0], "cpus": os.cpu_count(), "runs": runs,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
