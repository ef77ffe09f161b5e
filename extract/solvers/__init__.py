"""Solvers for Eq. (3), chosen by name: each takes a measurement operator and a
batch of observations (one row per pixel, one shared matrix) and returns a
:class:`SolverResult` (the batch of complex solutions and their diagnostics).

    result = SOLVERS["dgs"](op, y, noise=None, **options)

Every solver takes ``noise`` (per pixel, the relative residual the camera's
noise alone leaves; None: fit as closely as the solver can), and no solver
accepts an option it does not use: a misspelt option is a TypeError.
"""

from __future__ import annotations

from envmatte.registry import Registry

from .common import SolverResult
from .dgs import adadgs, dgs
from .fista import fista
from .perpixel import spgl1_per_pixel

#: ``spgl1`` is the per-pixel baseline (slow on purpose), not a production solver.
SOLVERS = Registry("solver", {"dgs": adadgs, "fista": fista, "spgl1": spgl1_per_pixel})


def get_solver(name: str):
    """Solver function by name; an unknown name lists the known ones."""
    return SOLVERS.lookup(name)


__all__ = ["SOLVERS", "SolverResult", "adadgs", "dgs", "fista", "get_solver", "spgl1_per_pixel"]
