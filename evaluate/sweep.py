"""Sweeps: a grid of runs declared as data, every stage cached by the content of its inputs.

A sweep file (TOML)::

    [grid]                      # the cross product
    scene = ["sphere"]
    method = ["qian", "dft"]
    k = [1, 2]
    sigma = [0.05, 0.1, 0.2]
    solver = ["dgs"]
    threshold = [0.5]
    seed = [0]

    [settings]                  # scene overrides shared by every run
    resolution = 96
    backdrop_res = 128
    spp = 16
    truth_spp = 64

    [test]                      # a tiny grid for CI: replaces [grid] keys and [settings] with --test
    grid = { sigma = [0.1] }
    settings = { resolution = 32 }

A run is skipped, with its reason recorded, when its combination is
impossible (``k`` that does not divide ``n``, ``sigma`` outside the period,
the DFT method, which ignores ``sigma``, asked for twice). Stages
(acquisition, matte, metrics) are cached under ``OUT/cache`` by a hash of
everything they depend on, so a rerun does no work and an interrupted sweep
resumes; a corrupt entry is detected and recomputed.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simulate import backdrops, phases
from simulate import plan as plan_mod
from simulate.registry import lookup

GRID_KEYS = {"scene": ["sphere"], "method": ["qian"], "k": [2], "sigma": [0.1], "solver": ["dgs"],
             "threshold": [0.5], "seed": [0], "noise": [0.0], "gamma": ["scene"], "precompensate": ["scene"],
             "dispersion": [True], "channels": ["scene"]}
#: Grid keys that change the scene itself (passed to ``Scene.override``), and their meaning.
VARIANT_KEYS = {
    "noise": "camera shot noise: its standard deviation at full-scale intensity (0 = the scene's sensor)",
    "gamma": "display gamma (1 = linear, or 'srgb'; 'scene' = the scene's display)",
    "precompensate": "show the patterns pre-compensated for the display gamma ('scene' = the scene's choice)",
    "dispersion": "false replaces each dispersive glass by its fixed IOR n_d",
    "channels": "'scene' (the scene's channels) or 'mono' (one monochrome channel of white patterns)",
}
SETTING_KEYS = {"resolution", "backdrop_res", "spp", "truth_spp", "max_depth", "mode", "display", "sensor"}


class SweepError(ValueError):
    """A sweep file that is malformed."""


@dataclass
class Sweep:
    grid: dict
    settings: dict
    source: str = ""
    path: Path | None = None
    runs: list = field(default_factory=list)
    zipped: list = field(default_factory=list)


def load_sweep(path: str | os.PathLike, test: bool = False) -> Sweep:
    """Read and validate a sweep file; ``test`` applies its ``[test]`` table."""
    path = Path(path)
    if not path.is_file():
        msg = f"sweep file not found: {path}"
        raise SweepError(msg)
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = f"sweep {path} is not valid TOML: {err}"
        raise SweepError(msg) from err
    unknown = set(data) - {"grid", "settings", "test", "description", "zip"}
    if unknown:
        msg = f"sweep {path}: unknown tables {sorted(unknown)}; known: description, grid, settings, test, zip"
        raise SweepError(msg)
    grid = {**GRID_KEYS, **data.get("grid", {})}
    settings = dict(data.get("settings", {}))
    if test:
        t = data.get("test", {})
        grid.update(t.get("grid", {}))
        settings.update(t.get("settings", {}))
    bad = set(grid) - set(GRID_KEYS)
    if bad:
        msg = f"sweep {path}: unknown grid keys {sorted(bad)}; known: {sorted(GRID_KEYS)}"
        raise SweepError(msg)
    bad = set(settings) - SETTING_KEYS
    if bad:
        msg = f"sweep {path}: unknown settings {sorted(bad)}; known: {sorted(SETTING_KEYS)}"
        raise SweepError(msg)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            msg = f"sweep {path}: grid.{key} must be a non-empty list, got {values!r}"
            raise SweepError(msg)
    zipped = data.get("zip", [])
    if not isinstance(zipped, list) or set(zipped) - set(GRID_KEYS):
        msg = f"sweep {path}: zip must list grid keys to vary together, got {zipped!r}"
        raise SweepError(msg)
    if len({len(grid[k]) for k in zipped}) > 1:
        msg = f"sweep {path}: zipped keys {zipped} need lists of equal length, got {[len(grid[k]) for k in zipped]}"
        raise SweepError(msg)
    return Sweep(grid=grid, settings=settings, source=text, path=path, zipped=list(zipped))


def expand(sweep: Sweep) -> list[dict]:
    """Every combination of the grid, in file order; ``zip`` keys vary together, not crossed."""
    keys = [k for k in GRID_KEYS if k not in sweep.zipped]
    axes = [[(v,) for v in sweep.grid[k]] for k in keys]
    if sweep.zipped:
        keys.append(tuple(sweep.zipped))
        axes.append(list(zip(*(sweep.grid[k] for k in sweep.zipped), strict=True)))
    runs = []
    for combo in itertools.product(*axes):
        run = {}
        for key, values in zip(keys, combo, strict=True):
            run.update(zip(key if isinstance(key, tuple) else (key,), values, strict=True))
        runs.append({k: run[k] for k in GRID_KEYS})
    return runs


def skip_reason(run: dict, n: int, seen: set) -> str | None:
    """Why a run cannot or need not be done (None when it should run)."""
    from extract.methods import METHODS
    from extract.solvers import SOLVERS

    try:
        lookup(METHODS, run["method"], "method")
        if run["method"] == "qian":
            lookup(SOLVERS, run["solver"], "solver")
        backdrops.check_regions(n, run["k"])
        phases.draw_phase_settings(run["k"], np.random.default_rng(0))
        if run["method"] == "qian":
            plan_mod.make_plan(n, run["k"], run["sigma"])
    except (ValueError, RuntimeError) as err:
        return str(err)
    if run["method"] == "dft":
        key = (run["scene"], run["k"], run["seed"], run["threshold"], *(str(run[k]) for k in VARIANT_KEYS))
        if key in seen:
            return "the dft method uses all N frames whatever sigma: one run per scene, k, seed, threshold and variant"
        seen.add(key)
    return None


def digest(obj) -> str:
    """Content hash of a JSON-able object (the cache key of a stage)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:20]


def _versions() -> dict:
    import numpy
    import zarr

    from simulate import __version__

    # the code itself: any edit to the packages invalidates cached results
    src = hashlib.sha256()
    for pkg in ("simulate", "extract", "evaluate"):
        for f in sorted((Path(__file__).parents[1] / pkg).rglob("*.py")):
            src.update(f.read_bytes())
    out = {"envmatte": __version__, "source": src.hexdigest()[:16], "numpy": numpy.__version__,
           "zarr": zarr.__version__}
    try:
        import drjit
        import mitsuba

        out.update(mitsuba=mitsuba.__version__, drjit=drjit.__version__)
    except ImportError:
        pass
    return out


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def full_sigma(n: int, k: int) -> float:
    """Measurement cost of capturing every frame id (what the DFT method needs)."""
    return phases.n_settings(k) * backdrops.period(n, k) / n


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, default=str))
    os.replace(tmp, path)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _stage(entry: Path, make, check) -> tuple[float, bool]:
    """Run ``make()`` unless ``entry`` holds a valid result; return (seconds, computed).

    A result is valid when ``check(entry)`` succeeds and its timing record
    exists; anything else (missing, interrupted, corrupt) is removed and redone.
    """
    record = entry.with_name(entry.name + ".json")
    info = _read_json(record)
    if info is not None and entry.exists():
        try:
            check(entry)
            return float(info["seconds"]), False
        except Exception:  # noqa: BLE001 - any failure to read means the entry is corrupt
            pass
    for p in (entry, record):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    t0 = time.perf_counter()
    make(entry)
    seconds = time.perf_counter() - t0
    _write_json(record, {"seconds": seconds})
    return seconds, True


def scene_data(scene, devices: bool = True) -> dict:
    """Everything a scene's simulation depends on (after overrides and variants), as plain data.

    Without ``devices``: what its transport and ground truth depend on (the
    display and camera shape only the captured frames).
    """
    keys = ["camera", "backdrop", "ambient", "render", "spectra", "channels", "objects"]
    keys += ["display", "sensor"] if devices else []
    return {"scene": scene.name, "source": scene.source, **{k: getattr(scene, k) for k in keys}}


def _acq_stage(scene, settings: dict, mode: str, cache: Path, versions: dict):
    """Cache key and directory of a run's acquisition (its scene carries k, sigma and seed)."""
    key = digest({"scene": scene_data(scene), "settings": settings, "mode": mode, "acquisition": scene.acquisition,
                  "versions": versions})
    return key, cache / "acquisitions" / key


def _plan_run(run: dict, settings: dict, seen: set):
    """The scene of a run with its overrides, and why it is skipped (or None)."""
    from simulate.scene import load_scene

    base = load_scene(run["scene"]).override(**settings)
    reason = skip_reason(run, base.n, seen)
    if reason:
        return None, reason
    if run["dispersion"] is False and not base.dispersive():
        return None, "dispersion = false changes nothing: the scene has no dispersive glass"
    if run["precompensate"] is True and (base.display["gamma"] if run["gamma"] == "scene" else run["gamma"]) == 1:
        return None, "pre-compensation changes nothing on a display with gamma 1"
    sigma = run["sigma"] if run["method"] == "qian" else full_sigma(base.n, run["k"])
    return base.override(k=run["k"], sigma=sigma, seed=run["seed"], **variant(run)), None


def variant(run: dict) -> dict:
    """A run's :data:`VARIANT_KEYS` as ``Scene.override`` arguments ('scene' and noise 0 keep the scene's own)."""
    out = {k: (None if run[k] == "scene" else run[k]) for k in VARIANT_KEYS}
    if out["noise"] == 0:
        out["noise"] = None
    return out


#: Mitsuba/drjit renders from one thread of a process at a time (a Dask worker may run several).
_RENDER_LOCK = threading.Lock()


def truth_key(scene, settings: dict, mode: str, versions: dict) -> str:
    """What an acquisition's transport and ground truth depend on: not ``k``, ``sigma``, display or camera."""
    return digest({"scene": scene_data(scene, devices=False), "settings": settings, "mode": mode,
                   "versions": versions})


def simulate_stage(scene, settings: dict, mode: str, cache: Path, versions: dict, reuse: Path | None = None) -> float:
    """The acquisition of a scene (cached); returns its simulation seconds.

    ``reuse``: a finished acquisition with the same :func:`truth_key`, whose
    transport and ground truth are copied instead of traced and rendered again.
    """
    from simulate.acquisition import open_acquisition
    from simulate.pipeline import simulate

    _, acq_dir = _acq_stage(scene, settings, mode, cache, versions)
    donor = reuse if reuse is not None and (Path(reuse).with_name(Path(reuse).name + ".json")).exists() else None
    with _RENDER_LOCK:
        seconds, _ = _stage(acq_dir, lambda p: simulate(scene, p, mode=mode, progress=False, reuse=donor),
                            lambda p: open_acquisition(p).truth["mask"])
    return seconds


def run_one(run: dict, scene, settings: dict, mode: str, cache: Path, versions: dict,
            reuse: Path | None = None) -> dict:
    """Every stage of one run (each cached); a row of the results table."""
    from extract.matte import load_matte
    from extract.pipeline import extract

    from .metrics import evaluate

    # the grid's sigma is what was asked; the metrics' sigma = m / 2n is what was captured
    row = {("sigma_requested" if k == "sigma" else k): v for k, v in run.items()}
    try:
        acq_key, acq_dir = _acq_stage(scene, settings, mode, cache, versions)
        t_sim = simulate_stage(scene, settings, mode, cache, versions, reuse)
        matte_key = digest({"acq": acq_key, "method": run["method"], "solver": run["solver"],
                            "threshold": run["threshold"]})
        matte_dir = cache / "mattes" / f"{matte_key}.zarr"
        t_ext, _ = _stage(matte_dir, lambda p: extract(
            acq_dir, method=run["method"], solver=run["solver"], threshold=run["threshold"], progress=False).save(p),
            load_matte)
        metrics_file = cache / "metrics" / f"{matte_key}.metrics"
        t_eval, _ = _stage(metrics_file, lambda p: _write_json(p, evaluate(load_matte(matte_dir), acq_dir)),
                           lambda p: json.loads(p.read_text())["mse"])
        metrics = _flat(json.loads(metrics_file.read_text()))
        images = cache / "images" / matte_key
        _stage(images, lambda p: _write_images(p, matte_dir, acq_dir), _check_images)
        return {**row, "status": "ok", "reason": "", **metrics, "simulate_seconds": t_sim,
                "extract_wall_seconds": t_ext, "evaluate_seconds": t_eval, "acquisition": acq_key, "matte": matte_key}
    except Exception as err:  # noqa: BLE001 - one failed run must not lose the others
        return {**row, "status": "error", "reason": f"{type(err).__name__}: {err}"}


def _flat(metrics: dict) -> dict:
    """Metrics as table columns: per-channel lists become ``mse_<channel>`` columns, other lists go."""
    names = metrics.pop("channels", [])
    for key in ("mse_per_channel", "colour_mse_per_channel"):
        values = metrics.pop(key, None)
        if values is not None and len(names) > 1:
            metrics.update({f"{key.removesuffix('_per_channel')}_{c}": v for c, v in zip(names, values, strict=True)})
    return {k: v for k, v in metrics.items() if not isinstance(v, list)}


#: Pictures every run's image entry holds (see evaluate.images.run_images).
IMAGES = ("truth", "composite", "error", "zoom0", "zoom1", "mask", "rho", "F", "source")


def _check_images(path: Path) -> None:
    missing = [name for name in IMAGES if not (path / f"{name}.png").is_file()]
    if missing:
        msg = f"{path} lacks {missing}"
        raise FileNotFoundError(msg)


def _write_images(path: Path, matte_dir: Path, acq_dir: Path) -> None:
    """The run's truth, composite and error pictures, written atomically as a directory."""
    from extract.matte import load_matte
    from simulate.acquisition import open_acquisition

    from .images import run_images

    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    for name, data in run_images(load_matte(matte_dir), open_acquisition(acq_dir)).items():
        (tmp / f"{name}.png").write_bytes(data)
    os.replace(tmp, path)


def run_sweep(sweep: Sweep, out: str | os.PathLike, progress: bool = True, scheduler: str | None = None) -> Path:
    """Run every run of a sweep (cached), write ``OUT/results.csv`` and ``OUT/provenance.json``.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``): runs go
        to its workers, which must share ``OUT``. Acquisitions are built first,
        one task each, so no two workers simulate the same one.
    """
    from tqdm.auto import tqdm

    out = Path(out)
    cache = out / "cache"
    for sub in ("acquisitions", "mattes", "metrics", "images", "pairs"):
        (cache / sub).mkdir(parents=True, exist_ok=True)
    settings = dict(sweep.settings)
    mode = settings.pop("mode", "transport")
    versions = _versions()
    runs = expand(sweep)
    rows, todo, seen = [None] * len(runs), [], set()
    for i, run in enumerate(runs):
        named = {("sigma_requested" if k == "sigma" else k): v for k, v in run.items()}
        try:
            scene, reason = _plan_run(run, settings, seen)
        except Exception as err:  # noqa: BLE001 - e.g. an unknown scene: record it, go on
            rows[i] = named | {"status": "error", "reason": f"{type(err).__name__}: {err}"}
            continue
        if reason:
            rows[i] = named | {"status": "skipped", "reason": reason}
        else:
            todo.append((i, run, scene))
    pairs = [(run, scene) for _, run, scene in todo]
    if scheduler:
        done = _run_distributed(pairs, settings, mode, cache, versions, scheduler, progress)
    else:
        donors, done = {}, []
        for run, scene in tqdm(pairs, desc="sweep", unit="run", disable=not progress):
            key = truth_key(scene, settings, mode, versions)
            row = run_one(run, scene, settings, mode, cache, versions, reuse=donors.get(key))
            if row["status"] == "ok":
                donors.setdefault(key, cache / "acquisitions" / row["acquisition"])
            done.append(row)
    for (i, _, _), row in zip(todo, done, strict=True):
        rows[i] = row
    dispersion_pairs(rows, cache)
    results = write_results(rows, out / "results.csv")
    _write_json(out / "provenance.json", {
        "sweep": str(sweep.path), "sweep_file": sweep.source, "settings": sweep.settings, "versions": versions,
        "scheduler": scheduler or "local", "git_commit": _git_commit(), "machine": platform.platform(),
        "python": sys.version.split()[0], "cpus": os.cpu_count(), "runs": len(rows),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    return results


def _pair_key(r: dict) -> tuple:
    return tuple(str(r.get(k)) for k in GRID_KEYS if k != "dispersion")


def dispersion_pairs(rows: list[dict], cache: Path) -> None:
    """Score each dispersion-free run against its dispersive twin's ground truth (Fig. 6), in place.

    For runs that differ only in ``dispersion``, the dispersion-free matte's
    composites are scored against the dispersive acquisition's truth
    (``mse_vs_dispersive``, ``colour_mse_vs_dispersive``): how much of the
    error a method would make by ignoring dispersion. Cached under
    ``cache/pairs``; also writes the picture of where the two composites differ.
    """
    ok = [r for r in rows if r and r.get("status") == "ok"]
    on = {_pair_key(r): r for r in ok if str(r.get("dispersion")) == "True"}
    for flat in (r for r in ok if str(r.get("dispersion")) == "False"):
        disp = on.get(_pair_key(flat))
        if disp is None:
            continue
        key = digest({"flat": flat["matte"], "dispersive": disp["matte"], "acq": disp["acquisition"]})
        entry = cache / "pairs" / f"{key}.pair"
        entry.parent.mkdir(parents=True, exist_ok=True)
        _stage(entry, lambda p, f=flat, d=disp: _write_pair(p, cache, f, d), lambda p: json.loads(p.read_text())["mse"])
        info = json.loads(entry.read_text())
        flat.update({"mse_vs_dispersive": info["mse"], "pair": key,
                     **({"colour_mse_vs_dispersive": info["colour_mse"]} if "colour_mse" in info else {})})
        disp["pair"] = key


def _write_pair(path: Path, cache: Path, flat: dict, disp: dict) -> None:
    from extract.matte import load_matte
    from simulate.acquisition import open_acquisition

    from .images import composite_difference
    from .metrics import colour_errors, composite_errors

    acq = open_acquisition(cache / "acquisitions" / disp["acquisition"])
    mask = acq.truth["mask"][:]
    m_flat = load_matte(cache / "mattes" / f"{flat['matte']}.zarr")
    m_disp = load_matte(cache / "mattes" / f"{disp['matte']}.zarr")
    info = {"mse": float(np.mean(composite_errors(m_flat, acq, mask))), **colour_errors(m_flat, acq, mask)}
    png = composite_difference(m_disp, m_flat, acq)
    if png is not None:
        (path.parent / f"{path.stem}.png").write_bytes(png)
    _write_json(path, info)


def _simulate_task(scene, reuse, settings, mode, cache, versions) -> float:
    """:func:`simulate_stage` with the donor second, so ``client.map`` can map it."""
    return simulate_stage(scene, settings, mode, cache, versions, reuse)


def _run_distributed(todo, settings, mode, cache, versions, scheduler, progress) -> list[dict]:
    """Runs on a Dask cluster: unique acquisitions first, then every run."""
    from dask.distributed import Client, as_completed
    from tqdm.auto import tqdm

    with Client(scheduler) as client:
        unique = {}
        for _, scene in todo:
            key, path = _acq_stage(scene, settings, mode, cache, versions)
            unique.setdefault(key, (scene, path))
        # first one acquisition per ground truth, then the others reuse it
        donors, rest = {}, []
        for scene, path in unique.values():
            tk = truth_key(scene, settings, mode, versions)
            if tk in donors:
                rest.append((scene, donors[tk][1]))
            else:
                donors[tk] = (scene, path)
        for batch in ([(s, None) for s, _ in donors.values()], rest):
            sims = client.map(_simulate_task, [s for s, _ in batch], [r for _, r in batch], settings=settings,
                              mode=mode, cache=cache, versions=versions, pure=False)
            # a failed simulation is retried, and its error recorded, by the run that needs it
            for _ in tqdm(as_completed(sims), total=len(sims), desc="simulating", disable=not progress):
                pass
        futures = client.map(run_one, [r for r, _ in todo], [s for _, s in todo], settings=settings, mode=mode,
                             cache=cache, versions=versions, pure=False)
        return client.gather(futures)


def write_results(rows: list[dict], path: Path) -> Path:
    """A tidy CSV, one row per run, every column any row has (atomic write)."""
    columns = []
    for r in rows:
        columns += [c for c in r if c not in columns]
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)
    return path


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results table, numbers parsed."""
    def parse(v):
        for cast in (int, float):
            try:
                return cast(v)
            except ValueError:
                pass
        return v

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(f)]
