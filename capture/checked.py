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

from envmatte.simulate import plan as plan_mod

from . import order, photos, register, shift

#: What ``--order-check`` may say: refuse a capture the check finds out of order (strict), warn and import it
#: anyway (warn), or not check (off). A check that cannot decide warns in every mode and goes on.
ORDER_CHECKS = ("strict", "warn", "off")
#: Offsets are applied when they spread (rms about their median) by more than this many pixels: below it lies the
#: measurement's own error on still photographs.
SHAKE_MIN = 0.08
#: Photos (of most contrast on the background, spread over the sequence) the blur and the camera-to-monitor
#: map are fitted to, and that tell a still camera.
SAMPLE = 24
#: A measured offset this many robust deviations from its side's median is an outlier (not used).
OUTLIER = 5.0
#: Blocks across the monitor, and how uniform (std of the block means) a slide must be over them, for its
#: photo to join the average that ties the solid photos' frame to the pattern photos'.
BLOCKS = 16
TIE_UNIFORM = 0.1
#: The tie's standard error may reach this (px): it averages photos whose own offsets are not measured, so it
#: is no surer than their mean shake anyway.
TIE_SURE = 0.05
#: Fewest photos averaged for the tie.
TIE_MIN = 6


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


def _level(slide: dict) -> float:
    """A solid slide's level (the ramp's, the white's value, the black's 0); 0 for any other."""
    if slide["role"] == "response":
        return float(slide["level"])
    e = slide["entry"]
    return float(e.get("value", 1.0)) if e["family"] == "solid" else 0.0


def _solid_offsets(lin, solid, pattern, known, slides, n):
    """The solid photos' offsets, in the pattern photos' frame where it can be found; ``(offsets, tie)``.

    Their background is uniform, so they are registered on what the object shows, each (divided by its level)
    against their median (:func:`shift.image_offset`, two rounds). The pattern photos whose slides are
    uniform over blocks of 1/16 of the monitor (within :data:`TIE_UNIFORM`), moved back by what is known of
    their offsets (``known``: :func:`_filled`), average to the object in front of a uniform grey: it shows the
    object as a solid slide does, and its offset from the solid photos' median ties the two frames (``tie``,
    or None). Most such slides are fine detail whose own offsets are not measured, so the tie is no surer than
    their mean shake (about the shake over the square root of their number).
    """
    out = np.full((len(solid), 2), np.nan)
    if len(solid) < 2:
        return out, None
    h = lin.shape[0]
    imgs = [lin.rows(0, h, [j])[..., 0].mean(axis=-1) / _level(slides[j]) for j in solid]
    rel = np.zeros((len(solid), 2))
    for _ in range(2):
        ref = np.median([ndimage.shift(im, -o, order=3, mode="nearest") for im, o in zip(imgs, rel, strict=True)],
                        axis=0)
        model = shift.image_model(ref)
        got = [shift.image_offset(ref, im, model=model) for im in imgs]
        ok = np.array([g is not None for g in got])
        if not ok.any():
            return out, None
        rel = np.array([g if g is not None else [0.0, 0.0] for g in got])
        rel[ok] -= np.median(rel[ok], axis=0)
    out[ok] = rel[ok]
    # the pattern photos whose slides are uniform at the scale of a few camera pixels: the object in front of
    # them averages to the object in front of a uniform grey
    b = max(1, n // BLOCKS)
    use, blocks = [], []
    for j in pattern:
        img = np.asarray(plan_mod.image(slides[j]["entry"], n), float).reshape(n, n, -1).mean(axis=-1)
        bl = img[:n // b * b, :n // b * b].reshape(n // b, b, n // b, b).mean(axis=(1, 3))
        if bl.std() < TIE_UNIFORM:
            use.append(j)
            blocks.append(bl)
    if len(use) < TIE_MIN or np.std(np.mean(blocks, axis=0)) > TIE_UNIFORM / 2:
        return out, None
    avg = np.mean([ndimage.shift(lin.rows(0, h, [j])[..., 0].mean(axis=-1), -known[j], order=3, mode="nearest")
                   for j in use], axis=0)
    tie = shift.image_offset(ref, avg, sure=TIE_SURE, model=model)
    if tie is None:
        return out, None
    out -= tie
    return out, [round(float(v), 4) for v in tie]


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


def _pattern_offsets(pred, zb, yb, photos, sigma) -> np.ndarray:
    off = np.full((len(pred.slides), 2), np.nan)
    for j in photos:
        o = register.fit_offset(pred, j, zb[:, j], yb, sigma)
        if o is not None:
            off[j] = o
    off[np.abs(off) >= shift.MAX_SHIFT - 1e-3] = np.nan  # a fit that ran to the bound found nothing
    return off - (np.nanmedian(off, axis=0) if np.isfinite(off).any() else 0.0)


def _offsets(lin, found, cand, z, slides, n, gamma, names):
    """Each photo's camera offset (:mod:`capture.register`) and the record of it; ``(offsets or None, info)``.

    The blur and the camera-to-monitor map are fitted to a sample of the pattern photos of most contrast,
    spread over the sequence; when their offsets spread by no more than :data:`SHAKE_MIN` and show no bump,
    the camera is taken as still (the record says so) and nothing else is measured. Otherwise every pattern
    photo's offset, then the solid photos' (:func:`_solid_offsets`).
    """
    h, w = lin.shape[:2]
    flat = cand[found["rows"]]
    yx = np.column_stack([flat // w, flat % w]).astype(np.float64)
    r, c = found["cells"]
    got = register.homography(yx, r, c, n, {a: 2 ** v[1] for a, v in found["levels"].items()})
    if got is None:
        return None, {"measured": False, "why": "the decoded pixels lie on no one plane (no background seen)"}
    H, inl = got
    S = min(z.shape[1], len(slides))
    pred = register.Predictor(slides[:S], n, H, yx[inl], gamma)
    zb, yb = z[found["rows"]][inl][:, :S], yx[inl]
    # (not the stripes the spots were decoded from: the pixels were chosen for reading them clearly, so none
    # of them lies on their edges)
    decoding = set(order.stripe_slides(slides))
    vary = [j for j in range(S) if pred.varies(j) and j not in decoding]
    # the sample: in each sixth of the sequence, the photos whose slides vary most over the background
    spread = np.array([pred(j, yb, 0.0).std() for j in vary])
    sample = sorted(vary[k] for part in np.array_split(np.arange(len(vary)), 6)
                    for k in part[np.argsort(spread[part])[::-1][:SAMPLE // 6]])
    sigma = register.fit_blur(pred, zb, yb, sample) if sample else 0.0
    first = _pattern_offsets(pred, zb, yb, sample, sigma)
    placed = [j for j in sample if np.isfinite(first[j]).any()]
    if placed:
        # the blur again over those measured, at their offsets, and the map refitted to them
        sigma = register.fit_blur(pred, zb, yb, placed, first)
        register.refine(pred, zb, yb, {j: first[j] for j in placed}, sigma)
    off, bump = _clean(_pattern_offsets(pred, zb, yb, sample, sigma))
    still = bump is None and _rms(off, None) <= SHAKE_MIN
    solid = [j for j in range(S) if not pred.varies(j) and _level(slides[j]) >= register.SOLID_MIN]
    tie = None
    if not still:
        off, _ = _clean(_pattern_offsets(pred, zb, yb, vary, sigma))
        # the solid photos, tied to the pattern photos moved back by all that is known of their offsets
        off[solid], tie = _solid_offsets(lin, solid, vary, _filled(off, shift.find_bump(off)), slides, n)
        off, bump = _clean(off)
    measured = np.isfinite(off)
    seen = measured.any(axis=1)
    rms = _rms(off, bump)
    off = _filled(off, bump)
    info = {"measured": True, "photos_measured": int(seen.sum()), "still": bool(still),
            "solid_measured": int(measured[solid].any(axis=1).sum()) if solid else 0, "solid_tie": tie,
            "blur_px": round(sigma, 3), "rms_px": round(rms, 4), "applied": bool(rms > SHAKE_MIN or bump),
            "background_pixels": int(inl.sum()),
            "offsets": [[round(float(v), 4) if m else None for v, m in zip(o, ok, strict=True)]
                        for o, ok in zip(off, measured, strict=True)]}
    if bump is not None:
        info["bump"] = {"after": bump[0], "photo": bump[1], "name": names[bump[1]], "dy": round(bump[2], 3),
                        "dx": round(bump[3], 3)}
    if not info["applied"]:
        return None, info
    full = np.zeros((lin.shape[3], 2))
    full[:S] = off
    return full, info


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
    check's result (:func:`order.check`; None when ``mode`` is off), ``cand`` the flat pixels its rows index,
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
    reg = {"measured": False, "why": "the stripes did not decode"}
    if found["pixels"] and len(names) == len(slides):
        off, reg = _offsets(lin, found, cand, z, slides, n, gamma, names)
        if off is not None:
            lin = lin.shifted(off)
            # (each pixel's span as before: a fraction of a pixel's move changes it little)
            cand, z = _candidates(lin, lohi, clipped)
            found = order.check(z, slides, n, names, gamma)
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
