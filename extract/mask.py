"""Object mask, ``F`` and ``rho`` (Section 3 of the paper).

The mask compares the 20 coarse-to-fine stripe backdrops with and without the
object: a pixel is foreground if any pair differs by more than a threshold;
then a 5x5 opening and a 5x5 closing clean it. When the import found the
camera moving (its manifest says it moved photos back: ``capture.order_check``),
a stripe level whose two passes disagree on the background (beyond the mask
of the three coarsest levels) is left out (our choice; the paper's camera held
still): a level finer than the lens and the pixels resolve photographs as an
aliased grey, which a move of a fraction of a pixel between the passes
changes everywhere, object or not. (For a still camera every level counts: a
thin, clear object may show only at the fine levels.) ``F`` is the black frame
(``C = F``) and ``rho`` follows from a solid frame of value ``b``:
``C = F + rho b``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: Intensity difference (in [0, 1]) that marks a pixel as changed by the object.
MASK_THRESHOLD = 0.1
#: The coarsest stripe levels (per axis) whose mask tells the background; a level whose passes differ on more
#: than DISAGREE of the background is left out.
COARSE = 3
DISAGREE = 0.02
#: Section 3: 5x5 box structuring element.
MORPH_SIZE = 5


def stripe_pairs(entries: list[dict], reference: list[dict]) -> list[tuple[int, int]]:
    """Indices ``(frame, reference frame)`` showing the same stripe backdrop."""
    def ident(e):
        return e["axis"], e["level"], bool(e.get("inverse"))

    key = {ident(e): i for i, e in enumerate(reference) if e["family"] == "stripes"}
    return [(i, key[ident(e)]) for i, e in enumerate(entries) if e["family"] == "stripes" and ident(e) in key]


def camera_moved(manifest: dict) -> bool:
    """Whether ``envmatte import`` moved a pass's photos back for the camera's shake, or one pass onto the other."""
    checks = manifest.get("capture", {}).get("order_check", {})
    for c in checks.values():
        reg = c.get("registration", {}) if isinstance(c, dict) else {}
        if reg.get("applied") or reg.get("to_object_pass", {}).get("applied"):
            return True
    return False


def agreeing(diff: np.ndarray, levels: list[int], threshold: float = MASK_THRESHOLD) -> np.ndarray:
    """Which stripe pairs to compare: ``diff`` ``(h, w, pairs)`` each pair's largest ``|C_object - C_reference|``
    and ``levels`` their stripe levels; a pair is kept when its passes agree (within ``threshold``) on all but
    :data:`DISAGREE` of the background, the pixels beyond the coarse levels' mask (dilated by its
    structuring element)."""
    coarse = np.array([lv <= COARSE for lv in levels])
    if not coarse.any():
        return np.ones(len(levels), bool)
    background = ~ndimage.binary_dilation(object_mask(diff[..., coarse].max(axis=2), threshold),
                                          np.ones((MORPH_SIZE, MORPH_SIZE), bool))
    if not background.any():
        return np.ones(len(levels), bool)
    return coarse | ((diff[background] > threshold).mean(axis=0) <= DISAGREE)


def object_mask(diff: np.ndarray, threshold: float = MASK_THRESHOLD, size: int = MORPH_SIZE) -> np.ndarray:
    """Foreground mask from stripe differences.

    Parameters
    ----------
    diff : ndarray, shape (h, w)
        Largest ``|C_object - C_reference|`` over the stripe pairs and channels.

    Returns
    -------
    ndarray of bool, shape (h, w)
    """
    raw = diff > threshold
    box = np.ones((size, size), dtype=bool)
    pad = size
    # pad by reflection so the opening/closing do not erode the image border
    padded = np.pad(raw, pad, mode="reflect")
    cleaned = ndimage.binary_closing(ndimage.binary_opening(padded, box), box)
    return cleaned[pad:-pad, pad:-pad]


def ambient_and_attenuation(black: np.ndarray, solid: np.ndarray, b: float = 1.0, eps: float = 1e-6):
    """``F = C_black`` and ``rho = (C_solid - F) / b`` (Section 3), ``rho`` clipped to ``[0, inf)``."""
    F = np.asarray(black, dtype=float)
    rho = np.maximum((np.asarray(solid, dtype=float) - F) / b, 0.0)
    return F, np.where(rho > eps, rho, 0.0)
