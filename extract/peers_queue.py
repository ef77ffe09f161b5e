"""Peers & Dutre's feedback loop (EGSR 2003): wavelet backdrops shown in order of importance.

The paper emits wavelet patterns "in order of importance", an order "obtained by means of a feedback loop
that takes advantage of the knowledge learned from previously recorded photographs": a priority queue of
candidate wavelets. Here, each round:

1. every recorded wavelet's **importance** is the energy of its photograph: the L2 norm of the responses
   ``r = <T, psi>`` (:func:`extract.peers.responses`) over the object's pixels and the channels, weighted
   by level with the paper's weighting function, Eq. (5) (:func:`level_weights`);
2. the **error tree** gives the candidates: a wavelet not yet recorded becomes one when a parent, a
   recorded wavelet on the cell one level up whose quadrant it lies in, is important (importance above
   ``threshold``), with that parent's importance as its priority (the largest, if several);
3. the top candidates by priority are the next round's backdrops, down to single texels (level
   ``log2(n) - 1``, 2-texel cells), until the plan's image budget is spent or no candidate is left.

The first round (the plan) holds the DC (the solid frame) and its children, the whole monitor's three
wavelets. The paper shows one wavelet at a time; a round here shows ``1 / ROUNDS`` of the budget, the
top of the queue, so a capture takes a few tens of rounds (``simulate.adaptive.MAX_ROUNDS``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from envmatte.acquisition.plan import HAAR_BUDGET, haar_images, make_haar_plan
from envmatte.registry import Parameter

from . import mask as mask_mod
from .params import NOISE_MODEL, check_fraction, check_positive
from .peers import KINDS, QUADRANTS, haar_frames, responses
from .stream import ambient_frames, compute_mask, tiles

#: The parameters of the method's registry entry (``extract.methods``): the queue's three, then the matte's.
PEERS_PARAMETERS = (
    Parameter("budget", HAAR_BUDGET, "images in all, calibration included, at n = 1024 (the seed paper's Table 2); "
              "at another n scaled by log2(n) / 10, at most the whole basis", "capture"),
    Parameter("s", 1.0, "Eq. (5)'s weighting exponent: a level-j wavelet's response weighted by 2^((1 - s) j) "
              "(s = 1: the photograph's own energy; s >= 1 the error-tree property)", "capture"),
    Parameter("threshold", 0.02, "a recorded wavelet is important (its children become candidates) where its "
              "weighted photograph energy (L2 norm over the object's pixels) exceeds this", "capture"),
    Parameter("leaf_threshold", 0.02, "a pixel's transport is rebuilt below a cell only where one of its "
              "coefficients there reaches this", check=check_fraction("leaf_threshold")),
    Parameter("max_boxes", 256, "leaf cells kept per pixel", check=check_positive("max_boxes")),
    NOISE_MODEL)


def peers_plan(n: int, seed: int = 0, budget: int = HAAR_BUDGET, s: float = 1.0, threshold: float = 0.02):
    """The method's plan: :func:`acquisition.plan.make_haar_plan` (``seed`` unused: nothing is random)."""
    return make_haar_plan(n, budget, s, threshold)


#: Rounds the wavelets after the first round are shown in, once the queue holds enough (ours: the paper
#: shows one at a time; below the simulator's MAX_ROUNDS, with room for the rounds the queue is still short).
ROUNDS = 24


def level_weights(levels: np.ndarray, s: float) -> np.ndarray:
    """The weight a ``+-1`` wavelet's response gets at each level: ``2^((1 - s) level)``.

    Notes
    -----
    Eq. (5), the weighting function, weights a level-``j`` wavelet of the orthonormal basis by
    ``w_s(j) = 2^(-s j)`` (our reading: its equation text was not at hand; the author's addendum says
    that with ``s >= 1`` "the amplitude of a wavelet is the same or less for each successive wavelet
    level", the error-tree property). The orthonormal 2-D Haar wavelet has amplitude ``2^j / n``
    (its 1-D filters' DC and Nyquist gains ``sqrt 2``, as the addendum corrects) and the backdrop shows
    ``+-1``, ``n 2^(-j)`` times it, so the weighted response is ``2^((1 - s) j) r / n``; the common
    ``1 / n`` orders nothing and is dropped. ``s = 1``: every level at the same amplitude, the photograph's
    own energy.
    """
    return 2.0 ** ((1.0 - s) * np.asarray(levels, dtype=float))


def importance(acq, waves: dict, fg: np.ndarray, s: float) -> dict:
    """``{wavelet: importance}`` of every recorded wavelet: Eq. (5)'s weight times the L2 norm of its
    responses over the pixels ``fg`` and every channel (read from the frames, tile by tile)."""
    black, solid, b = ambient_frames(acq.entries)
    order = sorted(waves)
    index = [waves[w] for w in order]
    energy = np.zeros(len(order))
    for y0, y1, x0, x1 in tiles(acq.frames.shape, acq.frames.chunks):
        sel = fg[y0:y1, x0:x1]
        if not sel.any():
            continue
        sig = np.asarray(acq.frames[y0:y1, x0:x1], dtype=float)[sel]  # (p, c, frames)
        F, rho = mask_mod.ambient_and_attenuation(sig[..., black], sig[..., solid], b)
        r = responses(sig, F, rho, index)
        energy += np.einsum("pcw,pcw->w", r, r)
    weight = level_weights([w[0] for w in order], s)
    return dict(zip(order, weight * np.sqrt(energy), strict=True))


def children(wavelet: tuple) -> list[tuple]:
    """The error tree's children of ``(level, row, col, kind)``: the three wavelets of each of its cell's
    four quadrants, one level down (their supports nest in its own)."""
    lv, r, c, _ = wavelet
    return [(lv + 1, 2 * r + dr, 2 * c + dc, k) for dr, dc in QUADRANTS for k in KINDS]


def candidates(imp: dict, threshold: float, n: int) -> dict:
    """``{wavelet: priority}``: the wavelets not recorded whose parent is recorded and important (importance
    above ``threshold``), each at its most important parent's importance; none below single texels."""
    finest = int(np.log2(n)) - 1  # cells of 2 texels: their quadrants are single texels
    out = {}
    for w, value in imp.items():
        if value <= threshold or w[0] >= finest:
            continue
        for child in children(w):
            if child not in imp and value > out.get(child, -1.0):
                out[child] = value
    return out


def next_wavelets(cand: dict, count: int) -> list[tuple]:
    """The ``count`` candidates of highest priority (ties: coarser first, then in raster order)."""
    rank = sorted(cand, key=lambda w: (-cand[w], w[0], w[1], w[2], KINDS.index(w[3])))
    return rank[:max(0, count)]


#: The last capture's object mask, and what it was computed from: every round of a capture has the first
#: round's stripes and references, so their mask is the same (recomputed each round, it read every frame
#: again: 10 s of a 256 x 256 capture's 65, cProfile of ``envmatte simulate sphere --method peers``).
#: (One ``(key, mask)`` tuple, replaced whole: captures in threads never read another's half-written entry.)
_MASK: list = [(None, None)]


def _mask(acq) -> np.ndarray:
    """:func:`extract.stream.compute_mask` once per capture: the key is the acquisition's path, when and how
    it was made (its references' modification time, its provenance) and its calibration frames' entries (the
    stripes, black and solid frames and their references), so another acquisition at the same path is not
    given this one's mask."""
    calib = [e for e in acq.entries if e.get("family") in ("stripes", "black", "solid")]
    ref = Path(acq.path) / "reference.zarr"
    # (the references' modification time: a round's rewrite copies them with it, a new acquisition writes
    # them anew)
    made = ref.stat().st_mtime_ns if ref.exists() else None
    key = json.dumps([str(Path(acq.path).resolve()), made, acq.manifest.get("provenance"), calib,
                      acq.manifest.get("reference")], sort_keys=True, default=str)
    last_key, mask = _MASK[0]
    if last_key != key:
        mask = compute_mask(acq)
        _MASK[0] = (key, mask)
    return mask


def refine(acq) -> list[dict]:
    """The next round: the top of the importance queue, as frame entries (empty: the budget is spent, or
    no recorded wavelet is important enough to have a child left)."""
    plan = acq.manifest.get("plan", {})
    n = int(acq.manifest["n"])
    images = int(plan.get("images", haar_images(n)))
    left = images - len(acq.entries)
    if left <= 0:
        return []
    waves = haar_frames(acq.entries)
    fg = _mask(acq)
    imp = importance(acq, waves, fg, float(plan.get("s", 1.0)))
    cand = candidates(imp, float(plan.get("threshold", 0.02)), n)
    first = len(acq.entries) - len(waves) + len(KINDS)  # the calibration and the first round's three
    per_round = max(1, -(-(images - first) // ROUNDS))
    return [{"family": "haar", "level": lv, "row": r, "col": c, "kind": k}
            for lv, r, c, k in next_wavelets(cand, min(left, per_round))]
