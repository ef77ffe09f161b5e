"""Extraction methods by name: the registry, and the two frequency methods built in.

- ``qian``: Qian, Gong & Yang 2015, Eq. (3): compressive sensing on the ``M``
  captured frames of each family with a solver from :mod:`extract.solvers`
  (DGS by default).
- ``dft``: Zhu & Yang 2004: the DFT of all ``N`` frames of each family.

Each entry (:class:`envmatte.registry.Method`) declares its backdrop plan,
its parameters, what an acquisition must hold, and its extractor; plug-ins
join through the ``envmatte.methods`` entry-point group or a ``module:ATTR``
/ ``file.py:ATTR`` reference in place of a name (``docs/methods.md``).
"""

from __future__ import annotations

import numpy as np

from envmatte.registry import Method, Parameter, Registry
from envmatte.simulate import backdrops, phases
from envmatte.simulate.plan import make_plan

from . import weights
from .frequency import MAX_LINES, check_families, extract_lines
from .operators import FrequencyOperator
from .solvers import SOLVERS


def qian_transform(solver: str = "dgs", **options):
    """Eq. (3) by a named solver, any ``M <= N`` frames: a ``(y, family, noise) -> (X, residual, capped)``."""
    solve = SOLVERS.lookup(solver)

    def transform(y: np.ndarray, fam, noise=None):
        r = solve(FrequencyOperator(fam.omega, fam.freqs, fam.N), y, noise=noise, **options)
        return r.X, r.residual, r.capped

    return transform


def dft_transform(y: np.ndarray, fam, noise=None):
    """Zhu & Yang's frequency method: ``X_f = (2/N) DFT(y)[f]`` over all ``N`` frames (``noise`` is not needed)."""
    Y = np.fft.rfft(y, axis=1)
    X = (2.0 / fam.N) * Y[:, fam.freqs]
    # Parseval: the fraction of the signal's energy outside the band is the residual
    yy = np.einsum("bm,bm->b", y, y)
    band = (fam.N / 2) * np.sum(np.abs(X) ** 2, axis=1)
    res = np.sqrt(np.clip(1 - band / np.where(yy > 0, yy, 1.0), 0.0, None))
    return X, np.where(yy > 0, res, 0.0), np.zeros(len(y), dtype=bool)


def full_sigma(n: int, k: int) -> float:
    """Measurement cost of capturing every frame id (what the DFT method needs)."""
    return phases.n_settings(k) * backdrops.period(n, k) / n


def sensor_model(acq, model) -> dict | None:
    """The camera noise model an extraction uses: ``'auto'`` reads the manifest's ``sensor``; an ideal one is None."""
    from envmatte.simulate.devices import check_sensor, is_ideal_sensor

    sensor = acq.manifest.get("sensor") if model == "auto" else model
    if sensor is None:
        return None
    check_sensor(sensor)
    return None if is_ideal_sensor(sensor) else sensor


def _check_noise(value) -> None:
    if value is not None and value != "auto" and not isinstance(value, dict):
        msg = f"noise_model must be 'auto', a sensor table or None, got {value!r}"
        raise ValueError(msg)


def _check_threshold(value) -> None:
    weights.normalise_threshold(np.zeros((1, 1)), value)


def _check_lines(value) -> None:
    if not isinstance(value, (int, np.integer)) or value < 1:
        msg = f"max_lines must be a positive integer, got {value!r}"
        raise ValueError(msg)


def _check_options(value) -> None:
    if value is not None and not isinstance(value, dict):
        msg = f"solver_options must be a dict of solver keyword arguments, got {value!r}"
        raise ValueError(msg)


#: Parameters the frequency methods share.
K = Parameter("k", 2, "phase regions (1 or even, dividing n; Section 4.1)", "capture")
O = Parameter("o", backdrops.DEFAULT_O, "period offset o in [10, 15] (Section 4.1)", "capture")
CANDIDATES = Parameter("phase_candidates", phases.CANDIDATES,
                       "valid phase draws among which the best-conditioned is kept (1 = the paper's)", "capture")
THRESHOLD = Parameter("threshold", weights.PAPER_THRESHOLD,
                      "T of Section 4.3.2, relative to each pixel's largest line weight", check=_check_threshold)
LINES = Parameter("max_lines", MAX_LINES, "rows / columns kept per pixel", check=_check_lines)


def _qian_plan(n: int, seed: int = 0, k: int = 2, sigma: float = 0.1, o: int = backdrops.DEFAULT_O,
               phase_candidates: int = phases.CANDIDATES):
    return make_plan(n, k, sigma, seed=seed, o=o, phase_candidates=phase_candidates)


def _dft_plan(n: int, seed: int = 0, k: int = 2, o: int = backdrops.DEFAULT_O,
              phase_candidates: int = phases.CANDIDATES):
    return make_plan(n, k, full_sigma(n, k), seed=seed, o=o, phase_candidates=phase_candidates)


def _qian(acq, fg, *, solver, threshold, max_lines, solver_options, noise_model, progress=True, workers=None,
          batch=None):
    sensor = sensor_model(acq, noise_model)
    matte = extract_lines(acq, fg, qian_transform(solver, **(solver_options or {})), threshold=threshold,
                          max_lines=max_lines, sensor=sensor, desc=f"extracting (qian/{solver})",
                          progress=progress, workers=workers, batch=batch)
    matte.meta["noise_model"] = sensor
    return matte


def _dft(acq, fg, *, threshold, max_lines, progress=True, workers=None, batch=None):
    return extract_lines(acq, fg, dft_transform, threshold=threshold, max_lines=max_lines, desc="extracting (dft)",
                         progress=progress, workers=workers, batch=batch)


QIAN = Method(
    name="qian", paper="Qian, Gong & Yang, ICCV 2015 (frequency-based environment matting by compressive sensing)",
    captures="cosine row/column backdrops, M of the period's N frame ids per family and phase setting",
    parameters=(K, Parameter("sigma", 0.1, "measurement cost m / 2n (Section 5.1)", "capture"), O, CANDIDATES,
                Parameter("solver", "dgs", f"solver of Eq. (3): one of {sorted(SOLVERS)}",
                          check=lambda v: SOLVERS.lookup(v)),
                THRESHOLD, LINES,
                Parameter("solver_options", None, 'solver keyword arguments, e.g. {"K": 4} or {"lam": 0.02}',
                          check=_check_options),
                Parameter("noise_model", "auto", "camera noise model that stops the solver at the noise level: "
                          "'auto' (the manifest's sensor), a sensor table, or None", check=_check_noise)),
    plan=_qian_plan, needs=lambda acq: check_families(acq, method="qian"), extract=_qian)

DFT = Method(
    name="dft", paper="Zhu & Yang, Pacific Graphics 2004 (frequency-based environment matting)",
    captures="cosine row/column backdrops, every one of the period's N frame ids per family and phase setting",
    parameters=(K, O, CANDIDATES, THRESHOLD, LINES),
    plan=_dft_plan, needs=lambda acq: check_families(acq, complete=True, method="dft"), extract=_dft)

METHODS = Registry("method", {"qian": QIAN, "dft": DFT}, group="envmatte.methods", kind=Method)


def get_method(name: str) -> Method:
    """Method entry by name (or ``module:ATTR`` / ``file.py:ATTR`` reference); an unknown name lists the known ones."""
    return METHODS.lookup(name)
