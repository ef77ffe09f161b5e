"""Capturing more frames of a simulated acquisition: the simulator as an adaptive method's camera.

An adaptive method (Peers & Dutre's wavelets) chooses its next backdrops from
the frames it has seen. A real setup would show them and photograph them; the
simulator composes them from the acquisition's own traced transport (``F + T
B``, exact by linearity, the same light the first frames saw) and appends
them. The acquisition is rewritten in a hidden sibling directory and renamed
into place, so a failure leaves the previous frames intact.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from envmatte.acquisition import store as acq

from . import modes
from .transport import transports


def extend(scene, path: str | os.PathLike, entries: list[dict], stream: str, mode=None) -> Path:
    """Append frames showing ``entries`` to the acquisition at ``path``, composed from its transport.

    Parameters
    ----------
    scene : simulate.scene.Scene
        The scene the acquisition was simulated from (its display and camera shape the new frames).
    entries : list of dict
        Frame entries (the acquisition format's), in capture order.
    stream : str
        Names the camera-noise stream of these frames, so each round's noise is its own.
    mode : simulate.modes.TransportMode, optional
        The acquisition's transport mode (:func:`transport_mode`), for a caller that extends it round after
        round: made once, it keeps its operators; default a new one.

    Raises
    ------
    AcquisitionError
        If the acquisition has no traced transport (a photographed or direct-mode acquisition
        cannot be extended: its light cannot be composed again).
    """
    path = Path(path)
    a = acq.open_acquisition(path)
    if a.manifest.get("provenance", {}).get("mode") != "transport":
        msg = (f"{path}: only a transport-mode simulation can capture more frames on demand "
               "(an adaptive method needs --mode transport)")
        raise acq.AcquisitionError(msg)
    if not entries:
        return path
    mode = transport_mode(scene, a) if mode is None else mode
    h, w, c = a.shape
    old = a.frames
    with acq.staged(path, overwrite=True, tag="extend", make=False) as tmp:
        shutil.copytree(path, tmp, ignore=shutil.ignore_patterns("frames.zarr"))
        new = acq.create_frames(tmp / "frames.zarr", h, w, c, old.shape[3] + len(entries))
        buf = np.empty((h, w, c, len(entries)), np.float32)
        mode.write(entries, buf, stream=stream)
        # the old frames and the new, a row of chunks at a time: each chunk (every frame of its pixels) is
        # written once (writing the old frames first, then the new, compressed every chunk twice)
        for y0 in range(0, h, acq.CHUNK):
            new[y0:y0 + acq.CHUNK] = np.concatenate([old[y0:y0 + acq.CHUNK], buf[y0:y0 + acq.CHUNK]], axis=3)
        manifest = dict(a.manifest)
        start = len(manifest["frames"])
        manifest["frames"] = manifest["frames"] + [dict(e, index=start + i) for i, e in enumerate(entries)]
        acq.write_manifest(tmp, manifest)
    return path


def transport_mode(scene, a) -> modes.TransportMode:
    """The mode that composes more frames of acquisition ``a`` (an opened acquisition) from its transport."""
    return modes.TransportMode(scene, transports=transports(a))
