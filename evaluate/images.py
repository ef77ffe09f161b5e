"""Pictures of a run: ground truth, composite and error heatmap (pure functions to PNG bytes)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from envmatte.acquisition import backdrops
from envmatte.acquisition.preview import to_srgb8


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


#: Zoom-box colours (the paper's Fig. 3 uses a red and a blue box).
BOX_COLOURS = ((230, 40, 40), (40, 110, 240))


def zoom_boxes(mask: np.ndarray, frac: float = 0.25) -> list[tuple[int, int, int, int]]:
    """Two square boxes ``(y0, y1, x0, x1)`` on the object: around its centre and its upper edge.

    Chosen from the true mask only, so every run of a scene is zoomed at the same places.
    """
    h, w = mask.shape
    side = max(4, int(frac * min(h, w)))
    ys, xs = np.nonzero(mask) if mask.any() else (np.array([h // 2]), np.array([w // 2]))
    centres = [(int(ys.mean()), int(xs.mean())), (int(np.percentile(ys, 10)), int(xs.mean()))]
    boxes = []
    for cy, cx in centres:
        y0 = int(np.clip(cy - side // 2, 0, h - side))
        x0 = int(np.clip(cx - side // 2, 0, w - side))
        boxes.append((y0, y0 + side, x0, x0 + side))
    return boxes


def draw_boxes(rgb: np.ndarray, boxes) -> np.ndarray:
    """Outline each box in its colour (one pixel wide)."""
    out = rgb.copy()
    for (y0, y1, x0, x1), colour in zip(boxes, BOX_COLOURS, strict=False):
        out[y0, x0:x1] = out[y1 - 1, x0:x1] = colour
        out[y0:y1, x0] = out[y0:y1, x1 - 1] = colour
    return out


def zoom(rgb: np.ndarray, box, size: int = 96) -> np.ndarray:
    """A box's crop enlarged to ``size`` pixels (nearest neighbour: pixels stay visible)."""
    y0, y1, x0, x1 = box
    crop = rgb[y0:y1, x0:x1]
    reps = max(1, size // crop.shape[0])
    return np.repeat(np.repeat(crop, reps, axis=0), reps, axis=1)


def run_images(matte, acq, checker: int = 0, maps: dict | None = None) -> dict[str, bytes]:
    """PNGs of one run: ``truth``, ``composite`` (zoom boxes drawn), ``error`` for one ground-truth
    checkerboard, ``zoom0``/``zoom1`` (the boxes enlarged: truth left, composite right), and the
    maps ``mask`` (extracted vs true), ``rho``, ``F``, ``source`` (source-location error), ``transport``
    (the marginals' W1 to the truth, :mod:`evaluate.transport_metrics`) and ``ghosts`` (the share of each
    pixel's weight where the truth is dark, 0 to 0.5, :mod:`evaluate.ghosts`). ``maps``: those the run's
    metrics already computed (:func:`evaluate.metrics.evaluate`'s), used instead of computing them again."""
    from .ghosts import ghost_map
    from .metrics import source_errors, truth_lit_cells
    from .transport_metrics import transport_errors

    entry = acq.manifest["truth"]["checkerboards"][checker]
    B = backdrops.checkerboard(int(acq.manifest["n"]), entry["size"], entry.get("offset", 0))
    gt = acq.truth["checker"][:][..., checker]
    # outside the object the camera sees the monitor: show the ground truth there, so the
    # picture differs from the truth only where the matte is scored
    comp = matte.composite(B, outside=gt)
    mask = acq.truth["mask"][:]
    err = np.abs(comp - gt).mean(axis=-1)
    rho, F = matte.rho.mean(axis=-1), matte.F.mean(axis=-1)
    maps = maps or {}

    def given(name, compute):  # a map the metrics already made, else made here
        return maps[name] if name in maps else compute()

    src = given("source_error_map", lambda: source_errors(matte, acq, per_pixel=True).get(
        "source_error_map", np.full(mask.shape, np.nan)))
    w1 = given("transport_w1_map", lambda: transport_errors(matte, acq)["transport_w1_map"])
    ghosts = given("ghost_map", lambda: ghost_map(matte, acq.transport(0), lit=truth_lit_cells(acq, matte.pixels)))
    boxes = zoom_boxes(mask)
    truth8, comp8 = to_srgb8(_rgb(gt)), to_srgb8(_rgb(comp))
    return {"truth": _png(draw_boxes(truth8, boxes)), "composite": _png(draw_boxes(comp8, boxes)),
            **zoom_pairs(truth8, comp8, boxes, "zoom"),
            "error": _png(heatmap(err, mask)), "mask": _png(mask_overlay(matte.mask, mask)),
            "rho": _png(scalar_map(rho, 1.0)), "F": _png(scalar_map(F, max(float(F.max()), 1e-6))),
            "source": _png(scalar_map(src, 8.0, "inferno")), "transport": _png(scalar_map(w1, 8.0, "inferno")),
            "ghosts": _png(scalar_map(ghosts, 0.5, "inferno")),
            **colour_images(matte, acq, boxes)}


def zoom_pairs(truth8: np.ndarray, comp8: np.ndarray, boxes, prefix: str) -> dict[str, bytes]:
    """``PREFIXi``: box ``i`` enlarged, truth left and composite right (the paper's Fig. 3 zooms)."""
    out = {}
    for i, b in enumerate(boxes):
        a, c = zoom(truth8, b), zoom(comp8, b)
        out[f"{prefix}{i}"] = _png(np.concatenate([a, np.full((a.shape[0], 4, 3), 255, np.uint8), c], axis=1))
    return out


def channels_to_srgb(img: np.ndarray, mix: np.ndarray, display: str) -> np.ndarray:
    """Per-channel images ``(h, w, c)`` to 8-bit sRGB: display RGB recovered through the channel mix."""
    from envmatte.simulate.spectra import to_srgb

    mix = np.asarray(mix, dtype=float)
    if mix.shape[0] == 3 and abs(np.linalg.det(mix)) > 1e-6:
        rgb = img @ np.linalg.inv(mix).T
    else:  # fewer channels than primaries: a grey picture of what the camera saw
        rgb = np.repeat(img.mean(axis=-1, keepdims=True), 3, axis=-1)
    return to_srgb(rgb, display)


def colour_images(matte, acq, boxes=()) -> dict[str, bytes]:
    """``colour_truth``/``colour_composite`` (test image, zoom ``boxes`` drawn, ``image_zoom0/1``) and
    ``checker_truth``/``checker_composite`` (colour checkerboard) in sRGB, where the ground truth has them."""
    from .metrics import colour_backdrops

    pairs = colour_backdrops(acq)
    if not pairs:
        return {}
    info = acq.manifest["truth"]["colour"]
    gt = acq.truth["colour"][:]
    out = {}
    for j, (name, B) in enumerate(pairs):
        prefix = "colour" if name == "test-image" else "checker"
        comp = matte.composite(B, outside=gt[..., j])
        truth8 = channels_to_srgb(gt[..., j], info["mix"], info["display"])
        comp8 = channels_to_srgb(comp, info["mix"], info["display"])
        if name == "test-image":
            out.update(zoom_pairs(truth8, comp8, boxes, "image_zoom"))
            truth8, comp8 = draw_boxes(truth8, boxes), draw_boxes(comp8, boxes)
        out[f"{prefix}_truth"] = _png(truth8)
        out[f"{prefix}_composite"] = _png(comp8)
    return out


def composite_difference(a, b, acq, vmax: float = 0.1) -> bytes | None:
    """Where two mattes' test-image composites differ: mean |a - b| over channels as a heatmap.

    For Fig. 6: ``a`` per-channel (dispersive), ``b`` dispersion-free; the
    rainbow is where they differ. None without a colour ground truth.
    """
    from .metrics import colour_backdrops

    pairs = dict(colour_backdrops(acq))
    if "test-image" not in pairs:
        return None
    B = pairs["test-image"]
    mask = acq.truth["mask"][:]
    return _png(heatmap(np.abs(a.composite(B) - b.composite(B)).mean(axis=-1), mask, vmax=vmax))
