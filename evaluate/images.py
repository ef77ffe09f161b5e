"""Pictures of a run: ground truth, composite and error heatmap (pure functions to PNG bytes)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from simulate import backdrops
from simulate.preview import to_srgb8


def _png(rgb8: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format="PNG")
    return buf.getvalue()


def _rgb(img: np.ndarray) -> np.ndarray:
    return img if img.shape[-1] == 3 else np.repeat(img.mean(axis=-1, keepdims=True), 3, axis=-1)


def heatmap(err: np.ndarray, mask: np.ndarray, vmax: float = 0.25) -> np.ndarray:
    """Absolute error in [0, vmax] as magma colours, black outside the mask."""
    from matplotlib import colormaps

    rgba = colormaps["magma"](np.clip(err / vmax, 0, 1))
    rgb = (rgba[..., :3] * 255).astype(np.uint8)
    rgb[~mask] = 0
    return rgb


def run_images(matte, acq, checker: int = 0) -> dict[str, bytes]:
    """``truth``, ``composite`` and ``error`` PNGs for one ground-truth checkerboard."""
    entry = acq.manifest["truth"]["checkerboards"][checker]
    B = backdrops.checkerboard(int(acq.manifest["n"]), entry["size"], entry.get("offset", 0))
    gt = acq.truth["checker"][:][..., checker]
    # outside the object the camera sees the monitor: show the ground truth there, so the
    # picture differs from the truth only where the matte is scored
    comp = matte.composite(B, outside=gt)
    mask = acq.truth["mask"][:]
    err = np.abs(comp - gt).mean(axis=-1)
    return {"truth": _png(to_srgb8(_rgb(gt))), "composite": _png(to_srgb8(_rgb(comp))),
            "error": _png(heatmap(err, mask))}
