"""A pass's photos checked against its slides, registered, and checked again (``import``'s step 3).

The order check (:mod:`capture.order`) decodes the background's monitor cells
from the stripe photos; those cells give the camera-to-monitor map against
which each photo's offset is measured (:mod:`capture.register`). The photos
are then moved back by their offsets and checked again, so that a camera that
shook (or a tripod bumped after the stripes) does not make a correct capture
look out of order; the second check's verdict stands.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import ndimage

from envmatte.errors import CaptureError

from . import order, photos, register, shift

#: What ``--order-check`` may say: refuse a capture the check finds out of order (strict), warn and import it
#: anyway (warn), or not check (off). A check that cannot decide warns in every mode and goes on.
ORDER_CHECKS = ("strict", "warn", "off")
#: Offsets are applied when they spread (rms about their median) by more than this many pixels: below it lies the
#: measurement's own error on still photographs.
SHAKE_MIN = 0.08
#: Background pixels the offsets are fitted on (at most; spread over the image).
BACKGROUND = 2000
#: Photos (of most contrast on the background, spread over the sequence) the blur and the camera-to-monitor
#: map are fitted to, and that tell a still camera.
SAMPLE = 24
#: A measured offset this many robust deviations from its side's median is an outlier (not used).
OUTLIER = 5.0
#: The reference pass is moved onto the object pass's frame when they lie this far apart (px).
TIE_MIN_PX = 0.02


def _candidates(lin, lohi, clipped):
    """The pixels the check reads (the widest spans, unclipped) and their photos scaled from black (0) to white."""
    lo, hi = lohi
    span = hi - lo
    # a clipped pixel says nothing of which slide it saw (a grey and the white are both full scale)
    clipped = lin.clipped(photos.CLIP) if clipped is None else clipped
    usable = np.where(clipped.ravel(), -1.0, span)
    cand = np.argsort(-usable)[:20 * order.PIXELS]
    cand = np.sort(cand[usable[cand] > photos.DARK])
    x = lin.pixels(cand).mean(axis=1)
    # each pixel's black and white: the medians of its photos near its darkest and near its brightest (many
    # photos show a pixel white or black; one extreme photo carries a flicker's error). (Its extremes from
    # these photos themselves: ``lohi`` may be the photos' before they were moved back.)
    a = x.min(axis=1, keepdims=True)
    b = x.max(axis=1, keepdims=True) - a
    top = np.nanmedian(np.where(x >= a + 0.9 * b, x, np.nan), axis=1)[:, None]
    bottom = np.nanmedian(np.where(x <= a + 0.1 * b, x, np.nan), axis=1)[:, None]
    return cand, (x - bottom) / (top - bottom)


def _filled(off: np.ndarray, bump, ref: np.ndarray | None = None) -> np.ndarray:
    """``off`` with what is not measured (NaN) set to the median of its side of ``bump`` (0 without one),
    the medians taken over ``ref`` (default ``off``)."""
    ref = off if ref is None else ref
    fill = np.zeros_like(off)
    if bump is not None:
        for part in (slice(0, bump[1]), slice(bump[1], None)):
            if np.isfinite(ref[part]).any():
                fill[part] = np.nan_to_num(np.nanmedian(ref[part], axis=0))
    return np.where(np.isfinite(off), off, fill)


def _spread(off: np.ndarray, bump) -> np.ndarray:
    """Each measured component's deviation from the median of its side of ``bump`` (NaN where not measured)."""
    return off - _filled(np.full_like(off, np.nan), bump, off)


def _rms(off: np.ndarray, bump) -> float:
    """The shake: the measured components' rms deviation from their side of ``bump``, as a 2-D length."""
    dev = _spread(off, bump)
    ok = np.isfinite(dev)
    return float(np.sqrt(2 * np.mean(dev[ok] ** 2))) if ok.any() else 0.0


def _clean(off: np.ndarray) -> tuple[np.ndarray, object]:
    """``off`` without outliers (a component further than :data:`OUTLIER` robust deviations, and 0.05 px,
    from the median of its side of a bump: a fit that a slide's edge or the object misled), and the bump."""
    off = off.copy()
    for _ in range(2):
        bump = shift.find_bump(off)
        dev = _spread(off, bump)
        for ax in (0, 1):
            d = dev[:, ax]
            ok = np.isfinite(d)
            if ok.sum() >= 3:
                mad = max(1.4826 * np.median(np.abs(d[ok])), shift.SURE)
                off[ok & (np.abs(np.nan_to_num(d)) > OUTLIER * mad + 0.05), ax] = np.nan
    return off, shift.find_bump(off)


def _pattern_offsets(pred, zb, yb, photos, sigma, fits=None) -> tuple[np.ndarray, np.ndarray]:
    """The photos' offsets about their median, and the median (the offset of the photos' frame in the map's).

    ``fits``: photo -> offset (or None) already fitted under this ``pred`` and ``sigma``, added to (the sample's
    photos are among all the pattern photos fitted after them: each is fitted once)."""
    fits = {} if fits is None else fits
    off = np.full((len(pred.slides), 2), np.nan)
    for j in photos:
        if j not in fits:
            fits[j] = register.fit_offset(pred, j, zb[:, j], yb, sigma)
        if fits[j] is not None:
            off[j] = fits[j]
    off[np.abs(off) >= shift.MAX_SHIFT - 1e-3] = np.nan  # a fit that ran to the bound found nothing
    m = np.nan_to_num(np.nanmedian(off, axis=0)) if np.isfinite(off).any() else np.zeros(2)
    return off - m, m


def _background(H, found, cand, shape, n) -> np.ndarray:
    """Rows of ``cand`` that see the monitor directly, spread over the image (at most :data:`BACKGROUND`).

    The decoded pixels whose cells the camera-to-monitor map ``H`` puts them in (within a cell), and the
    undecoded ones between them (a stripe's edge reads neither black nor white: those pixels place the
    stripes), but none next to a pixel decoded elsewhere (it sees the monitor through the object).
    """
    h, w = shape
    r, c, ok = found["spots"]
    cells = {a: 2 ** v[1] for a, v in found["levels"].items()}
    y, x = cand // w, cand % w
    uv = H(np.column_stack([x, y]).astype(np.float64))
    agree = ok & (np.abs(np.floor(uv[:, 1] / (n / cells["row"])) - r) <= 1) & (
        np.abs(np.floor(uv[:, 0] / (n / cells["col"])) - c) <= 1)
    img = np.zeros((h, w), np.int8)  # 1: agrees, -1: decoded elsewhere, 0: not decoded or not a candidate
    img[y[ok], x[ok]] = -1
    img[y[agree], x[agree]] = 1
    near_object = ndimage.binary_dilation(img == -1, iterations=1)
    between = ndimage.binary_dilation(img == 1, iterations=1) & ~near_object
    keep = np.flatnonzero(agree | (~ok & between[y, x]))
    return keep[np.linspace(0, len(keep) - 1, min(len(keep), BACKGROUND)).astype(int)]


def _offsets(lin, found, cand, z, slides, n, gamma, names):
    """Each photo's camera offset (:mod:`capture.register`); ``(offsets or None, record, (map, background))``.

    The blur and the camera-to-monitor map are fitted to a sample of the pattern photos of most contrast,
    spread over the sequence; when their offsets spread by no more than :data:`SHAKE_MIN` and show no bump,
    the camera is taken as still (the record says so) and nothing else is measured. Otherwise every pattern
    photo's offset, then the solid photos' (:func:`register.solid_offsets`).
    """
    h, w = lin.shape[:2]
    flat = cand[found["rows"]]
    yx = np.column_stack([flat // w, flat % w]).astype(np.float64)
    r, c = found["cells"]
    got = register.homography(yx, r, c, n, {a: 2 ** v[1] for a, v in found["levels"].items()})
    if got is None:
        return None, {"measured": False, "why": "the decoded pixels lie on no one plane (no background seen)"}, None
    H, inl = got
    S = min(z.shape[1], len(slides))
    pred = register.Predictor(slides[:S], n, H, yx[inl], gamma)
    rows = _background(H, found, cand, (h, w), n)
    zb, yb = z[rows][:, :S], np.column_stack([cand[rows] // w, cand[rows] % w]).astype(np.float64)
    vary = [j for j in range(S) if pred.varies(j)]
    # the sample: in each sixth of the sequence, the photos whose slides vary most over the background
    spread = np.array([pred(j, yb, 0.0).std() for j in vary])
    sample = sorted(vary[k] for part in np.array_split(np.arange(len(vary)), 6)
                    for k in part[np.argsort(spread[part])[::-1][:SAMPLE // 6]])
    sigma = register.fit_blur(pred, zb, yb, sample) if sample else 0.0
    first, _ = _pattern_offsets(pred, zb, yb, sample, sigma)
    placed = [j for j in sample if np.isfinite(first[j]).any()]
    if placed:
        # the blur again over those measured, at their offsets, and the map refitted to them
        sigma = register.fit_blur(pred, zb, yb, placed, first)
        register.refine(pred, zb, yb, {j: first[j] for j in placed}, sigma)
    fits: dict = {}  # (the map and the blur are final from here on)
    off, m = _pattern_offsets(pred, zb, yb, sample, sigma, fits)
    off, bump = _clean(off)
    still = bump is None and _rms(off, None) <= SHAKE_MIN
    solid = [j for j in range(S) if not pred.varies(j) and register.level(slides[j]) >= register.SOLID_MIN]
    tie = None
    if not still:
        off, m = _pattern_offsets(pred, zb, yb, vary, sigma, fits)
        off, _ = _clean(off)
        # the solid photos, tied to the pattern photos moved back by all that is known of their offsets
        off[solid], tie = register.solid_offsets(lin, solid, vary, _filled(off, shift.find_bump(off)), slides, n)
        off, bump = _clean(off)
    measured = np.isfinite(off)
    seen = measured.any(axis=1)
    rms = _rms(off, bump)
    off = _filled(off, bump)
    info = {"measured": True, "photos_measured": int(seen.sum()), "still": bool(still),
            "solid_measured": int(measured[solid].any(axis=1).sum()) if solid else 0, "solid_tie": tie,
            "blur_px": round(sigma, 3), "rms_px": round(rms, 4), "applied": bool(rms > SHAKE_MIN or bump),
            "background_pixels": int(len(rows)),
            "offsets": [[round(float(v), 4) if m else None for v, m in zip(o, ok, strict=True)]
                        for o, ok in zip(off, measured, strict=True)]}
    if bump is not None:
        info["bump"] = {"after": bump[0], "photo": bump[1], "name": names[bump[1]], "dy": round(bump[2], 3),
                        "dx": round(bump[3], 3)}
    # the map, for tying the passes together (:func:`register.pass_offset`): the photos moved back see the
    # monitor through it moved by the median offset
    view = (pred.H, m, yb)
    if not info["applied"]:
        return None, info, view
    full = np.zeros((lin.shape[3], 2))
    full[:S] = off
    return full, info, view


def tie_passes(found, rfound, ref_lin) -> tuple[object, dict | None]:
    """The reference pass moved into the object pass's frame: ``(ref_lin, record or None)``.

    Both passes see the monitor's background through the camera-to-monitor map of their own (registered)
    frame; the offset between the maps (:func:`register.pass_offset`) is how far the camera moved between
    the passes (the object taken away, say), applied beyond :data:`TIE_MIN_PX`.
    """
    if not found or not rfound or found.get("view") is None or rfound.get("view") is None:
        return ref_lin, None
    (H, m, _), (H_ref, m_ref, yb) = found["view"], rfound["view"]
    d = register.pass_offset(H, m, H_ref, m_ref, yb)
    if d is None:
        return ref_lin, {"measured": False}
    applied = bool(np.hypot(*d) > TIE_MIN_PX)
    if applied:
        base = np.zeros((ref_lin.shape[3], 2)) if ref_lin.offsets is None else ref_lin.offsets
        ref_lin = ref_lin.shifted(base + d)
    return ref_lin, {"measured": True, "dy": round(float(d[0]), 4), "dx": round(float(d[1]), 4), "applied": applied}


def _verdict(found, slides, names, what, mode) -> dict:
    """The evidence for the manifest; raises CaptureError in strict mode for photos out of place."""
    problems = found["problems"]
    if len(names) != len(slides):
        detail = problems[:8]
        if not detail and found["pixels"] and len(names) < len(slides):
            missing = ", ".join(f"{j} ({order.describe(slides[j])})" for j in range(len(names), len(slides))[:5])
            detail = [f"every photo shows its slide; the last {len(slides) - len(names)} slide(s) were not "
                      f"photographed: {missing}"]
        detail = detail or ["(their order could not be checked: the stripe photos do not decode)"]
        raise CaptureError(f"the {what} photographs do not match the capture manifest's {len(slides)} slides "
                           f"({len(names)} given):\n  " + "\n  ".join(detail))
    evidence = {"mode": mode, "pixels": found["pixels"], "photos": len(names), "told_apart": found["told_apart"],
                "vague": found["vague"], "stripes": found["stripes"], "shift": found["shift"], "problems": problems[:20]}
    if not found["pixels"]:
        evidence["decision"] = "undecided"
        warnings.warn(f"the {what} photographs' order could not be checked (too few pixels read the stripes "
                      "clearly); imported as given", stacklevel=4)
    elif problems:
        evidence["decision"] = "out of order"
        msg = (f"the {what} photographs are not the capture manifest's slides in order:\n  "
               + "\n  ".join(problems[:8]))
        if mode == "strict":
            raise CaptureError(msg + "\n(to import them as they are anyway: --order-check warn)")
        warnings.warn(msg + "\n(imported as given: --order-check warn)", stacklevel=4)
    else:
        evidence["decision"] = "confirmed"
    return evidence


def check_pass(lin, slides, n, names, what, gamma=1.0, clipped=None, mode="strict", lohi=None):
    """Check a pass's photos against its slides, registering them on the way; ``(evidence, found, cand, lin)``.

    ``evidence`` goes into the manifest (with ``registration``: :func:`_offsets`'s record); ``found`` is the
    check's result (:func:`order.check`, with ``view``: the camera-to-monitor map and the background pixels it
    was fitted on, or None; None when ``mode`` is off), ``cand`` the flat pixels its rows index,
    ``lin`` the photos moved back by their offsets (as given when none were applied). Raises CaptureError for
    a wrong count, and in strict mode for photos out of place or a bumped camera.
    """
    if mode == "off":
        if len(names) != len(slides):
            raise CaptureError(f"the {what} photographs do not match the capture manifest's {len(slides)} slides "
                               f"({len(names)} given)")
        return {"mode": "off", "decision": "not checked"}, None, None, lin
    lohi = lin.span() if lohi is None else lohi
    cand, z = _candidates(lin, lohi, clipped)
    found = order.check(z, slides, n, names, gamma)
    reg, view = {"measured": False, "why": "the stripes did not decode"}, None
    if found["pixels"] and len(names) == len(slides) and found["shift"] != 0:
        reg = {"measured": False, "why": "the stripes read off their places: the photos are not the slides in order"}
    elif found["pixels"] and len(names) == len(slides):
        off, reg, view = _offsets(lin, found, cand, z, slides, n, gamma, names)
        if off is not None:
            lin = lin.shifted(off)
            # (each pixel's span as before: a fraction of a pixel's move changes it little)
            cand, z = _candidates(lin, lohi, clipped)
            found = order.check(z, slides, n, names, gamma)
    found["view"] = view
    evidence = _verdict(found, slides, names, what, mode)
    evidence["registration"] = reg
    if "bump" in reg:
        b = reg["bump"]
        when = (f"photo {b['photo']} ({b['name']})" if b["after"] == b["photo"] - 1 else
                f"photo {b['photo']} ({b['name']}; at or after photo {b['after'] + 1}: the photos between show "
                "nothing that moves)")
        msg = (f"the camera moved by ({b['dy']:+.2f}, {b['dx']:+.2f}) px (down, right) from {when} of the {what} "
               "on: a bumped tripod")
        if mode == "strict":
            raise CaptureError(msg + "; the photos after it were registered back, but a moved camera also sees the "
                               "object from elsewhere (to import them registered anyway: --order-check warn)")
        warnings.warn(msg + "; the photos after it were registered back", stacklevel=3)
    return evidence, found, cand, lin
