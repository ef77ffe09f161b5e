"""Baseline: basis pursuit solved pixel by pixel with spgl1 (van den Berg & Friedlander).

This is how a straightforward (e.g. MATLAB) implementation of Eq. (3) runs:
one solver call per pixel, real and imaginary parts as separate unknowns. It
exists to be compared with (``benchmarks/extract_throughput.py``); it is not
fast. Needs ``pip install spgl1``.
"""

from __future__ import annotations

import numpy as np

from .common import SolverResult, noise_target, residual


def spgl1_per_pixel(op, y: np.ndarray, iter_lim: int = 2000, noise: np.ndarray | None = None) -> SolverResult:
    """``min ||x||_1 s.t. A x = y`` for each pixel separately (``spgl1.spg_bp``).

    With ``noise`` (per pixel, relative to ``||y||``): basis pursuit denoise,
    ``min ||x||_1 s.t. ||A x - y|| <= noise ||y||`` (``spgl1.spg_bpdn``).
    """
    try:
        from spgl1 import spg_bp, spg_bpdn
    except ModuleNotFoundError as err:
        msg = "solver 'spgl1' needs the spgl1 package: pip install spgl1"
        raise ModuleNotFoundError(msg) from err
    y = np.asarray(y, dtype=float)
    target = noise_target(noise, len(y)) * np.linalg.norm(y, axis=1)
    X = np.zeros((len(y), op.shape[1]), dtype=complex)
    iters = np.zeros(len(y), dtype=int)
    for p in range(len(y)):
        if not y[p].any():
            continue
        if noise is None:
            x, _, _, info = spg_bp(op.real, y[p], verbosity=0, iter_lim=iter_lim)
        else:
            x, _, _, info = spg_bpdn(op.real, y[p], target[p], verbosity=0, iter_lim=iter_lim)
        X[p] = x[0::2] + 1j * x[1::2]
        iters[p] = info["niters"]
    return SolverResult.of(X, residual(op, y, X), iters)
