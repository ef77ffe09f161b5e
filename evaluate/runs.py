"""One run of a sweep, stage by stage: its acquisition, its matte, its metrics and pictures, each cached.

:mod:`evaluate.sweep` plans the runs and hands them to :mod:`evaluate.local` or :mod:`evaluate.distributed`,
which call these stages; a stage finds its inputs in the cache (:mod:`evaluate.cache`), so any process that
shares the sweep's output directory can run any of them.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AssumptionError
from envmatte.extract import pipeline
from envmatte.extract.matte import load_matte
from envmatte.extract.methods import get_method

from . import catalogue
from . import metrics as metrics_mod
from .cache import acquisition_path, code_digest, digest, matte_path, metrics_path, stage, write_json
from .grid import method_args, run_plan

#: Mitsuba/drjit renders from one thread of a process at a time (a Dask worker may run several).
_RENDER_LOCK = threading.Lock()
#: Pictures every run's image entry holds (see evaluate.images.run_images).
IMAGES = ("truth", "composite", "error", "zoom0", "zoom1", "mask", "rho", "F", "source", "transport", "ghosts")


def scene_data(scene, devices: bool = True) -> dict:
    """Everything a scene's simulation depends on (after overrides and variants), as plain data.

    Without ``devices``: what its transport and ground truth depend on (the
    display and camera shape only the captured frames).
    """
    keys = ["camera", "backdrop", "ambient", "render", "truth", "spectra", "channels", "objects"]
    keys += ["display", "sensor"] if devices else []
    return {"scene": scene.name, "source": scene.source, **{k: getattr(scene, k) for k in keys}}


def acquisition_entry(scene, plan, settings: dict, mode: str, cache: Path, versions: dict):
    """Cache key and directory of an acquisition: the scene, its settings, the frames its plan shows and the
    plan's parameters (an adaptive method's first round is the same whatever its budget: its later rounds
    are not)."""
    key = digest({"scene": scene_data(scene), "settings": settings, "mode": mode, "frames": plan.frames,
                  "plan": plan.params(), "versions": versions})
    return key, acquisition_path(cache, key)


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
    from envmatte.simulate.adaptive import capture  # lazy: it loads Mitsuba (seconds), which scoring never needs

    _, acq_dir = acquisition_entry(scene, plan, settings, mode, cache, versions)
    donor = reuse if reuse is not None and (Path(reuse).with_name(Path(reuse).name + ".json")).exists() else None
    with _RENDER_LOCK:
        seconds, _ = stage(acq_dir, lambda p: capture(scene, p, plan, method=method.name, refine=method.refine,
                                                      mode=mode, progress=False, reuse=donor),
                           lambda p: open_acquisition(p).truth["mask"])
    return seconds


def _flat(metrics: dict) -> dict:
    """Metrics as table columns: per-channel lists also as ``mse_<channel>`` columns; every list is kept
    (the Parquet table holds lists)."""
    names = metrics.pop("channels", [])  # the channels' names: not a column (a run's `channels` is its variant)
    for key in ("mse_per_channel", "colour_mse_per_channel"):
        values = metrics.get(key)
        if values is not None and len(names) > 1:
            metrics.update({f"{key.removesuffix('_per_channel')}_{c}": v for c, v in zip(names, values, strict=True)})
    return metrics


def _scored(path: Path) -> float:
    """A metrics entry's check: it holds every declared metric's value that it should (a plug-in metric
    registered since the entry was written makes it stale, and it is computed again)."""
    got = json.loads(path.read_text())
    missing = [m.name for m in catalogue.plugin_metrics() if m.name not in got]
    if missing:
        msg = f"{path} lacks {missing}"
        raise KeyError(msg)
    return got["mse"]


def _check_images(path: Path) -> None:
    missing = [name for name in IMAGES if not (path / f"{name}.png").is_file()]
    if not (path / "inspect").is_dir():
        missing.append("inspect/")
    if missing:
        msg = f"{path} lacks {missing}"
        raise FileNotFoundError(msg)


def _write_images(path: Path, matte_dir: Path, acq_dir: Path, maps: dict | None = None) -> None:
    """The run's truth, composite and error pictures and the pixel inspector's data, written atomically as a
    directory."""
    from .images import run_images  # lazy: matplotlib, which planning and extraction never need
    from .inspector import write_inspector

    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    matte, acq = load_matte(matte_dir), open_acquisition(acq_dir)
    for name, data in run_images(matte, acq, maps=maps).items():
        (tmp / f"{name}.png").write_bytes(data)
    write_inspector(tmp, matte, acq)
    os.replace(tmp, path)  # cache.stage has removed an incomplete or older entry before calling this


def named_row(run: dict) -> dict:
    """A run as a row: the grid's sigma is what was asked; the metrics' sigma = m / 2n is what was captured."""
    return {("sigma_requested" if k == "sigma" else k): v for k, v in run.items()}


def run_one(run: dict, scene, settings: dict, mode: str, cache: Path, versions: dict,
            reuse: Path | None = None) -> dict:
    """Every stage of one run (each cached); a row of the results table."""
    return score_run(extract_run(run, scene, settings, mode, cache, versions, reuse), cache, versions)


def extract_run(run: dict, scene, settings: dict, mode: str, cache: Path, versions: dict,
                reuse: Path | None = None) -> dict:
    """A run's acquisition and matte (cached): a row without its metrics (status ``ok``, or why not)."""
    row = named_row(run)
    try:
        method = get_method(run["method"])
        plan = run_plan(run, scene)
        params = method_args(run, method)[1]
        acq_key, acq_dir = acquisition_entry(scene, plan, settings, mode, cache, versions)
        t_sim = simulate_stage(scene, plan, method, settings, mode, cache, versions, reuse)
        matte_key = digest({"acq": acq_key, "method": run["method"], "params": params,
                            "code": code_digest(method.extract, method.needs)})
        matte_dir = matte_path(cache, matte_key)
        # pipeline.extract looked up at the call (a test stands a failing one in)
        t_ext, _ = stage(matte_dir, lambda p: pipeline.extract(acq_dir, method=run["method"], progress=False,
                                                               **params).save(p),
                         load_matte)
        return {**row, "status": "ok", "reason": "", "simulate_seconds": t_sim, "extract_wall_seconds": t_ext,
                "acquisition": acq_key, "matte": matte_key}
    except AssumptionError as err:  # the method declined the scene: an outcome, not a failure
        return {**row, "status": "refused", "reason": str(err)}
    except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
        return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}


def score_run(row: dict, cache: Path, versions: dict) -> dict:
    """A row of :func:`extract_run` with its metrics and pictures (cached); other rows as they are."""
    if row["status"] != "ok":
        return row
    try:
        acq_dir, matte_dir = acquisition_path(cache, row["acquisition"]), matte_path(cache, row["matte"])
        metrics_file = metrics_path(cache, row["matte"])
        # what depends on the truth alone (the oracle) is kept on disk: every process scoring the sweep shares it
        maps: dict = {}  # the metrics' per-pixel values, for the pictures (empty when the metrics were cached)
        with metrics_mod.memo_on_disk(cache / "truth", salt=digest(versions)):
            t_eval, _ = stage(metrics_file,
                              lambda p: write_json(p, metrics_mod.evaluate(load_matte(matte_dir), acq_dir, maps=maps)),
                              _scored)
        metrics = _flat(json.loads(metrics_file.read_text()))
        stage(cache / "images" / row["matte"], lambda p: _write_images(p, matte_dir, acq_dir, maps), _check_images)
        return {**row, **metrics, "evaluate_seconds": t_eval}
    except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
        return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}
