"""Capturing for a method: its plan, then, for an adaptive method, round after round of what it asks for.

A method whose entry has ``refine`` (:class:`envmatte.registry.Method`) chooses each next round of
backdrops from the frames so far; the simulator composes them from the scene's traced transport
(:func:`simulate.extend.extend`). The caller hands in the method's plan and ``refine``: the simulator
knows no method.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError

from .extend import extend, transport_mode
from .pipeline import simulate

#: Rounds an adaptive capture may take at most (one per wavelet level, say).
MAX_ROUNDS = 32


def capture(scene, out: str | os.PathLike, plan, *, method: str | None = None, refine: Callable | None = None,
            mode: str = "transport", overwrite: bool = False, progress: bool = True, reuse=None) -> Path:
    """Simulate ``plan`` (recorded as ``method``'s); with ``refine``, extend the acquisition until it asks
    for nothing more.

    Parameters
    ----------
    refine : callable, optional
        ``refine(acquisition)`` -> the next round's frame entries (empty: done), an adaptive method's
        ``Method.refine``.

    Raises
    ------
    AcquisitionError
        If an adaptive method is asked for in direct mode (its frames are composed from the transport).
    """
    if refine is not None and mode != "transport":
        msg = f"method {method!r} is adaptive: its rounds are composed from the traced transport (--mode transport)"
        raise AcquisitionError(msg)
    path = simulate(scene, out, mode=mode, overwrite=overwrite, progress=progress, reuse=reuse, plan=plan,
                    method=method)
    mode = None  # (made at the first round, then kept: its operators are the same every round)
    for r in range(MAX_ROUNDS if refine is not None else 0):
        a = open_acquisition(path)
        more = refine(a)
        if not more:
            break
        mode = transport_mode(scene, a) if mode is None else mode
        extend(scene, path, more, stream=f"round-{r + 1}", mode=mode)
    return path
