"""Parameters and checks the built-in methods share (``envmatte methods --long`` lists them per method)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from envmatte.acquisition import backdrops, phases
from envmatte.errors import AcquisitionError
from envmatte.registry import Parameter

from . import coherent, weights
from .frequency import MAX_LINES
from .noise import NoiseModel, backdrop_error, estimate_noise
from .solvers import SOLVERS


def sensor_model(acq, model, fg: np.ndarray | None = None):
    """The camera noise model an extraction uses (:class:`extract.noise.NoiseModel`, or None: no noise stop).

    ``model``: ``'estimate'`` (from the frames, :func:`extract.noise.estimate_noise`; needs ``fg``), a sensor
    table the caller passes (for a simulation, the camera its scene used: the extraction itself reads no
    setting of the simulator), a number (the noise's standard deviation at every intensity) or None (no noise
    stop). Any but None also carries the backdrops' own quantisation error (:func:`extract.noise.backdrop_error`,
    from the display the acquisition records); an ideal sensor with exact backdrops gives a silent model.
    """
    from envmatte.acquisition.devices import check_sensor, is_ideal_sensor

    if model is None:
        return None
    camera = NoiseModel(0.0, 0.0, "given")
    if model == "estimate" and fg is not None and np.asarray(fg).all():
        # every pixel the object's (mask='all', the caller's choice): no background to estimate from, and no
        # surprise to warn of; the backdrops' error still stops the fit
        camera = NoiseModel(0.0, 0.0, "none: no pixel outside the mask")
    elif model == "estimate":
        try:
            camera = estimate_noise(acq, fg)
        except AcquisitionError as err:  # e.g. mask='all': no pixel the object leaves alone
            warnings.warn(f"no camera noise estimate: {err}", stacklevel=3)
    elif isinstance(model, (int, float)):
        camera = NoiseModel(0.0, float(model) ** 2, "given")
    else:
        check_sensor(model)
        camera = NoiseModel(0.0, 0.0, "sensor") if is_ideal_sensor(model) else NoiseModel.from_sensor(model)
    return dataclasses.replace(camera, pattern=backdrop_error(acq.manifest))


def noise_stop(model):
    """The model the solvers stop at: None without one, or for a silent (noise-free) camera."""
    return None if model is None or model.silent else model


def _check_noise(value) -> None:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if value not in (None, "estimate") and not isinstance(value, dict) and not (number and value >= 0):
        msg = f"noise_model must be 'estimate', a noise standard deviation >= 0, a sensor table or None, got {value!r}"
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
K = Parameter("k", 2, "phase regions (1 or even, dividing n; Section 4.1)", "capture",
              meaning="k of Section 4.1: phase regions, each frequency reused with k phases")
O = Parameter("o", backdrops.DEFAULT_O, "period offset o in [10, 15] (Section 4.1)", "capture")  # noqa: E741
CANDIDATES = Parameter("phase_candidates", phases.CANDIDATES,
                       "valid phase draws among which the best-conditioned is kept (1 = the paper's)", "capture")
#: What Section 4.3.2's threshold is, whatever default or doc a method gives it (:meth:`Parameter.same_as`).
SECTION_T = "Section 4.3.2's T: line weights below it, relative to a pixel's largest, are dropped"
THRESHOLD = Parameter("threshold", weights.PAPER_THRESHOLD,
                      "T of Section 4.3.2, relative to each pixel's largest line weight", check=_check_threshold,
                      meaning=SECTION_T)
SIGMA = Parameter("sigma", 0.1, "measurement cost m / 2n (Section 5.1)", "capture",
                  meaning="sigma of Section 5.1: the measurement cost m / 2n")
LINES = Parameter("max_lines", MAX_LINES, "rows / columns kept per pixel", check=_check_lines)


def check_fraction(name: str, closed: bool = False):
    """A check that a value lies in ``[0, 1)`` (``closed``: ``[0, 1]``)."""
    def check(value) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not (
                0 <= value <= 1 if closed else 0 <= value < 1):
            msg = f"{name} must be in [0, 1{']' if closed else ')'}, got {value!r}"
            raise ValueError(msg)
    return check


def check_positive(name: str):
    """A check that a value is a positive integer."""
    def check(value) -> None:
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            msg = f"{name} must be a positive integer, got {value!r}"
            raise ValueError(msg)
    return check


SOLVER_OPTIONS = Parameter("solver_options", None, 'solver keyword arguments, e.g. {"K": 4} or {"lam": 0.02}',
                           check=_check_options)
NOISE_MODEL = Parameter("noise_model", "estimate", "camera noise that stops the solver at the noise level: "
                        "'estimate' (from the frames), its standard deviation, a sensor table, or None", check=_check_noise)
SOLVER = Parameter("solver", "dgs", f"solver of Eq. (3): one of {sorted(SOLVERS)}", check=lambda v: SOLVERS.lookup(v))


def _check_gamma(value) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 <= value < float("inf"):
        msg = f"ebic_gamma must be a number >= 0 (the extended BIC's gamma; 0: the plain BIC), got {value!r}"
        raise ValueError(msg)


EBIC_GAMMA = Parameter("ebic_gamma", coherent.GAMMA, "the extended BIC's gamma: a weight stays where it explains "
                       "more than sigma^2 (log M + 2 gamma log J) of the residual, J candidate lines (0: the plain BIC)",
                       check=_check_gamma)


def section_threshold(method, options) -> float | None:
    """The Section 4.3.2 ``T`` a method ran at: ``options``' value of the parameter it declares with that
    meaning, else that parameter's default (None: the method declares no such threshold)."""
    for p in method.parameters:
        if p.meaning == SECTION_T:
            return float(options.get(p.name, p.default))
    return None
