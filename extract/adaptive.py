"""Capturing for a method: its plan, then, for an adaptive method, round after round of what it asks for.

A method whose entry has ``refine`` (:class:`envmatte.registry.Method`)
chooses each next round of backdrops from the frames so far; the simulator
composes them from the scene's traced transport (:func:`simulate.extend.extend`).
"""

from __future__ import annotations

import os
from pathlib import Path

#: Rounds an adaptive capture may take at most (one per wavelet level, say).
MAX_ROUNDS = 32


def capture(scene, out: str | os.PathLike, method, plan, mode: str = "transport", overwrite: bool = False,
            progress: bool = True, reuse=None) -> Path:
    """Simulate ``plan`` for ``method``; if it is adaptive, extend the acquisition until it asks for nothing more.

    Raises
    ------
    AcquisitionError
        If an adaptive method is asked for in direct mode (its frames are composed from the transport).
    """
    from envmatte.errors import AcquisitionError
    from envmatte.simulate.acquisition import open_acquisition
    from envmatte.simulate.extend import extend
    from envmatte.simulate.pipeline import simulate

    if method.adaptive and mode != "transport":
        msg = f"method {method.name!r} is adaptive: its rounds are composed from the traced transport (--mode transport)"
        raise AcquisitionError(msg)
    path = simulate(scene, out, mode=mode, overwrite=overwrite, progress=progress, reuse=reuse, plan=plan,
                    method=method.name)
    for r in range(MAX_ROUNDS if method.adaptive else 0):
        more = method.refine(open_acquisition(path))
        if not more:
            break
        extend(scene, path, more, stream=f"round-{r + 1}")
    return path
