"""Are the photographs the slides, in order? Found from the known pattern sequence.

A pixel that sees one spot of the monitor (the background, and much of a
clear object) records ``C_j = F + rho B_j(p)`` for every slide ``j``. The
stripe slides (Gray code, Section 3) tell each such pixel its spot ``p``; then
every slide's value there is known, and each photograph is matched to the
slide it looks like (least squares over a few thousand such pixels). A
photograph that looks like another slide than its place says is named, with
the slides that are missing or repeated.
"""

from __future__ import annotations

import numpy as np

from envmatte.simulate import plan as plan_mod

#: A stripe reading this close to half way decides nothing (the pixel sees an edge, or several spots).
MARGIN = 0.2
#: Pixels used for matching (the most confidently decoded, brightest first).
PIXELS = 3000
#: A photo is out of place when its own slide fits this many times worse than its best match.
WORSE = 2.0
#: Median squared misfit (of the 0-1 scaled photos) under which the stripes' reading is taken as it is.
GOOD = 0.01
#: Fewest decoded pixels for the check to say anything.
MIN_PIXELS = 50


def _values(slide: dict, n: int, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """A slide's pattern values at monitor spots ``(r, c)``."""
    if slide["role"] == "response":
        return np.full(len(r), float(slide["level"]))
    kind, v = plan_mod.profile(slide["entry"], n)
    if kind == "const":
        return np.full(len(r), float(v))
    if kind == "row":
        return np.asarray(v)[r]
    if kind == "col":
        return np.asarray(v)[c]
    img = plan_mod.image(slide["entry"], n)
    return img[r, c] if img.ndim == 2 else img[r, c].mean(axis=-1)


def _find(slides, pred) -> list[int]:
    return [j for j, s in enumerate(slides) if pred(s)]


def decode_spots(z: np.ndarray, slides: list[dict], n: int, shift: int = 0):
    """Monitor spots ``(r, c)`` and confidence per pixel from the stripe photos, read at their places plus ``shift``.

    ``z`` ``(P, S)``: each pixel's photos over the slides, already normalised by its black and white
    (0 = black, 1 = white). Returns ``(r, c, ok)``.
    """
    P, S = z.shape
    ok = np.ones(P, bool)
    spot = {}
    for axis in ("row", "col"):
        idx = [j for j in _find(slides, lambda s: s.get("entry", {}).get("family") == "stripes"
                                and s["entry"]["axis"] == axis and not s["entry"].get("inverse"))]
        levels = [slides[j]["entry"]["level"] for j in idx]
        if not idx:
            return None
        L = int(slides[idx[0]]["entry"].get("levels") or max(levels))
        code = np.zeros(P, np.int64)
        for j, lv in zip(idx, levels, strict=True):
            jj = j + shift
            if not 0 <= jj < S:
                return None
            bit = z[:, jj] > 0.5
            ok &= np.abs(z[:, jj] - 0.5) > MARGIN
            code |= bit.astype(np.int64) << (L - lv)
        # Gray code to binary, then the centre of the stripe cell
        b = code.copy()
        s = 1
        while s < L:
            b ^= b >> s
            s <<= 1
        spot[axis] = np.clip(((b + 0.5) * n / 2**L).astype(np.int64), 0, n - 1)
    return spot["row"], spot["col"], ok


def match(z: np.ndarray, slides: list[dict], n: int, r: np.ndarray, c: np.ndarray, gamma: float = 1.0):
    """``err[i, j]``: mean squared difference between photo ``i`` and slide ``j`` at the pixels' spots, and
    each slide's first identical slide (the ramp's ends are the black and solid frames again). ``gamma``: the
    display's response ``v^gamma`` (1 when pre-compensated), so that slides predict linear photos."""
    B = np.stack([_values(s, n, r, c) for s in slides], axis=1) ** gamma  # (P, S)
    zz = (z * z).sum(0)[:, None] + (B * B).sum(0)[None, :] - 2 * z.T @ B
    _, first, same = np.unique(B.T.round(6), axis=0, return_index=True, return_inverse=True)
    return np.maximum(zz, 0.0) / len(r), first[same.ravel()]


def describe(slide: dict) -> str:
    if slide["role"] == "response":
        return f"grey level {slide['level']:g}"
    e = slide["entry"]
    keys = [k for k in ("axis", "level", "t", "phase_setting", "size", "angle", "position", "blocks") if k in e]
    return e["family"] + "".join(f" {k}={e[k]}" for k in keys)


def check(z: np.ndarray, slides: list[dict], n: int, names: list[str], gamma: float = 1.0) -> dict:
    """Check that photo ``i`` shows slide ``i``; returns what was found.

    ``z`` ``(P, S_photos)`` photos of candidate pixels (brightest first), each pixel scaled from its darkest
    photo (0) to its brightest (1): the sequence has black and white slides, wherever they ended up. ``names`` the
    photos' file names (for messages). Returns ``{"pixels": used, "problems": [message, ...], "best": [...]}``
    (no problems: the order is confirmed; ``pixels == 0``: it could not be checked).
    """
    P, S = z.shape
    found = None
    # the stripes read at their places, or a few photos off (a slide missing before them): the reading under
    # which the slides explain the photos best (wrong spots explain the stripes themselves, but nothing else)
    for shift in sorted(range(-3, 4), key=abs):
        d = decode_spots(z, slides, n, shift)
        if d is None or d[2].sum() < MIN_PIXELS:
            continue
        use = np.flatnonzero(d[2])[:PIXELS]
        err, same = match(z[use], slides, n, d[0][use], d[1][use], gamma)
        fit = float(np.median(err.min(axis=1)))
        if found is None or fit < found[0]:
            found = (fit, use, err, same)
        if fit < GOOD:  # the nearest reading that explains the photos: a pass of stripes alone fits any shift
            break
    if found is None:
        return {"pixels": 0, "problems": [], "best": None}
    _, use, err, same = found
    best = err.argmin(axis=1)
    problems = []
    for i in range(S):
        own = err[i, i] if i < len(slides) else np.inf
        if own > WORSE * err[i, best[i]] + 1e-4 and (i >= len(slides) or same[best[i]] != same[i]):
            problems.append(f"photo {i} ({names[i]}) shows slide {best[i]} ({describe(slides[best[i]])}), "
                            f"expected slide {i} ({describe(slides[i]) if i < len(slides) else 'none: too many photos'})")
    fits = err <= WORSE * err[np.arange(S), best][:, None] + 1e-4  # as good as the photo's best match, or nearly
    summary = []
    if problems:
        # the usual fault: from some photo on, every photo shows the slide d places later (d slides not
        # photographed) or earlier (|d| extra photos)
        i0 = next(i for i in range(S) if i >= len(slides) or not fits[i, i])
        for d in sorted({int(best[i0]) - i0, *range(-3, 4)} - {0}, key=abs):
            rest = [i for i in range(i0, S) if 0 <= i + d < len(slides)]
            if rest and np.mean([fits[i, i + d] for i in rest]) > 0.6:
                if d > 0:
                    gone = ", ".join(f"{j} ({describe(slides[j])})" for j in range(i0, i0 + d))
                    summary.append(f"not photographed: slide(s) {gone}; from photo {i0} ({names[i0]}) on, every photo "
                                   f"shows the slide {d} later")
                else:
                    summary.append(f"{-d} photo(s) too many from photo {i0} ({names[i0]}) on (repeated or extra "
                                   "shots): the photos after them show the slides they should")
                break
    return {"pixels": len(use), "problems": summary + problems, "best": best.tolist()}
