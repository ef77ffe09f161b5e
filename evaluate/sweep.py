"""Running a sweep: every run's stages (acquisition, matte, metrics, pictures), cached, locally or on Dask.

The grid and its skip reasons are :mod:`evaluate.grid`; the cache is
:mod:`evaluate.cache`; the results table :mod:`evaluate.results`; Fig. 6's
pair scoring :mod:`evaluate.pairs`. What a run captures and which
parameters its extraction takes come from the method registry
(:data:`envmatte.extract.methods.METHODS`), never from the method's name.

Runs that differ only in what their method captures or extracts share one
light transport and ground truth (copied, not traced again), so a sweep over
``k``, ``sigma`` and methods costs one trace per scene and variant.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

from envmatte.errors import AssumptionError
from envmatte.extract.methods import get_method
from envmatte.extract.stream import check_workers

from .cache import code_digest, digest, git_commit, stage, versions, write_json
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
from .pairs import score_dispersion_pairs
from .results import read_results, write_results  # noqa: F401  (the sweep's public API)
from .two_region import two_region_panels

#: Mitsuba/drjit renders from one thread of a process at a time (a Dask worker may run several).
_RENDER_LOCK = threading.Lock()
#: Pictures every run's image entry holds (see evaluate.images.run_images).
IMAGES = ("truth", "composite", "error", "zoom0", "zoom1", "mask", "rho", "F", "source", "transport", "ghosts")


def scene_data(scene, devices: bool = True) -> dict:
    """Everything a scene's simulation depends on (after overrides and variants), as plain data.

    Without ``devices``: what its transport and ground truth depend on (the
    display and camera shape only the captured frames).
    """
    keys = ["camera", "backdrop", "ambient", "render", "spectra", "channels", "objects"]
    keys += ["display", "sensor"] if devices else []
    return {"scene": scene.name, "source": scene.source, **{k: getattr(scene, k) for k in keys}}


def acquisition_entry(scene, plan, settings: dict, mode: str, cache: Path, versions: dict):
    """Cache key and directory of an acquisition: the scene, its settings and the frames its plan shows."""
    key = digest({"scene": scene_data(scene), "settings": settings, "mode": mode, "acquisition": scene.acquisition,
                  "frames": plan.frames, "versions": versions})
    return key, cache / "acquisitions" / key


def truth_key(scene, settings: dict, mode: str, versions: dict) -> str:
    """What an acquisition's transport and ground truth depend on: not the plan, display or camera."""
    return digest({"scene": scene_data(scene, devices=False), "settings": settings, "mode": mode,
                   "versions": versions})


def simulate_stage(scene, plan, method, settings: dict, mode: str, cache: Path, versions: dict,
                   reuse: Path | None = None) -> float:
    """The acquisition of a scene and plan (cached); returns its simulation seconds.

    ``reuse``: a finished acquisition with the same :func:`truth_key`, whose
    transport and ground truth are copied instead of traced and rendered again.
    """
    from envmatte.acquisition.store import open_acquisition
    from envmatte.simulate.adaptive import capture

    _, acq_dir = acquisition_entry(scene, plan, settings, mode, cache, versions)
    donor = reuse if reuse is not None and (Path(reuse).with_name(Path(reuse).name + ".json")).exists() else None
    with _RENDER_LOCK:
        seconds, _ = stage(acq_dir, lambda p: capture(scene, p, plan, method=method.name, refine=method.refine, mode=mode,
                                                                       progress=False, reuse=donor),
                           lambda p: open_acquisition(p).truth["mask"])
    return seconds


def _flat(metrics: dict) -> dict:
    """Metrics as table columns: per-channel lists become ``mse_<channel>`` columns, other lists go."""
    names = metrics.pop("channels", [])
    for key in ("mse_per_channel", "colour_mse_per_channel"):
        values = metrics.pop(key, None)
        if values is not None and len(names) > 1:
            metrics.update({f"{key.removesuffix('_per_channel')}_{c}": v for c, v in zip(names, values, strict=True)})
    return {k: v for k, v in metrics.items() if not isinstance(v, list)}


def _check_images(path: Path) -> None:
    missing = [name for name in IMAGES if not (path / f"{name}.png").is_file()]
    if not (path / "inspect").is_dir():
        missing.append("inspect/")
    if missing:
        msg = f"{path} lacks {missing}"
        raise FileNotFoundError(msg)


def _write_images(path: Path, matte_dir: Path, acq_dir: Path) -> None:
    """The run's truth, composite and error pictures and the pixel inspector's data, written atomically as a
    directory."""
    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract.matte import load_matte

    from .images import run_images
    from .inspector import write_inspector

    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    matte, acq = load_matte(matte_dir), open_acquisition(acq_dir)
    for name, data in run_images(matte, acq).items():
        (tmp / f"{name}.png").write_bytes(data)
    write_inspector(tmp, matte, acq)
    os.replace(tmp, path)  # cache.stage has removed an incomplete or older entry before calling this


def _named(run: dict) -> dict:
    """A run as a row: the grid's sigma is what was asked; the metrics' sigma = m / 2n is what was captured."""
    return {("sigma_requested" if k == "sigma" else k): v for k, v in run.items()}


def run_one(run: dict, scene, settings: dict, mode: str, cache: Path, versions: dict,
            reuse: Path | None = None) -> dict:
    """Every stage of one run (each cached); a row of the results table."""
    return score_run(extract_run(run, scene, settings, mode, cache, versions, reuse), cache, versions)


def extract_run(run: dict, scene, settings: dict, mode: str, cache: Path, versions: dict,
                reuse: Path | None = None) -> dict:
    """A run's acquisition and matte (cached): a row without its metrics (status ``ok``, or why not)."""
    from envmatte.extract.matte import load_matte
    from envmatte.extract.pipeline import extract

    row = _named(run)
    try:
        method = get_method(run["method"])
        plan = run_plan(run, scene)
        params = method_args(run, method)[1]
        acq_key, acq_dir = acquisition_entry(scene, plan, settings, mode, cache, versions)
        t_sim = simulate_stage(scene, plan, method, settings, mode, cache, versions, reuse)
        matte_key = digest({"acq": acq_key, "method": run["method"], "params": params,
                            "code": code_digest(method.extract, method.needs)})
        matte_dir = cache / "mattes" / f"{matte_key}.zarr"
        t_ext, _ = stage(matte_dir, lambda p: extract(acq_dir, method=run["method"], progress=False, **params).save(p),
                         load_matte)
        return {**row, "status": "ok", "reason": "", "simulate_seconds": t_sim, "extract_wall_seconds": t_ext,
                "acquisition": acq_key, "matte": matte_key}
    except AssumptionError as err:  # the method declined the scene: an outcome, not a failure
        return {**row, "status": "refused", "reason": str(err)}
    except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
        return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}


def score_run(row: dict, cache: Path, versions: dict) -> dict:
    """A row of :func:`extract_run` with its metrics and pictures (cached); other rows as they are."""
    from envmatte.extract.matte import load_matte

    from . import metrics as metrics_mod

    if row["status"] != "ok":
        return row
    try:
        acq_dir, matte_dir = cache / "acquisitions" / row["acquisition"], cache / "mattes" / f"{row['matte']}.zarr"
        metrics_file = cache / "metrics" / f"{row['matte']}.metrics"
        # what depends on the truth alone (the oracle) is kept on disk: every process scoring the sweep shares it
        with metrics_mod.memo_on_disk(cache / "truth", salt=digest(versions)):
            t_eval, _ = stage(metrics_file,
                              lambda p: write_json(p, metrics_mod.evaluate(load_matte(matte_dir), acq_dir)),
                              lambda p: json.loads(p.read_text())["mse"])
        metrics = _flat(json.loads(metrics_file.read_text()))
        stage(cache / "images" / row["matte"], lambda p: _write_images(p, matte_dir, acq_dir), _check_images)
        return {**row, **metrics, "evaluate_seconds": t_eval}
    except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
        return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}


def plan_runs(sweep: Sweep, settings: dict) -> tuple[list, list]:
    """Rows for the runs that are skipped or fail before starting, and ``(index, run, scene)`` for the rest."""
    runs = expand(sweep)
    rows, todo, seen = [None] * len(runs), [], set()
    for i, run in enumerate(runs):
        try:
            scene, reason = plan_run(run, settings, seen)
        except Exception as err:  # noqa: BLE001 - e.g. an unknown scene: record it, go on
            rows[i] = _named(run) | {"status": "error", "reason": f"{type(err).__name__}: {err}"}
            continue
        if reason:
            rows[i] = _named(run) | {"status": "skipped", "reason": reason}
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
        from .distributed import run_distributed

        done = run_distributed(pairs, settings, mode, cache, vers, scheduler, progress)
    else:
        from .local import run_local

        done = run_local(pairs, settings, mode, cache, vers, progress, workers)
    for (i, _, _), row in zip(todo, done, strict=True):
        rows[i] = row
    score_dispersion_pairs(rows, cache, list(_named(dict.fromkeys([*RUN_KEYS, *sweep.params]))))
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
