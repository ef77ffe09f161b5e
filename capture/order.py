"""Are the photographs the slides, in order? Found from the known pattern sequence, at what this camera resolves.

A pixel that sees one spot of the monitor (the background, and much of a
clear object) records ``C_j = F + rho B_j(p)`` for every slide ``j``. The
stripe slides (Gray code, Section 3) tell each such pixel its spot ``p``; then
every slide's value there is known, and each photograph is matched to the
slide it looks like (least squares over a few thousand such pixels). A
photograph that looks like another slide than its place says is named, with
the slides that are missing or repeated.

A real lens blurs. Stripes finer than the camera resolves photograph as a
uniform grey and decode nothing, and a cosine of high frequency photographs
as its mean. So the check

- reads only the stripe levels the photos resolve (judged from the photos
  themselves: a resolved level reads clearly black or white on most pixels,
  an unresolved one near half way), so a spot is known to the cell of the
  finest resolved level;
- predicts each slide at a pixel by its mean over that cell (what the camera
  can see of it), and lets the photo keep any share ``beta`` in [0, 1] of it,
  the rest being the slide's mean over the whole monitor (a blur wider than a
  cell averages the slide over more than the cell, towards that mean): a slide
  whose detail the camera cannot see then fits a photo of any slide of the
  same mean as well as that slide does, and is no evidence either way.

A photo counts as out of place only when its own slide fits it clearly worse
than another slide does; photos that the camera cannot tell from every other
slide are counted (``told_apart``), never refused.
"""

from __future__ import annotations

import numpy as np

from envmatte.acquisition import plan as plan_mod

#: A stripe reading this close to half way decides nothing (the pixel sees an edge, or several spots).
MARGIN = 0.2
#: A stripe level is resolved when this share of the candidate pixels read it clearly (beyond MARGIN).
RESOLVED = 0.6
#: Pixels used for matching (the most confidently decoded, brightest first).
PIXELS = 3000
#: A photo is out of place when its own slide fits this many times worse than its best match.
WORSE = 2.0
#: Least share of a slide's detail a photo must show for the slide to count as what the photo shows.
BETA_MIN = 0.5
#: Grey levels of the ramp this close are not told apart (flicker; the ramp's steps are 1/16).
RAMP_NEAR = 0.07
#: Mean squared misfit (of the 0-1 scaled photos) within which two fits are as good: quantisation, noise, and a
#: linearisation a few per cent off (an sRGB camera fitted as a power law, flicker).
FLOOR = 1e-3
#: Median squared misfit (of the 0-1 scaled photos) under which the stripes' reading is taken as it is.
GOOD = 0.01
#: Fewest decoded pixels for the check to say anything.
MIN_PIXELS = 50


def _find(slides, pred) -> list[int]:
    return [j for j, s in enumerate(slides) if pred(s)]


def _stripes(slides, axis) -> list[int]:
    return _find(slides, lambda s: s.get("entry", {}).get("family") == "stripes"
                 and s["entry"]["axis"] == axis and not s["entry"].get("inverse"))


def _cells(n: int, L: int, used: int) -> np.ndarray:
    """Each monitor line's cell at the ``used``-th of ``L`` stripe levels (``2**used`` cells across)."""
    return ((np.arange(n) * 2**L) // n) >> (L - used)


def stripe_contrast(z: np.ndarray, slides: list[dict], shift: int = 0) -> dict | None:
    """Per axis, the share of pixels that read each stripe level clearly, and the levels resolved.

    ``z`` ``(P, S)`` as in :func:`decode_spots`. The resolved levels are the coarsest run of levels each read
    clearly on at least :data:`RESOLVED` of the pixels (a finer level cannot be resolved when a coarser one is
    not). Returns ``{axis: {"levels": L, "resolved": l, "share": [...]}}``, None when the stripes (read
    ``shift`` photos off) fall outside the photos.
    """
    out = {}
    for axis in ("row", "col"):
        idx = _stripes(slides, axis)
        if not idx or not all(0 <= j + shift < z.shape[1] for j in idx):
            return None
        share = [float(np.mean(np.abs(z[:, j + shift] - 0.5) > MARGIN)) for j in idx]
        L = int(slides[idx[0]]["entry"].get("levels") or len(idx))
        order = np.argsort([slides[j]["entry"]["level"] for j in idx])
        resolved = 0
        for o in order:
            if share[o] < RESOLVED:
                break
            resolved += 1
        out[axis] = {"levels": L, "resolved": resolved, "share": [round(share[o], 3) for o in order]}
    return out


def decode_spots(z: np.ndarray, slides: list[dict], n: int, shift: int = 0, resolved: dict | None = None):
    """Monitor cells ``(r, c)`` and confidence per pixel from the stripe photos, read at their places plus ``shift``.

    ``z`` ``(P, S)``: each pixel's photos over the slides, already normalised by its black and white
    (0 = black, 1 = white). ``resolved``: ``{axis: levels read}`` (default: every level). Returns ``(r, c, ok)``:
    the cell of each axis at its resolved levels (``2**resolved`` cells across the monitor), and whether every
    level read was clear; None when the stripes fall outside the photos.
    """
    P, S = z.shape
    ok = np.ones(P, bool)
    spot = {}
    for axis in ("row", "col"):
        idx = _stripes(slides, axis)
        if not idx:
            return None
        used = len(idx) if resolved is None else resolved[axis]
        code = np.zeros(P, np.int64)
        for j in idx:
            lv = slides[j]["entry"]["level"]
            if lv > used:
                continue
            jj = j + shift
            if not 0 <= jj < S:
                return None
            ok &= np.abs(z[:, jj] - 0.5) > MARGIN
            code |= (z[:, jj] > 0.5).astype(np.int64) << (used - lv)
        # Gray code to binary: the cell's index
        b = code.copy()
        s = 1
        while s < used:
            b ^= b >> s
            s <<= 1
        spot[axis] = b
    return spot["row"], spot["col"], ok


def _spread(cells: np.ndarray, e: np.ndarray, count: int) -> np.ndarray:
    """Per cell, how far the values ``e`` of its members lie apart (max minus min)."""
    hi, lo = np.full(count, -np.inf), np.full(count, np.inf)
    np.maximum.at(hi, cells, e)
    np.minimum.at(lo, cells, e)
    return hi - lo


def _cell_means(slide: dict, n: int, cr: np.ndarray, cc: np.ndarray, gamma: float):
    """A slide's emission ``v^gamma`` averaged over each monitor cell (``cr``, ``cc``: each line's cell).

    Returns ``(kind, means, spread, mean)``: ``spread`` how far the emission varies inside each cell (0 for a
    solid slide; a stripe level finer than the cells is all spread), ``mean`` over the whole monitor.
    """
    if slide["role"] == "response":
        v = float(slide["level"]) ** gamma
        return "const", v, 0.0, v
    kind, v = plan_mod.profile(slide["entry"], n)
    if kind == "const":
        return "const", float(v) ** gamma, 0.0, float(v) ** gamma
    if kind in ("row", "col"):
        cells = cr if kind == "row" else cc
        e = np.asarray(v, float) ** gamma
        count = int(cells.max()) + 1
        return kind, np.bincount(cells, e) / np.bincount(cells), _spread(cells, e, count), float(e.mean())
    img = np.asarray(plan_mod.image(slide["entry"], n), float) ** gamma
    if img.ndim == 3:
        img = img.mean(axis=-1)
    nc = int(cc.max()) + 1
    idx = (cr[:, None] * nc + cc[None, :]).ravel()
    count = (int(cr.max()) + 1) * nc
    means = (np.bincount(idx, img.ravel()) / np.bincount(idx)).reshape(-1, nc)
    return "image", means, _spread(idx, img.ravel(), count).reshape(-1, nc), float(img.mean())


def predict(slides: list[dict], n: int, r: np.ndarray, c: np.ndarray, levels: dict, gamma: float = 1.0,
            rough: bool = False):
    """``(P, S)``: each slide's emission at the pixels' cells ``(r, c)``, averaged over the cell.

    ``levels``: ``{axis: (stripe levels, levels read)}``; ``gamma``: the display's response ``v^gamma`` (1 when
    pre-compensated), so that slides predict linear photos. With ``rough``, also ``(P, S)``: how far the
    four neighbouring cells' values lie from the cell's, or its own values from one another (0 where the slide
    is uniform over the cell and around it, so that whatever the pixel's footprint sees of it is the
    prediction). Either way also ``(S,)`` last: each
    slide's mean over the whole monitor (what a blur far wider than a cell photographs).
    """
    cr = _cells(n, *levels["row"])
    cc = _cells(n, *levels["col"])
    out = np.empty((len(r), len(slides)))
    dev = np.zeros((len(r), len(slides))) if rough else None
    mu = np.empty(len(slides))
    nr, nc = int(cr.max()) + 1, int(cc.max()) + 1
    near = [(np.clip(r + dr, 0, nr - 1), np.clip(c + dc, 0, nc - 1)) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]
    for j, s in enumerate(slides):
        kind, m, spread, mu[j] = _cell_means(s, n, cr, cc, gamma)

        def at(rr, ccc, kind=kind, m=m):
            return m if kind == "const" else m[rr] if kind == "row" else m[ccc] if kind == "col" else m[rr, ccc]

        out[:, j] = at(r, c)
        if rough and kind != "const":
            dev[:, j] = np.max([at(r, c, m=spread), *(np.abs(at(rr, ccc) - out[:, j]) for rr, ccc in near)], axis=0)
    return (out, dev, mu) if rough else (out, mu)


def match(z: np.ndarray, B: np.ndarray, mu: np.ndarray | None = None):
    """Misfit of every photo against every slide's prediction, allowing the lens to keep any share of it.

    ``z`` ``(P, S_photos)``, ``B`` ``(P, S)`` predictions and ``mu`` ``(S,)`` the slides' means over the
    monitor (:func:`predict`; default: over the pixels). For photo ``i`` and slide ``j`` with contrast
    ``d_j = B_j - mu_j``, the least squares ``min_{0 <= beta <= 1} |z_i - mu_j - beta d_j|^2 / P``: the
    lens keeps a share ``beta`` of the cell's value and averages the rest over far more of the monitor.
    Returns ``(err (S_photos, S), beta, first)``: ``first`` each slide's first slide of identical
    prediction (the ramp's ends are the black and solid frames again; unresolved stripes are all the mid grey).
    """
    P = len(z)
    m = B.mean(axis=0) if mu is None else np.asarray(mu, float)
    D = B - m
    DD = (D * D).sum(axis=0)
    YD = z.T @ D - (m * D.sum(axis=0))[None, :]  # <z_i - mu_j, d_j>
    yy = (z * z).sum(axis=0)[:, None] - 2 * z.sum(axis=0)[:, None] * m[None, :] + P * m[None, :] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.clip(np.where(DD > 0, YD / DD, 0.0), 0.0, 1.0)
    err = np.maximum(yy - 2 * beta * YD + beta**2 * DD, 0.0) / P
    _, first, same = np.unique(B.T.round(4), axis=0, return_index=True, return_inverse=True)
    return err, beta, first[same.ravel()]


def describe(slide: dict) -> str:
    if slide["role"] == "response":
        return f"grey level {slide['level']:g}"
    e = slide["entry"]
    keys = [k for k in ("axis", "level", "t", "phase_setting", "size", "angle", "position", "blocks") if k in e]
    return e["family"] + "".join(f" {k}={e[k]}" for k in keys)


def _reading(z, slides, n, shift, gamma):
    """The stripes read ``shift`` photos off: ``(fit, pixels used, err, beta, same, (B, mu), contrast,
    (spots, levels))`` or None; ``spots`` every row's :func:`decode_spots`."""
    contrast = stripe_contrast(z, slides, shift)
    if contrast is None:
        return None
    resolved = {a: v["resolved"] for a, v in contrast.items()}
    if min(resolved.values()) == 0:
        return None
    d = decode_spots(z, slides, n, shift, resolved)
    if d is None or d[2].sum() < MIN_PIXELS:
        return None
    # (spread over the image: the candidates are in raster order)
    ok = np.flatnonzero(d[2])
    use = ok[np.linspace(0, len(ok) - 1, min(len(ok), PIXELS)).astype(int)]
    levels = {a: (v["levels"], v["resolved"]) for a, v in contrast.items()}
    B, mu = predict(slides, n, d[0][use], d[1][use], levels, gamma)
    err, beta, same = match(z[use], B, mu)
    return float(np.median(err.min(axis=1))), use, err, beta, same, (B, mu), contrast, (d, levels)


def check(z: np.ndarray, slides: list[dict], n: int, names: list[str], gamma: float = 1.0) -> dict:
    """Check that photo ``i`` shows slide ``i``; returns what was found and the evidence.

    ``z`` ``(P, S_photos)`` photos of candidate pixels (brightest first), each pixel scaled from its darkest
    photo (0) to its brightest (1): the sequence has black and white slides, wherever they ended up. ``names`` the
    photos' file names (for messages). Returns a dict: ``pixels`` (used; 0: it could not be checked),
    ``problems`` (messages; none: no photo is out of place), ``told_apart`` (photos whose own slide fits
    clearly better than every slide of another prediction: the ones the check could vouch for; ``vague``: the
    others, whose place it cannot confirm), ``stripes``
    (per axis the levels resolved and each level's share of clear readings), ``shift``, ``best`` (each
    photo's best slide), and for the pixels used ``rows`` (into ``z``), ``pred`` and ``rough`` (the slides'
    predictions and how uneven each is around the pixel: :func:`predict`), ``cells`` (their decoded row and
    column cells, at ``levels`` ``{axis: (stripe levels, levels read)}``), ``spots`` (every row's cells and
    whether they read clearly: :func:`decode_spots`) and ``beta`` (each photo's kept contrast of its own
    slide).
    """
    P, S = z.shape
    found = None
    # the stripes read at their places, or a few photos off (a slide missing before them): the reading under
    # which the slides explain the photos best (wrong spots explain the stripes themselves, but nothing else)
    for shift in sorted(range(-3, 4), key=abs):
        r = _reading(z, slides, n, shift, gamma)
        if r is None:
            continue
        if found is None or r[0] < found[0][0]:
            found = (r, shift)
        if r[0] < GOOD:  # the nearest reading that explains the photos: a pass of stripes alone fits any shift
            break
    if found is None:
        contrast = stripe_contrast(z, slides)
        return {"pixels": 0, "problems": [], "best": None, "told_apart": 0, "vague": list(range(min(S, len(slides)))),
                "stripes": contrast, "shift": None}
    (_, use, err, beta, same, (B, mu), contrast, (spots, levels)), shift = found
    r, c = spots[0][use], spots[1][use]
    rough = predict(slides, n, r, c, levels, gamma, rough=True)[1]  # (only the chosen reading's: for the gains)
    # a slide is evidence against a photo's place only through what the photo shows of it: its level (a solid
    # slide) or its detail (kept at least BETA_MIN); a slide whose detail the photo lacks fits only its mean,
    # which the photo's own slide may miss by a flicker
    own = np.array([err[i, i] if i < len(slides) else np.inf for i in range(S)])
    solid = B.std(axis=0) == 0
    alt = np.where(solid[None, :] | (beta >= BETA_MIN), err, np.inf)
    # nor is a grey level near the photo's own slide's mean (the ramp's steps are 1/16; black and white are its
    # ends again): a flicker of 2%, or a linearisation a few per cent off, moves a solid photo half way to its
    # neighbour's level, and a blurred pattern photographs as its mean
    for i in range(min(S, len(slides))):
        near = solid & (np.abs(B[0] - mu[i]) <= RAMP_NEAR)
        near[i] = False
        alt[i, near] = np.inf
    best = alt.argmin(axis=1)
    problems = []
    for i in range(S):
        if own[i] > WORSE * alt[i, best[i]] + FLOOR and (i >= len(slides) or same[best[i]] != same[i]):
            problems.append(f"photo {i} ({names[i]}) shows slide {best[i]} ({describe(slides[best[i]])}), "
                            f"expected slide {i} ({describe(slides[i]) if i < len(slides) else 'none: too many photos'})")
    # vouched for: every slide of another prediction fits the photo clearly worse than its own
    S0 = min(S, len(slides))
    # (and its slide would count as evidence were it elsewhere: solid, or its detail kept)
    vague = [i for i in range(S0) if not ((solid[i] or beta[i, i] >= BETA_MIN)
                                          and (err[i, same != same[i]] > WORSE * own[i] + FLOOR).all())]
    distinct = [bool((err[i, same != same[best[i]]] > WORSE * alt[i, best[i]] + FLOOR).all()) for i in range(S)]
    fits = err <= WORSE * alt[np.arange(S), best][:, None] + FLOOR  # as good as the photo's best match, or nearly
    summary = []
    if problems:
        # the usual fault: from some photo on, every photo shows the slide d places later (d slides not
        # photographed) or earlier (|d| extra photos)
        i0 = next(i for i in range(S) if i >= len(slides) or not fits[i, i])
        for d in sorted({int(best[i0]) - i0, *range(-3, 4)} - {0}, key=abs):
            # over the photos that show one slide clearly: the others fit their neighbours' slides as well
            rest = [i for i in range(i0, S) if 0 <= i + d < len(slides) and distinct[i]]
            if rest and np.mean([fits[i, i + d] for i in rest]) > 0.6:
                if d > 0:
                    gone = ", ".join(f"{j} ({describe(slides[j])})" for j in range(i0, i0 + d))
                    summary.append(f"not photographed: slide(s) {gone}; from photo {i0} ({names[i0]}) on, every photo "
                                   f"shows the slide {d} later")
                else:
                    summary.append(f"{-d} photo(s) too many from photo {i0} ({names[i0]}) on (repeated or extra "
                                   "shots): the photos after them show the slides they should")
                break
    return {"pixels": len(use), "problems": summary + problems, "best": best.tolist(), "told_apart": S0 - len(vague),
            "vague": vague,
            "stripes": contrast, "shift": shift, "rows": use, "pred": B, "rough": rough, "cells": (r, c),
            "levels": levels, "spots": spots,
            "beta": np.array([beta[i, i] for i in range(S0)])}
