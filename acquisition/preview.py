"""Preview PNG of an acquisition: the ground-truth checkerboard render beside a frequency frame."""

from __future__ import annotations

import numpy as np
from PIL import Image


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear intensities in [0, 1] to 8-bit sRGB-encoded values (IEC 61966-2-1, via colour-science)."""
    import colour

    x = np.clip(np.nan_to_num(linear), 0.0, 1.0)
    return np.round(colour.cctf_encoding(x, function="sRGB") * 255).astype(np.uint8)


def _rgb(img: np.ndarray) -> np.ndarray:
    """``(h, w, c)`` to ``(h, w, 3)``: mono repeated, three channels as RGB, else the mean."""
    if img.shape[-1] == 3:
        return img
    return np.repeat(img.mean(axis=-1, keepdims=True), 3, axis=-1)


def write(path, checker: np.ndarray, frames, entries: list[dict]) -> None:
    """Write ``[checkerboard ground truth | first row-frequency frame]``.

    Parameters
    ----------
    checker : ndarray, shape (h, w, c)
    frames : array-like, shape (h, w, c, F)
    """
    panels = [_rgb(np.asarray(checker))]
    # the row frame whose frame id is nearest N/4: a visibly varying pattern
    idx = [i for i, e in enumerate(entries) if e["family"] == "frequency" and e["axis"] == "row"]
    if idx:
        best = min(idx, key=lambda i: abs(entries[i]["t"] - entries[i]["N"] / 4))
        panels.append(_rgb(np.asarray(frames[:, :, :, best])))
    h = panels[0].shape[0]
    gap = np.ones((h, 4, 3))
    row = np.concatenate([p if i == 0 else np.concatenate([gap, p], axis=1) for i, p in enumerate(panels)], axis=1)
    Image.fromarray(to_srgb8(row)).save(path)
