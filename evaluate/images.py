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


def scalar_map(values: np.ndarray, vmax: float, cmap: str = "viridis") -> np.ndarray:
    """A float map in [0, vmax] as colours; NaN (not scored) in grey."""
    from matplotlib import colormaps

    v = np.nan_to_num(values, nan=0.0)
    rgb = (colormaps[cmap](np.clip(v / max(vmax, 1e-12), 0, 1))[..., :3] * 255).astype(np.uint8)
    rgb[np.isnan(values)] = 96
    return rgb


def mask_overlay(extracted: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """White where both masks agree on the object, red: extracted only, blue: truth only."""
    rgb = np.zeros((*truth.shape, 3), np.uint8)
    rgb[extracted & truth] = 255
    rgb[extracted & ~truth] = (220, 40, 40)
    rgb[~extracted & truth] = (40, 90, 220)
    return rgb


def run_images(matte, acq, checker: int = 0) -> dict[str, bytes]:
    """PNGs of one run: ``truth``, ``composite``, ``error`` for one ground-truth checkerboard,
    and the maps ``mask`` (extracted vs true), ``rho``, ``F``, ``source`` (source-location error)."""
    from .metrics import source_errors

    entry = acq.manifest["truth"]["checkerboards"][checker]
    B = backdrops.checkerboard(int(acq.manifest["n"]), entry["size"], entry.get("offset", 0))
    gt = acq.truth["checker"][:][..., checker]
    # outside the object the camera sees the monitor: show the ground truth there, so the
    # picture differs from the truth only where the matte is scored
    comp = matte.composite(B, outside=gt)
    mask = acq.truth["mask"][:]
    err = np.abs(comp - gt).mean(axis=-1)
    rho, F = matte.rho.mean(axis=-1), matte.F.mean(axis=-1)
    src = source_errors(matte, acq, per_pixel=True).get("source_error_map", np.full(mask.shape, np.nan))
    return {"truth": _png(to_srgb8(_rgb(gt))), "composite": _png(to_srgb8(_rgb(comp))),
            "error": _png(heatmap(err, mask)), "mask": _png(mask_overlay(matte.mask, mask)),
            "rho": _png(scalar_map(rho, 1.0)), "F": _png(scalar_map(F, max(float(F.max()), 1e-6))),
            "source": _png(scalar_map(src, 8.0, "inferno"))}
