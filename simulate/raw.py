"""RAW photographs as a camera writes them: a Bayer mosaic in a DNG file, for ``import``'s RAW path.

A DNG (Adobe's Digital Negative, 1.4) holds the sensor's values before any
processing: one colour per site through an RGGB colour filter array, offset by
the sensor's black level, saturating at its white level, with the camera's
response to a neutral white (``AsShotNeutral``) from which a decoder takes the
white balance. Written with tifffile's DNG tags; read back by LibRaw, as a
camera's own files are.
"""

from __future__ import annotations

import os

import numpy as np
import tifffile

#: A 14-bit sensor's black level and saturation (codes), and its response to a neutral white per channel
#: (red and blue below green, as daylight on a typical sensor): a decoder must undo all three.
BLACK = 512
WHITE = 16383
NEUTRAL = (0.55, 1.0, 0.7)
#: RGGB: the colour (0 red, 1 green, 2 blue) of the sites (0, 0), (0, 1), (1, 0), (1, 1).
CFA = (0, 1, 1, 2)


def mosaic(x: np.ndarray) -> np.ndarray:
    """The RGGB sites' values of an ``(h, w, 3)`` image (or ``(h, w, 1)``: the same at every colour)."""
    x = np.asarray(x)
    if x.shape[2] == 1:
        x = np.repeat(x, 3, axis=2)
    colour = np.asarray(CFA).reshape(2, 2)
    h, w = x.shape[:2]
    yy, xx = np.indices((h, w))
    return np.take_along_axis(x, colour[yy % 2, xx % 2][..., None], axis=2)[..., 0]


def write_dng(path: str | os.PathLike, x: np.ndarray, *, black: int = BLACK, white: int = WHITE,
              neutral=NEUTRAL) -> None:
    """Write linear intensities ``x`` ``(h, w, c)`` (1: the sensor's saturation) as a Bayer DNG.

    Each site records ``black + (white - black) * neutral[colour] * x`` rounded (clipped at ``white``), so the
    file's black level, white level and ``AsShotNeutral`` are what a decoder must undo to get ``x`` back.
    """
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    gain = np.asarray(neutral, np.float64)[list(CFA)].reshape(2, 2)
    h, w = x.shape[:2]
    yy, xx = np.indices((h, w))
    raw = black + (white - black) * mosaic(x) * gain[yy % 2, xx % 2]
    raw = np.clip(np.round(raw), 0, white).astype(np.uint16)
    # SRATIONAL identity ColorMatrix1 (XYZ -> camera; no decoder matrix is applied on import); RATIONAL neutral
    identity = sum(((1, 1) if i == j else (0, 1) for i in range(3) for j in range(3)), ())
    as_shot = sum(((round(v * 10000), 10000) for v in neutral), ())
    tags = [(50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
            (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
            (50708, "s", 0, "envmatte simulated camera", True),  # UniqueCameraModel
            (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
            (33422, "B", 4, CFA, True),  # CFAPattern
            (50710, "B", 3, (0, 1, 2), True),  # CFAPlaneColor
            (50711, "H", 1, (1,), True),  # CFALayout: rectangular
            (50714, "H", 1, (int(black),), True),  # BlackLevel
            (50717, "H", 1, (int(white),), True),  # WhiteLevel
            (50721, "2i", 9, identity, True),  # ColorMatrix1
            (50728, "2I", 3, as_shot, True),  # AsShotNeutral
            (50778, "H", 1, (21,), True)]  # CalibrationIlluminant1: D65
    tifffile.imwrite(path, raw, photometric=32803, subfiletype=0, extratags=tags)
