"""A user's own environment-matting method, in one file: least squares over each family's whole band.

Nothing to install: name the file where a method's name goes,

    envmatte methods tests/plugins/lstsq_method.py:METHOD
    envmatte simulate sphere -o acq --method tests/plugins/lstsq_method.py:METHOD --sigma 1
    envmatte extract acq -o m.zarr --method tests/plugins/lstsq_method.py:METHOD

or in a sweep's ``method = [...]``. (An installed package would declare it as
an entry point instead: ``[project.entry-points."envmatte.methods"]
lstsq = "mypkg.lstsq_method:METHOD"``; see docs/methods.md.)

The method: Eq. (3) solved by plain least squares on every frequency of the
band, no sparsity prior. It needs ``M >= 2 n / k`` frames per family (each of
the ``n / k`` complex unknowns is two reals); with every frame captured the
band's columns are orthogonal and it gives exactly the DFT method's
coefficients, which the tests check.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envmatte.acquisition.plan import make_plan
from envmatte.errors import AcquisitionError
from envmatte.extract.frequency import check_families, extract_lines
from envmatte.extract.operators import FrequencyOperator
from envmatte.extract.params import SECTION_T, SIGMA, K
from envmatte.extract.solvers.common import lstsq_support
from envmatte.registry import Method, Parameter


def transform(y: np.ndarray, fam, noise=None):
    """One family's frames -> the band's complex content, by least squares (``noise`` unused: nothing to stop)."""
    op = FrequencyOperator(fam.omega, fam.freqs, fam.N)
    X, residual = lstsq_support(op, y, np.ones((len(y), op.shape[1]), dtype=bool), with_residual=True)
    return X, residual, np.zeros(len(y), dtype=bool)


def plan(n: int, seed: int = 0, k: int = 2, sigma: float = 1.0):
    """The paper's backdrops at cost ``sigma``, refused when too few frames determine the band."""
    p = make_plan(n, k, sigma, seed=seed)
    if p.M < 2 * n // k:
        msg = f"lstsq needs M >= 2n/k = {2 * n // k} frames per family; sigma={sigma} gives M={p.M}"
        raise ValueError(msg)
    return p


def needs(acq) -> None:
    for fam in (f for fl in check_families(acq, method="lstsq").values() for f in fl):
        if fam.M < 2 * fam.n // fam.k:
            msg = f"method 'lstsq' needs M >= {2 * fam.n // fam.k} frames per family; the {fam.axis} family has {fam.M}"
            raise AcquisitionError(msg)


def extract(acq, fg, *, threshold, progress=True, workers=None, batch=None):
    return extract_lines(acq, fg, transform, threshold=threshold, max_lines=64, desc="extracting (lstsq)",
                         progress=progress, workers=workers, batch=batch)


METHOD = Method(
    name="lstsq", paper="(an example plug-in: Eq. (3) by least squares)",
    captures="the paper's cosine row/column backdrops, at least 2n/k frame ids per family",
    # the paper's k and sigma (declared by meaning, so a sweep's bare k and sigma reach it and qian alike;
    # its own sigma default: every frame)
    parameters=(K, dataclasses.replace(SIGMA, default=1.0),
                Parameter("threshold", 0.5, "T of Section 4.3.2", meaning=SECTION_T)),
    plan=plan, needs=needs, extract=extract,
    assumes="row times column (separable) transport; at least 2n/k frames per family",
    # its mattes hold row and column weights: qian-diagonal may start from them (--param base=...)
    marginals=True)
