"""Photograph slide image files as a real camera would: the simulator in place of a monitor and a camera.

Reads the slides that ``envmatte backdrops`` wrote (codes), shows them on the
scene's display (its transfer function, the codes taken as they are), composes
what reaches each pixel from the traced transport (``C = F + T B``, Eq. (1)),
records it with the scene's camera (:func:`simulate.devices.capture`: noise,
saturation) and encodes it with a camera transfer function (``L^(1/G)``) as
8- or 16-bit image files, or as a video at ``stride`` frames per slide with
white markers around the pass (losslessly, FFV1). A real capture's round
trip can then be checked against the simulator's own acquisition.
"""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from . import devices, seeds


def _emitted(codes: np.ndarray, display: dict | None) -> np.ndarray:
    """Radiance a display emits for image codes: the codes' values through its EOTF (no pre-compensation: the
    files already carry it), lifted by its black level."""
    top = np.iinfo(codes.dtype).max
    v = codes.astype(np.float64) / top
    if display is None:
        return v
    b = float(display["black_level"])
    return b + (1.0 - b) * devices.eotf(v, display["gamma"])


def _encode(x: np.ndarray, gamma, bits: int) -> np.ndarray:
    """Camera codes of linear intensities ``x`` (clipped to [0, 1]) under the transfer function ``L^(1/gamma)``."""
    x = np.clip(x, 0.0, 1.0)
    e = devices.eotf_inverse(x, gamma) if gamma not in (None, 1, 1.0) else x
    top = (1 << bits) - 1
    return np.round(e * top).astype(np.uint8 if bits == 8 else np.uint16)


def photograph(transports, slides_dir: str | os.PathLike, files: list[str], out: str | os.PathLike, *,
               display: dict | None = None, sensor: dict | None = None, camera_gamma=1.0, bits: int = 8,
               gain: float = 1.0, video: bool = False, stride: int = 3, lead: int = 4, seed: int = 0,
               names: str = "{:04d}.png"):
    """Photograph the slide files ``files`` (relative to ``slides_dir``) through ``transports`` (one per channel).

    Writes one image per slide into the folder ``out`` (grey for one channel, RGB for three), or, with
    ``video``, the file ``out``: ``lead`` black frames, a white marker, each slide for ``stride`` frames, a
    marker, black. ``gain`` scales the light before the camera (an exposure below full scale: the monitor's
    white seen directly is otherwise exactly at the clipping point). Returns the written paths.
    """
    t0 = transports[0]
    h, w = t0.height, t0.width
    rng = np.random.default_rng(seeds.derive(seed, "photograph", str(out)))

    def shoot(codes):
        if codes.ndim == 3:  # a colour slide: each channel here sees the mean of the primaries
            codes = codes.mean(axis=2).astype(codes.dtype)
        B = _emitted(codes, display).ravel()
        C = np.stack([t.F + t.T @ B for t in transports], axis=-1).reshape(h, w, len(transports))
        C = devices.capture(gain * C, sensor, rng)
        img = _encode(C, camera_gamma, bits)
        return img[..., 0] if img.shape[2] == 1 else img

    slides_dir = Path(slides_dir)
    if not video:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for j, f in enumerate(files):
            p = out / names.format(j)
            iio.imwrite(p, shoot(iio.imread(slides_dir / f)))
            paths.append(p)
        return paths
    if bits != 8:
        msg = f"a capture video is 8-bit here (FFV1 gray or bgr0), got bits={bits}"
        raise ValueError(msg)
    white = shoot(np.full(iio.imread(slides_dir / files[0]).shape[:2], 255, np.uint8))
    dark = np.zeros_like(white)
    seq = [dark] * lead + [white] * stride
    for f in files:
        seq += [shoot(iio.imread(slides_dir / f))] * stride
    seq += [white] * stride + [dark] * lead
    stack = np.stack(seq)
    fmt = "gray" if stack.ndim == 3 else "rgb24"
    iio.imwrite(out, stack, plugin="pyav", codec="ffv1", fps=6, in_pixel_format=fmt,
                out_pixel_format="gray" if fmt == "gray" else "bgr0")
    return [Path(out)]
