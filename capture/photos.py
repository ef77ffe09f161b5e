"""An acquisition from photographs or a video of the slides (``envmatte import``).

Photographs (PNG, TIFF, JPEG; 8 or 16 bits; grey or colour) are read with
imageio, RAW files (DNG, CR2, CR3, NEF, ARW, RAF, ORF, RW2) with rawpy
(LibRaw) linearly, one per slide of a pass in file-name order; a video filmed in video
mode (:mod:`.slides`) is decoded with PyAV through imageio, its white markers
found and the middle camera frame of each slide kept. Then: linearised
(:mod:`.response`), a dark frame subtracted when given, checked against the
capture manifest (count, then order: :mod:`.order`), clipped and dark pixels
counted, and written as an acquisition (frames, reference frames, the
checkerboard photos as ``checks.zarr``) that appears only when complete.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from envmatte.errors import CaptureError

#: RAW files ``import`` decodes with rawpy (LibRaw).
RAW_SUFFIXES = (".dng", ".cr2", ".cr3", ".nef", ".arw", ".raf", ".orf", ".rw2")
#: How a RAW file's colour filter mosaic becomes pixels: each 2 x 2 cell one pixel of its red, its greens' mean
#: and its blue (exact, half the resolution), or LibRaw's AHD interpolation at full resolution (interpolated:
#: fine patterns, as the backdrops have, come out wrong by tens of per cent: ``tests/test_rig.py``).
RAW_MODES = ("half", "demosaic")
#: Image files ``import`` reads from a folder.
SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", *RAW_SUFFIXES)
#: A code this close to the top is clipped; a white-minus-black span below DARK (of full scale) is dark.
CLIP = 0.998
DARK = 0.02
#: Mean video-frame brightness above this fraction of the way from the darkest to the brightest is a marker.
MARKER_LEVEL = 0.8


def _natural(path: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_photos(src: str | os.PathLike) -> list[Path]:
    """The image files of a folder in natural name order (``IMG_2.jpg`` before ``IMG_10.jpg``)."""
    src = Path(src)
    if not src.is_dir():
        raise CaptureError(f"{src}: not a folder of photographs")
    files = sorted((p for p in src.iterdir() if p.suffix.lower() in SUFFIXES), key=_natural)
    if not files:
        raise CaptureError(f"{src}: no photographs ({', '.join(SUFFIXES)})")
    return files


def _raw(path: Path, mode: str = "half") -> np.ndarray:
    """A RAW file's ``(h, w, 3)`` 16-bit linear image in the camera's own primaries (``mode``: :data:`RAW_MODES`).

    Linear, as a radiometric capture needs: no tone curve (gamma 1), no auto-brightening, the black level and
    white level from the file (black at 0, the sensor's saturation at full scale), the camera's as-shot white
    balance, no colour matrix (a matrix mixes the channels and clips the negative values it makes; each channel
    is its own linear measurement to the matte), no rotation, and the white level never lowered to the data's
    maximum (LibRaw's ``adjust_maximum_thr``, on by default, rescales any photo brighter than 3/4 of full scale:
    a white slide and a grey one would then come out equally bright).
    """
    import rawpy

    try:
        with rawpy.imread(str(path)) as r:
            return r.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=True,
                                 output_color=rawpy.ColorSpace.raw, user_flip=0, adjust_maximum_thr=0.0,
                                 half_size=mode == "half")
    except Exception as err:  # noqa: BLE001  (LibRaw's failures are a bad file to the user)
        raise CaptureError(f"{path}: cannot decode the RAW file ({type(err).__name__}: {err})") from None


def raw_info(path: Path, mode: str = "half") -> dict | None:
    """What a RAW photo's file says of its decoding, and how it was decoded (for the manifest); None for others."""
    if Path(path).suffix.lower() not in RAW_SUFFIXES:
        return None
    import rawpy

    with rawpy.imread(str(path)) as r:
        return {"decoder": f"LibRaw {'.'.join(map(str, rawpy.libraw_version))} (rawpy {rawpy.__version__})",
                "black_level": [int(v) for v in r.black_level_per_channel], "white_level": int(r.white_level),
                "white_balance": [round(float(v), 6) for v in r.camera_whitebalance],
                "colour": "camera primaries, no matrix", "curve": "linear",
                "mosaic": "2 x 2 cells, half resolution" if mode == "half" else "AHD interpolation"}


def read_image(path: Path, raw: str = "half") -> tuple[np.ndarray, int]:
    """``(codes (h, w, c), bits)`` of one image file (a RAW file: 16-bit linear, :func:`_raw` in mode ``raw``)."""
    if raw not in RAW_MODES:
        raise CaptureError(f"--raw must be one of {', '.join(RAW_MODES)}, got {raw!r}")
    if path.suffix.lower() in RAW_SUFFIXES:
        return _raw(path, raw), 16
    try:
        a = iio.imread(path)
    except Exception as err:  # noqa: BLE001  (any decoder's failure is a bad file to the user)
        raise CaptureError(f"{path}: cannot read the image ({type(err).__name__}: {err})") from None
    if a.dtype == np.uint8:
        bits = 8
    elif a.dtype == np.uint16:
        bits = 16
    else:
        raise CaptureError(f"{path}: {a.dtype} pixels; expected 8- or 16-bit integer images")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise CaptureError(f"{path}: image of shape {a.shape}; expected grey or colour")
    return a[..., :3] if a.shape[2] == 4 else a, bits


def read_photos(files: list[Path], raw: str = "half") -> tuple[np.ndarray, int]:
    """All photos as one ``(h, w, c, S)`` stack of codes, and their bit depth (all must agree)."""
    first, bits = read_image(files[0], raw)
    out = np.empty((*first.shape, len(files)), first.dtype)
    out[..., 0] = first
    for j, f in enumerate(files[1:], 1):
        a, b = read_image(f, raw)
        if a.shape != first.shape or b != bits:
            raise CaptureError(f"{f}: {a.shape[1]}x{a.shape[0]}x{a.shape[2]} at {b} bits, but {files[0].name} is "
                               f"{first.shape[1]}x{first.shape[0]}x{first.shape[2]} at {bits} bits")
        out[..., j] = a
    return out, bits


def video_frames(path: str | os.PathLike, slides: int, stride: int = 3) -> tuple[np.ndarray, int, dict]:
    """The middle camera frame of each of ``slides`` slides between the video's first and last white markers.

    The markers are the first and last runs of frames brighter than :data:`MARKER_LEVEL` of the way from the
    darkest frame to the brightest; their outer edges fix where every slide lies (so a camera
    rate slightly off ``stride`` slides per second does not drift). Returns ``(codes (h, w, c, slides), bits,
    info)``.
    """
    path = Path(path)
    try:
        means = [float(f.mean()) for f in iio.imiter(path, plugin="pyav")]
    except Exception as err:  # noqa: BLE001
        raise CaptureError(f"{path}: cannot decode the video ({type(err).__name__}: {err})") from None
    m = np.array(means)
    if len(m) < 3:
        raise CaptureError(f"{path}: {len(m)} video frames; not a capture video")
    lo, hi = np.percentile(m, 2), m.max()
    bright = m > lo + MARKER_LEVEL * (hi - lo)
    runs = np.flatnonzero(np.diff(np.r_[0, bright.astype(int), 0]))
    runs = runs.reshape(-1, 2)
    if len(runs) < 2:
        raise CaptureError(f"{path}: found {len(runs)} white marker(s); a capture video starts and ends with one "
                           "(play the slideshow in video mode, film from before the start to after the end)")

    # each marker's centre from its outer edge (a bright slide beside it would shift a centroid)
    t0, t1 = runs[0][0] + (stride - 1) / 2, runs[-1][1] - 1 - (stride - 1) / 2
    step = (t1 - t0) / (slides + 1)
    if abs(step - stride) > 0.25 * stride:
        raise CaptureError(f"{path}: the markers are {t1 - t0:.1f} frames apart, {step:.2f} frames per slide for "
                           f"{slides} slides; expected about {stride} (--stride): wrong pass, or slides lost")
    keep = np.round(t0 + step * np.arange(1, slides + 1)).astype(int)
    wanted = {int(k): j for j, k in enumerate(keep)}
    out = None
    for i, f in enumerate(iio.imiter(path, plugin="pyav")):
        if i in wanted:
            a = f[..., None] if f.ndim == 2 else f
            if out is None:
                out = np.empty((*a.shape, slides), a.dtype)
            out[..., wanted[i]] = a
    if out.shape[2] == 3 and (out[:, :, 0] == out[:, :, 1]).all() and (out[:, :, 1] == out[:, :, 2]).all():
        out = out[:, :, :1]  # a grey video, decoded as RGB
    bits = 16 if out.dtype == np.uint16 else 8
    return out, bits, {"video_frames": len(m), "markers": [t0, t1], "frames_per_slide": step}
