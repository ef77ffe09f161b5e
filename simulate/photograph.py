"""Photograph slide image files as a real camera would: the simulator in place of a monitor and a camera.

Reads the slides that ``envmatte backdrops`` wrote (codes), shows them on the
scene's display (its transfer function, the codes taken as they are), composes
what reaches each pixel from the traced transport (``C = F + T B``, Eq. (1)),
records it with the scene's camera (:func:`acquisition.devices.capture`: noise,
saturation) and encodes it with a camera transfer function (``L^(1/G)``) as
8- or 16-bit image files (PNG, or JPEG at a given quality; or RAW, linear, as
a Bayer DNG: :mod:`simulate.raw`), or as a video at
``stride`` frames per slide with white markers around the pass (losslessly,
FFV1). A ``rig`` (:mod:`simulate.rig`) adds what a real lens, tripod and
monitor do that ``import`` does not model: blur, vignetting, shake, a bump,
flicker, a non-uniform monitor, video frames that straddle two slides. A real
capture's round trip can then be checked against the simulator's own
acquisition.
"""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from envmatte.acquisition import devices, seeds

from . import raw
from . import rig as rig_mod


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
               names: str = "{:04d}.png", rig: dict | None = None, quality: int = 92):
    """Photograph the slide files ``files`` (relative to ``slides_dir``) through ``transports`` (one per channel).

    Writes one image per slide into the folder ``out`` (grey for one channel, RGB for three; JPEG at
    ``quality`` when ``names`` ends in ``.jpg``; a Bayer DNG of the linear values when it ends in ``.dng``,
    ``camera_gamma`` and ``bits`` then unused), or, with ``video``, the file ``out``: ``lead`` black frames, a
    white marker, each slide for ``stride`` frames, a marker, black. ``gain`` scales the light before the
    camera (an exposure below full scale: the monitor's white seen directly is otherwise exactly at the
    clipping point). ``seed``: the noise, shake and flicker (with the folder's name). ``rig``: the realistic
    rig's effects (:mod:`simulate.rig`), off by default. Returns the
    written paths.
    """
    t0 = transports[0]
    h, w = t0.height, t0.width
    # the stream depends on the folder's own name (a pass's photos differ from the other pass's), never on where
    # it lies: the same call writes the same photographs in any temporary directory
    rng = np.random.default_rng(seeds.derive(seed, "photograph", Path(out).name))
    rig = rig_mod.check_rig(rig)
    slides_dir = Path(slides_dir)
    images = [iio.imread(slides_dir / f) for f in files]
    if video:
        # the markers are slides too: they move, blur and flicker with the rest
        white = np.full(images[0].shape[:2], 255, np.uint8)
        images = [white, *images, white]
    shots = len(images)
    offs, gs = rig_mod.offsets(rig, shots, rng), rig_mod.gains(rig, shots, rng)
    vig = rig_mod.vignette(rig, h, w)
    field = None
    n_mon = None

    def light(j, codes):
        """The light reaching the sensor for slide ``j``, ``(h, w, c)``."""
        nonlocal field, n_mon
        if codes.ndim == 3:  # a colour slide: each channel here sees the mean of the primaries
            codes = codes.mean(axis=2).astype(codes.dtype)
        B = _emitted(codes, display).ravel()
        if n_mon != codes.shape[0]:
            n_mon, field = codes.shape[0], rig_mod.monitor_field(rig, codes.shape[0])
        if field is not None:
            B = B * field
        C = np.stack([t.F + t.T @ B for t in transports], axis=-1).reshape(h, w, len(transports))
        return gs[j] * rig_mod.lens(C, rig, offs[j], vig)

    def record(C):
        img = _encode(devices.capture(gain * C, sensor, rng), camera_gamma, bits)
        return img[..., 0] if img.shape[2] == 1 else img

    if not video:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        jpeg = names.lower().endswith((".jpg", ".jpeg"))
        for j, codes in enumerate(images):
            p = out / names.format(j)
            if names.lower().endswith(".dng"):
                raw.write_dng(p, devices.capture(gain * light(j, codes), sensor, rng))
                paths.append(p)
                continue
            iio.imwrite(p, record(light(j, codes)), **({"quality": int(quality)} if jpeg else {}))
            paths.append(p)
        return paths
    if bits != 8:
        msg = f"a capture video is 8-bit here (FFV1 gray or bgr0), got bits={bits}"
        raise ValueError(msg)
    lights = [light(j, codes) for j, codes in enumerate(images)]
    dark = np.zeros_like(record(lights[0]))
    seq = [dark] * lead + [record(lights[0])] * stride
    body = rig_mod.video_mix(len(lights) - 2, stride, rig["straddle"])
    seq += [record((1 - t) * lights[1 + a] + t * lights[1 + b]) for a, b, t in body]
    seq += [record(lights[-1])] * stride + [dark] * lead
    stack = np.stack(seq)
    fmt = "gray" if stack.ndim == 3 else "rgb24"
    iio.imwrite(out, stack, plugin="pyav", codec="ffv1", fps=6, in_pixel_format=fmt,
                out_pixel_format="gray" if fmt == "gray" else "bgr0")
    return [Path(out)]
