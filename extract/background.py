"""Backgrounds to composite an object in front of: image files or built-in checkerboards."""

from __future__ import annotations

import numpy as np

from envmatte.acquisition import backdrops
from envmatte.errors import MatteError


def read_image(path) -> np.ndarray:
    """A background image as linear float intensities in [0, 1] (8-bit files are sRGB-decoded)."""
    from PIL import Image

    try:
        img = Image.open(path)
        img.load()
    except (OSError, ValueError) as err:
        msg = f"cannot read background image {path}: {err}"
        raise MatteError(msg) from err
    a = np.asarray(img.convert("RGB") if img.mode not in ("L", "I;16", "I", "F") else img, dtype=np.float64)
    if img.mode in ("L", "RGB", "RGBA", "P"):
        import colour

        a = colour.cctf_decoding(a / 255.0, function="sRGB")
    elif img.mode.startswith("I;16") or img.mode == "I":
        a = a / 65535.0
    return a


def background(spec: str, n: int) -> np.ndarray:
    """``checker:SIZE`` (a checkerboard of SIZE-pixel squares on the matte's monitor) or an image file."""
    if spec.startswith("checker:"):
        try:
            size = int(spec.split(":", 1)[1])
        except ValueError:
            msg = f"background {spec!r}: expected checker:SIZE with an integer SIZE"
            raise ValueError(msg) from None
        return backdrops.checkerboard(n, size)
    return read_image(spec)
