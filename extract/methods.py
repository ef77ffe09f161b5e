"""Extraction methods by name: how a family's frames become frequency content ``X``.

- ``qian``: Qian, Gong & Yang 2015, Eq. (3): compressive sensing on the ``M``
  captured frames with a solver from :mod:`extract.solvers` (DGS by default).
- ``dft``: Zhu & Yang 2004: the DFT of all ``N`` frames of each family.

Both return ``(X, residual, capped)`` per pixel (``capped``: the fit wanted
more unknowns than the frames determine); phase inference, thresholds and Eq.
(4) are shared (:mod:`extract.phase`, :mod:`extract.weights`).
"""

from __future__ import annotations

import numpy as np

from simulate.acquisition import AcquisitionError
from simulate.registry import lookup

from .operators import FrequencyOperator
from .solvers import get_solver


def qian(y: np.ndarray, fam, solver: str = "dgs", **options):
    """Eq. (3) by a named solver; any ``M <= N`` frames."""
    op = FrequencyOperator(fam.omega, fam.freqs, fam.N)
    X, info = get_solver(solver)(op, y, **options)
    return X, info["residual"], info.get("capped", np.zeros(len(y), dtype=bool))


def dft(y: np.ndarray, fam, **_):
    """Zhu & Yang's frequency method: ``X_f = (2/N) DFT(y)[f]`` over all ``N`` frames.

    Raises
    ------
    AcquisitionError
        If the family lacks any of the ``N`` frame ids.
    """
    if not fam.complete:
        full = max(1, fam.k // 2) * fam.N / fam.n
        msg = (f"method 'dft' needs all N={fam.N} frames of the {fam.axis}-based family "
               f"(phase setting {fam.q}); the acquisition has M={fam.M}. Use --method qian, "
               f"or capture every frame (simulate with --sigma {full:.4g})")
        raise AcquisitionError(msg)
    Y = np.fft.rfft(y, axis=1)
    X = (2.0 / fam.N) * Y[:, fam.freqs]
    # Parseval: the fraction of the signal's energy outside the band is the residual
    yy = np.einsum("bm,bm->b", y, y)
    band = (fam.N / 2) * np.sum(np.abs(X) ** 2, axis=1)
    res = np.sqrt(np.clip(1 - band / np.where(yy > 0, yy, 1.0), 0.0, None))
    return X, np.where(yy > 0, res, 0.0), np.zeros(len(y), dtype=bool)


METHODS = {"qian": qian, "dft": dft}


def get_method(name: str):
    """Method function by name; an unknown name lists the known ones."""
    return lookup(METHODS, name, "method")
