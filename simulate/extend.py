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


def extend(scene, path: str | os.PathLike, entries: list[dict], stream: str) -> Path:
    """Append frames showing ``entries`` to the acquisition at ``path``, composed from its transport.

    Parameters
    ----------
    scene : simulate.scene.Scene
        The scene the acquisition was simulated from (its display and camera shape the new frames).
    entries : list of dict
        Frame entries (the acquisition format's), in capture order.
    stream : str
        Names the camera-noise stream of these frames, so each round's noise is its own.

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
    mode = modes.TransportMode(scene, transports=transports(a))
    h, w, c = a.shape
    old = a.frames
    with acq.staged(path, overwrite=True, tag="extend", make=False) as tmp:
        shutil.copytree(path, tmp, ignore=shutil.ignore_patterns("frames.zarr"))
        new = acq.create_frames(tmp / "frames.zarr", h, w, c, old.shape[3] + len(entries))
        for y0 in range(0, h, acq.CHUNK):  # the old frames, tile row by tile row
            new[y0:y0 + acq.CHUNK, :, :, :old.shape[3]] = old[y0:y0 + acq.CHUNK]
        buf = np.empty((h, w, c, len(entries)), np.float32)
        mode.write(entries, buf, stream=stream)
        new[:, :, :, old.shape[3]:] = buf
        manifest = dict(a.manifest)
        start = len(manifest["frames"])
        manifest["frames"] = manifest["frames"] + [dict(e, index=start + i) for i, e in enumerate(entries)]
        acq.write_manifest(tmp, manifest)
    return path
