"""Metrics of an extracted matte against a simulated acquisition's ground truth.

Every metric comes back in one flat dict of named numbers, so reports never
parse positional tuples. The paper's metric is the MSE of the composite in
front of a checkerboard over the object mask, intensities in [0, 1]
(Section 5.1); it is reported beside the two floors that make it
interpretable: the Monte Carlo noise floor of the ground truth itself, and the
separable oracle (the true transport's own row and column marginals through
Eq. (4)), the error of the row-times-column model alone.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

import numpy as np
from scipy import ndimage

from envmatte.acquisition import backdrops
from envmatte.acquisition.store import (
    Acquisition,
    AcquisitionError,
    open_acquisition,
)
from envmatte.errors import EnvmatteError
from envmatte.extract.methods import get_method
from envmatte.extract.params import section_threshold
from envmatte.extract.separability import ambiguous
from envmatte.extract.weights import PAPER_THRESHOLD

from .catalogue import plugin_metrics
from .ghosts import ghost_weights, lit_keys, pixel_image
from .oracle import oracle_matte
from .separability import SECOND, capture_mse, flag_scores, separability_mse, truth_ghost_map
from .transport_metrics import transport_errors

#: Section 5.2: patterns shown at 2 frames per second, so minutes = images / 120.
FRAMES_PER_MINUTE = 120


def composite_errors(matte, acq: Acquisition, mask: np.ndarray, per_channel: bool = False,
                     lens: float | None = None) -> list:
    """MSE over ``mask`` of the matte's composite against each ground-truth checkerboard render.

    With ``per_channel``, one list of per-channel MSEs per checkerboard. ``lens``: the truth renders as a lens
    of that Gaussian blur (camera pixels) would photograph them (a blurred capture is a matte of the blurred
    transport: no method composites sharper than the camera that captured it).
    """
    truth = acq.truth
    gt = truth["checker"][:]
    if lens:
        gt = ndimage.gaussian_filter(gt, (lens, lens, 0, 0), mode="nearest")
    n = int(acq.manifest["n"])
    out = []
    for j, entry in enumerate(acq.manifest["truth"]["checkerboards"]):
        B = backdrops.checkerboard(n, entry["size"], entry.get("offset", 0))
        out.append(_masked_mse(matte.composite(B), gt[..., j], mask, per_channel))
    return out


def _masked_mse(a: np.ndarray, b: np.ndarray, mask: np.ndarray, per_channel: bool):
    if not mask.any():
        return [0.0] * a.shape[-1] if per_channel else 0.0
    d = ((a - b) ** 2)[mask]  # (pixels, channels)
    return d.mean(axis=0).tolist() if per_channel else float(d.mean())


def colour_backdrops(acq: Acquisition) -> list[tuple[str, np.ndarray]]:
    """The colour ground truth's backdrops as each channel sees them: ``(name, (n, n, channels))``."""
    from envmatte.simulate import testimages

    info = acq.manifest["truth"].get("colour")
    if not info:
        return []
    mix = np.asarray(info["mix"])
    n = int(acq.manifest["n"])
    return [(e["name"], testimages.colour_backdrop(e["name"], n, info["display"]) @ mix.T) for e in info["backdrops"]]


def colour_errors(matte, acq: Acquisition, mask: np.ndarray) -> dict:
    """MSE of the matte's composites in front of the truth's test image (``image_mse``) and, for colour
    scenes, per channel in front of every colour backdrop (``colour_mse``); empty without such truth."""
    pairs = colour_backdrops(acq)
    if not pairs:
        return {}
    gt = acq.truth["colour"][:]
    per = np.array([_masked_mse(matte.composite(B), gt[..., j], mask, True) for j, (_, B) in enumerate(pairs)])
    info = acq.manifest["truth"]["colour"]
    # the photograph-like test image, in every scene: its fine lines show a blocky or blurred transport
    j = [name for name, _ in pairs].index("test-image")
    out = {"image_mse": float(per[j].mean()), "image_noise_floor_mse": float(np.mean(info["noise_floor_mse"][j]))}
    if len(pairs) > 1:  # a colour scene's: the colour checkerboard too
        out.update({"colour_mse": float(per.mean()), "colour_mse_per_channel": per.mean(axis=0).tolist(),
                    "colour_mse_per_backdrop": per.mean(axis=1).tolist(),
                    "colour_noise_floor_mse": float(np.mean(info["noise_floor_mse"]))})
    return out


_ORACLE_FLOORS: dict = {}
#: Where :func:`per_truth` also keeps its values on disk (``directory``, ``salt``; see :func:`memo_on_disk`).
_ON_DISK: dict = {}


@contextlib.contextmanager
def memo_on_disk(directory: os.PathLike, salt: str = ""):
    """Within the block, :func:`per_truth` keeps its values in ``directory`` too.

    A sweep scores its runs in several processes; on disk, each truth's oracle is computed once for all of
    them (an entry is a cache stage: locked while made, so a second process waits for it). ``salt`` (the code
    version) keeps values of other code apart.
    """
    _ON_DISK.update(directory=Path(directory), salt=salt)
    try:
        yield
    finally:
        _ON_DISK.clear()


def _load(path: Path):
    value = np.load(path, allow_pickle=False)
    return value.item() if value.ndim == 0 else value


def _save(path: Path, value) -> None:
    with open(path, "wb") as f:  # a file object: np.save would append ".npy" to a name
        np.save(f, np.asarray(value), allow_pickle=False)


def per_truth(acq: Acquisition, tag: str, compute):
    """``compute()`` memoised per ground truth and ``tag``: what depends on the truth alone (the oracle's
    errors, the truth's ghost pixels) is computed once per truth, not once per run of a sweep."""
    from .cache import digest, stage

    prov = acq.manifest.get("provenance", {})
    key = json.dumps([acq.manifest["truth"], prov.get("scene_file"), prov.get("render"), acq.manifest["n"], tag],
                     sort_keys=True, default=str)
    if key not in _ORACLE_FLOORS:
        if _ON_DISK:
            entry = _ON_DISK["directory"] / f"{digest([key, _ON_DISK['salt']])}.npy"
            stage(entry, lambda p: _save(p, compute()), _load)
            _ORACLE_FLOORS[key] = _load(entry)
        else:
            _ORACLE_FLOORS[key] = compute()
    return _ORACLE_FLOORS[key]


def truth_lit_cells(acq: Acquisition, pixels: np.ndarray, channel: int = 0) -> np.ndarray:
    """:func:`evaluate.ghosts.lit_keys` of the truth's transport at ``pixels``, memoised per truth and pixel
    set (:func:`per_truth`): every matte of a sweep's scene has the same, and finding them was most of a
    ghost-weight evaluation."""
    px = np.ascontiguousarray(pixels, dtype=np.int64)
    return per_truth(acq, f"lit-cells {channel} {hashlib.sha256(px.tobytes()).hexdigest()[:20]}",
                     lambda: lit_keys(acq.transport(channel), px, int(acq.manifest["n"])))


def oracle_floor(acq: Acquisition, threshold: float, mask: np.ndarray) -> float:
    """Mean composite MSE of the separable oracle, memoised per ground truth and threshold (``None``: against
    the true transport's own composite instead of the truth renders, :func:`evaluate.separability.separability_mse`).

    The oracle depends on the ground truth only, which every ``k`` and ``sigma`` of a
    scene share (a sweep copies it), so it is computed once per truth, not once per run.
    """
    if threshold is None:  # against the true transport's own composite (evaluate.separability)
        return per_truth(acq, "separability", lambda: separability_mse(acq, mask))
    return per_truth(acq, float(threshold),
                     lambda: float(np.mean(composite_errors(oracle_matte(acq, threshold), acq, mask))))


def captures(manifest: dict) -> int:
    """How many times the pattern sequence is shown and captured.

    Channels of distinct display primaries are captured in turn (Section 5.2:
    each primary shown to a monochrome camera), so their images add up;
    channels that share a primary (sensor channels of one RGB capture) share
    its images. Channels without a primary (given by wavelengths, or a
    photographed acquisition) count as one capture.
    """
    spec = manifest.get("channel_spectra") or []
    primaries = {c["primary"] for c in spec if c.get("primary")}
    return max(1, len(primaries))


def _section_threshold(meta: dict) -> float:
    """Section 4.3.2's ``T`` of the method that made a matte (:func:`extract.params.section_threshold`): 0
    for a method that declares none (it thresholds nothing, so its comparison is the unthresholded oracle;
    ``duan``'s and ``peers``' ``threshold`` mean other things), the paper's 0.5 for a method this process
    cannot load."""
    try:
        T = section_threshold(get_method(meta["method"]), meta)
    except (KeyError, EnvmatteError):
        return PAPER_THRESHOLD
    return 0.0 if T is None else T


def psnr(mse: float) -> float:
    """Peak signal-to-noise ratio in dB for intensities in [0, 1]."""
    return float("inf") if mse <= 0 else float(10 * np.log10(1.0 / mse))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def source_errors(matte, acq: Acquisition, channel: int = 0, per_pixel: bool = False) -> dict:
    """Source-location error and support coverage over the pixels both masks share.

    ``source_error_px``: mean distance, in backdrop pixels, between the
    extracted and the true transport's weighted centroid. ``support_coverage``:
    mean fraction of a pixel's true transport weight that falls on texels the
    matte gives weight (``W(r, c) > 0``: its lines or its boxes), over every
    scored pixel, so a pixel where the matte found nothing counts as 0.
    ``source_found``: the fraction of scored pixels where the matte's ``W`` is
    not empty (the centroid distance is over those). With ``per_pixel``, also
    ``source_error_map``: the distance per image pixel (NaN where not scored).
    """
    n = matte.n
    T = acq.transport(channel).tocsr()
    h, w, _ = matte.shape
    truth_mask = acq.truth["mask"][:].ravel()
    rows = np.asarray(matte.pixels)
    scored = truth_mask[rows] & (np.asarray(T[rows].sum(axis=1)).ravel() > 0)
    found = scored & (matte.mass(channel) > 0)
    if not found.any():
        return {"source_error_px": float("nan"), "source_error_median_px": float("nan"),
                "support_coverage": 0.0 if scored.any() else float("nan"), "source_found": 0.0}
    # coverage over every scored pixel (one where the matte found nothing covers nothing);
    # the centroid distance over the pixels where it found something
    sel = np.flatnonzero(scored)
    Tp = T[rows[sel]].tocoo()
    tot = np.bincount(Tp.row, weights=Tp.data, minlength=len(sel))
    covered = matte.covers(channel, sel[Tp.row], Tp.col // n, Tp.col % n)
    cov = np.bincount(Tp.row, weights=Tp.data * covered, minlength=len(sel)) / tot
    true = np.stack([np.bincount(Tp.row, weights=Tp.data * (Tp.col // n), minlength=len(sel)),
                     np.bincount(Tp.row, weights=Tp.data * (Tp.col % n), minlength=len(sel))], axis=1) / tot[:, None]
    hit = found[sel]
    px = rows[sel][hit]
    dist = np.linalg.norm(matte.centroids(channel)[sel][hit] - true[hit], axis=1)
    out = {"source_error_px": float(dist.mean()), "source_error_median_px": float(np.median(dist)),
           "support_coverage": float(cov.mean()), "source_found": float(hit.mean())}
    if per_pixel:
        emap = np.full(h * w, np.nan)
        emap[px] = dist
        out["source_error_map"] = emap.reshape(h, w)
    return out


def evaluate(matte, acquisition, oracle: bool = True, lens: float | None = None, maps: dict | None = None) -> dict:
    """All metrics of a matte against the ground truth of its (simulated) acquisition; for an imported real
    capture (no ground truth), its composites against the photographed checkerboards
    (:func:`evaluate.photo_checks.photo_errors`).

    Returns
    -------
    dict
        ``mse`` (mean over the ground-truth checkerboards and channels),
        ``mse_per_checkerboard``, ``mse_per_channel``, ``psnr``; ``separability_mse`` (the separable oracle against the true
        transport's own composite), ``capture_mse`` (that composite against the truth renders: the score of
        a method that recovered the capture exactly); for colour
        acquisitions ``colour_mse`` (composites in front of the colour
        checkerboard and the test image), ``colour_mse_per_channel``,
        ``colour_mse_per_backdrop``, ``colour_noise_floor_mse``; ``noise_floor_mse``, ``oracle_mse`` (separable oracle, no
        threshold) and ``oracle_threshold_mse`` (with the matte's threshold),
        ``mask_iou``, ``rho_error``, ``F_error`` (mean absolute, over the true
        mask), ``source_error_px``, ``support_coverage``, ``transport_w1_px``,
        ``transport_far``, ``misplaced_weight`` (:mod:`evaluate.transport_metrics`), ``low_confidence``
        and ``ambiguous`` (fractions of pixels; :func:`extract.separability.ambiguous`), ``ghost_weight`` and
        ``ghost_pixels`` (the matte's weight where the truth is dark, :mod:`evaluate.ghosts`; its mean and the
        fraction of pixels over 0.1), ``non_separable``, ``ambiguous_precision`` and ``ambiguous_recall`` (the
        truth's ghost pixels and the flag against them, :func:`evaluate.separability.flag_scores`), ``m``,
        ``sigma``, ``k`` (per channel, as the paper
        counts), ``captures`` (times the pattern sequence is shown: once per
        display primary), ``images`` (m x captures), ``acquisition_minutes``
        (images / 120), ``extract_seconds``; with ``lens`` (a Gaussian blur, camera pixels: the capture's lens)
        also ``lens_mse`` and ``lens_mse_per_checkerboard``, against the truth through that lens
        (:func:`composite_errors`), and ``lens_px``.

    ``maps``, if given (a dict), is filled with the per-pixel values behind the means, as images:
    ``source_error_map``, ``transport_w1_map`` and ``ghost_map``, which the run's pictures then reuse
    (:func:`evaluate.images.run_images`; each was computed twice a run, about a third of its scoring).
    """
    from .photo_checks import has_checks, photo_errors

    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    if matte.shape != acq.shape or matte.n != int(acq.manifest["n"]):
        msg = f"matte {matte.shape} (n={matte.n}) does not belong to acquisition {acq.shape} (n={acq.manifest['n']})"
        raise ValueError(msg)
    if acq.truth is None:
        if has_checks(acq):  # a real capture: its photographed checkerboards are the reference
            return {**photo_errors(matte, acq),
                    "low_confidence": float(matte.low_confidence.mean()) if matte.pixels.size else 0.0,
                    "mask_pixels": int(matte.mask.sum()),
                    "extract_seconds": float(matte.meta.get("seconds", {}).get("total", float("nan")))}
        msg = (f"{acq.path} has no ground truth (truth.zarr) and no photographed checkerboards (checks.zarr): "
               "metrics need a simulated acquisition or one imported with `envmatte import`")
        raise AcquisitionError(msg)
    truth = acq.truth
    mask = truth["mask"][:]
    per = np.array(composite_errors(matte, acq, mask, per_channel=True))  # (checkerboards, channels)
    mse = float(per.mean())
    out = {"mse": mse, "mse_per_checkerboard": per.mean(axis=1).tolist(),
           "mse_per_channel": per.mean(axis=0).tolist(), "psnr": psnr(mse),
           "noise_floor_mse": float(np.mean(acq.manifest["truth"]["noise_floor_mse"]))}
    if lens:
        blurred = np.array(composite_errors(matte, acq, mask, per_channel=True, lens=lens))
        out.update(lens_mse=float(blurred.mean()), lens_mse_per_checkerboard=blurred.mean(axis=1).tolist(),
                   lens_px=float(lens))
    out["channels"] = list(acq.manifest["channels"])
    out.update(colour_errors(matte, acq, mask))
    if oracle:
        # the thresholded oracle at the T the method ran at, if it declares Section 4.3.2's (else the paper's)
        T = _section_threshold(matte.meta)
        out["oracle_mse"] = oracle_floor(acq, 0.0, mask)
        out["oracle_threshold_mse"] = oracle_floor(acq, T, mask)
        out["separability_mse"] = oracle_floor(acq, None, mask)  # the model against the capture itself
        out["capture_mse"] = per_truth(acq, "capture", lambda: capture_mse(acq, mask))
    out["mask_iou"] = mask_iou(matte.mask, mask)
    out["rho_error"] = float(np.abs(matte.rho - truth["rho"][:])[mask].mean()) if mask.any() else 0.0
    out["F_error"] = float(np.abs(matte.F - truth["F"][:])[mask].mean()) if mask.any() else 0.0
    src, moved = source_errors(matte, acq, per_pixel=maps is not None), transport_errors(matte, acq)
    out.update({k: v for part in (src, moved) for k, v in part.items() if not k.endswith("_map")})
    out["low_confidence"] = float(matte.low_confidence.mean()) if matte.pixels.size else 0.0
    # pixels whose rows and columns both split: their product holds ghost sources (extract.separability)
    out["ambiguous"] = float(ambiguous(matte).mean()) if matte.pixels.size else 0.0
    ghosts = ghost_weights(matte, acq.transport(0), lit=truth_lit_cells(acq, matte.pixels))
    if maps is not None:  # the per-pixel values behind the means, for the run's pictures (evaluate.images)
        maps.update({k: v for part in (src, moved) for k, v in part.items() if k.endswith("_map")},
                    ghost_map=pixel_image(matte, ghosts))
    scored = np.isfinite(ghosts)
    out["ghost_weight"] = float(ghosts[scored].mean()) if scored.any() else float("nan")
    out["ghost_pixels"] = float((ghosts[scored] > SECOND).mean()) if scored.any() else float("nan")
    if oracle:
        out.update(flag_scores(matte, per_truth(acq, "ghosts", lambda: truth_ghost_map(acq, mask))))
    plan = acq.manifest.get("plan", {})
    m = int(matte.meta.get("m", plan.get("m", 0)))
    n = int(acq.manifest["n"])
    shots = captures(acq.manifest)
    out.update({"m": m, "sigma": m / (2 * n), "k": matte.meta.get("k", plan.get("k")),
                "captures": shots, "images": m * shots, "acquisition_minutes": m * shots / FRAMES_PER_MINUTE,
                "extract_seconds": float(matte.meta.get("seconds", {}).get("total", float("nan")))})
    for metric in plugin_metrics():  # declared with a function of their own (evaluate.catalogue)
        out[metric.name] = metric.compute(matte, acq)
    return out
