"""Solvers for Eq. (3), chosen by name: each takes a measurement operator and a
batch of observations (one row per pixel, one shared matrix) and returns the
batch of complex solutions plus named diagnostics.

    X, info = get_solver("dgs")(op, y, **options)

``info["residual"]`` is the relative residual ``||y - A X|| / ||y||`` per pixel.
"""

from __future__ import annotations

from simulate.registry import lookup

from .dgs import adadgs, dgs
from .fista import fista
from .perpixel import spgl1_per_pixel

#: ``spgl1`` is the per-pixel baseline (slow on purpose), not a production solver.
SOLVERS = {"dgs": adadgs, "fista": fista, "spgl1": spgl1_per_pixel}


def get_solver(name: str):
    """Solver function by name; an unknown name lists the known ones."""
    return lookup(SOLVERS, name, "solver")


__all__ = ["SOLVERS", "adadgs", "dgs", "fista", "get_solver", "spgl1_per_pixel"]
