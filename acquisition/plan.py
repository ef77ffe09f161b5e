"""The acquisition plan: which backdrop every captured frame shows.

A plan is data: a list of frame entries (plain dicts, written verbatim into
the acquisition manifest) plus the parameters they were drawn from. Names
follow the paper: ``n``, ``k``, ``N``, ``omega`` (frame ids), ``sigma``
(measurement cost ``m / 2n``, Section 5.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import backdrops, phases, seeds


@dataclass(frozen=True)
class Plan:
    """Frames of one acquisition and the parameters behind them."""

    n: int
    k: int
    sigma: float
    N: int
    M: int
    o: int
    f_offset: int
    omega: np.ndarray
    phase_settings: np.ndarray
    seed: int
    frames: list = field(repr=False)

    @property
    def m(self) -> int:
        """Number of frequency frames over both families and all phase settings."""
        return sum(1 for f in self.frames if f["family"] == "frequency")

    def params(self) -> dict:
        return {
            "n": self.n, "k": self.k, "sigma": self.sigma,
            "N": self.N, "M": self.M, "m": self.m, "o": self.o, "f_offset": self.f_offset,
            "omega": self.omega.tolist(), "phase_settings_deg": self.phase_settings.tolist(),
            "seed": self.seed,
        }


def frames_per_family(n: int, k: int, sigma: float) -> int:
    """``M``, frames per family and phase setting, from ``sigma = m / 2n``.

    ``m = 2 * S * M`` with ``S = max(1, k/2)`` phase settings, so
    ``M = round(sigma * n / S)``.
    """
    if not np.isfinite(sigma) or sigma <= 0:
        msg = f"measurement cost sigma must be a positive number, got {sigma!r}"
        raise ValueError(msg)
    return int(round(sigma * n / phases.n_settings(k)))


@lru_cache(maxsize=1024)
def drawn_phase_settings(k: int, seed: int, candidates: int = phases.CANDIDATES) -> tuple[tuple[float, ...], ...]:
    """A plan's phase draw (:func:`phases.draw_phase_settings`, 60 ms) remembered, as tuples no caller can change."""
    drawn = phases.draw_phase_settings(k, np.random.default_rng(seeds.derive(seed, "phases")), candidates=candidates)
    return tuple(tuple(float(v) for v in row) for row in drawn)


def make_plan(n: int, k: int = 2, sigma: float = 0.1, seed: int = 0,
              o: int = backdrops.DEFAULT_O, f_offset: int = backdrops.F_OFFSET,
              phase_settings=None, phase_candidates: int = phases.CANDIDATES, diagonals=()) -> Plan:
    """Plan a complete acquisition: black, solid, stripes, then frequency frames.

    Parameters
    ----------
    n : int
        Monitor resolution (n x n pixels).
    k : int
        Phase regions (1 or even, dividing n).
    sigma : float
        Measurement cost; ``sigma = 1`` captures every frame (``M = N``) at k = 2.
    seed : int
        Seeds the frame ids ``omega`` and the phase settings, each from its own stream
        (:func:`acquisition.seeds.derive`).
    phase_candidates : int
        Valid phase draws among which the best-conditioned is kept
        (:func:`acquisition.phases.draw_phase_settings`; 1 = the paper's plain
        rejection sampling).
    phase_settings : array_like, optional
        Use these instead of drawing them; checked against Section 4.3.3.
    diagonals : sequence of {'diag', 'anti'}
        Also frequency families along the diagonals (line ``r + c``) or anti-diagonals (``r - c + n - 1``):
        Eq. (5) on ``2n`` lines (the ``2n - 1`` of the monitor and one beyond it, so that ``k`` divides
        them), their own period and ``M`` frame ids per phase setting (the paper's future work, Section 6).

    Raises
    ------
    ValueError
        For an impossible ``k`` or ``sigma`` (the message says the valid range).
    """
    backdrops.check_regions(n, k)
    if not 10 <= o <= 15:
        msg = f"period offset o must be in [10, 15] (Section 4.1), got {o}"
        raise ValueError(msg)
    N = backdrops.period(n, k, o, f_offset)
    M = frames_per_family(n, k, sigma)
    S = phases.n_settings(k)
    if M < 1:
        msg = f"sigma={sigma} gives no frames at n={n}, k={k}; use sigma >= {S / (2 * n):.4g}"
        raise ValueError(msg)
    if M > N:
        msg = f"sigma={sigma} asks for M={M} frames per family but the period is N={N}; use sigma <= {S * N / n:.4g}"
        raise ValueError(msg)
    # one stream each, so that a knob of the phase draw (phase_candidates) leaves the frame ids alone
    if phase_settings is None:
        settings = np.array(drawn_phase_settings(k, int(seed), int(phase_candidates)), dtype=float)
    else:
        settings = np.atleast_2d(np.asarray(phase_settings, dtype=float))
        phases.check_phase_settings(settings, k)
    omega_rng = np.random.default_rng(seeds.derive(seed, "omega"))
    omega = np.sort(omega_rng.choice(N, size=M, replace=False)) if M < N else np.arange(N)

    frames = calibration_frames(n)
    for axis in ("row", "col"):
        for q, setting in enumerate(settings):
            frames += [{"family": "frequency", "axis": axis, "k": k, "phase_setting": q,
                        "phases_deg": setting.tolist(), "t": int(t), "N": N, "n": n,
                        "f_offset": f_offset} for t in omega]
    for axis in diagonals:
        if axis not in DIAGONALS:
            msg = f"diagonal families are {DIAGONALS}, got {axis!r}"
            raise ValueError(msg)
        N_d = backdrops.period(2 * n, k, o, f_offset)
        t_d = np.sort(np.random.default_rng(seeds.derive(seed, "omega", axis)).choice(N_d, size=min(M, N_d),
                                                                                          replace=False))
        for q, setting in enumerate(settings):
            frames += [{"family": "frequency", "axis": axis, "k": k, "phase_setting": q,
                        "phases_deg": setting.tolist(), "t": int(t), "N": N_d, "n": 2 * n,
                        "f_offset": f_offset} for t in t_d]
    return Plan(n=n, k=k, sigma=float(2 * S * M / (2 * n)),
                N=N, M=M, o=o, f_offset=f_offset, omega=omega, phase_settings=settings,
                seed=seed, frames=frames)


#: Axes of the diagonal frequency families: lines ``r + c`` and ``r - c + n - 1``.
DIAGONALS = ("diag", "anti")


def calibration_frames(n: int) -> list[dict]:
    """What every method captures first: black (``F``), solid (``rho``) and the stripes for the mask (Section 3)."""
    frames = [{"family": "black"}, {"family": "solid", "value": 1.0}]
    levels = backdrops.stripe_levels(n)
    for axis in ("row", "col"):
        frames += [{"family": "stripes", "axis": axis, "level": lv, "levels": levels}
                   for lv in range(1, levels + 1)]
    return frames


@dataclass(frozen=True)
class PatternPlan:
    """A method's plan other than the paper's: the calibration frames, then its own pattern frames.

    Attributes
    ----------
    frames : list of dict
        Every frame entry, in capture order.
    family : str
        The family of the method's own patterns (the ones its image count counts, as Table 2 does).
    settings : dict
        The parameters the patterns were made from, recorded in the manifest's ``plan``.
    """

    frames: list = field(repr=False)
    family: str
    settings: dict

    @property
    def m(self) -> int:
        """The method's own pattern images."""
        return sum(1 for f in self.frames if f["family"] == self.family)

    def params(self) -> dict:
        return {**self.settings, "m": self.m}


def make_stripe_plan(n: int, inverse: bool = False) -> PatternPlan:
    """The calibration frames, then (``inverse``) every stripe backdrop again with black and white swapped."""
    frames = calibration_frames(n)
    if inverse:
        frames += [dict(e, inverse=True) for e in frames if e["family"] == "stripes"]
    return PatternPlan(frames, "stripes", {"n": n, "levels": backdrops.stripe_levels(n), "inverse": inverse})


#: Peers & Dutre's images at the seed paper's ``n = HAAR_BUDGET_N = 1024`` (Qian et al., Table 2: "Wavelet [13]").
HAAR_BUDGET, HAAR_BUDGET_N = 2400, 1024


def haar_images(n: int, budget: int = HAAR_BUDGET) -> int:
    """Images in all (calibration included) a Haar capture at ``n`` may take: ``budget`` at ``n = 1024``.

    At another ``n`` the budget scales with the depth of the wavelet tree, ``budget log2(n) / 10``: a pixel's
    light is found by one cell per level, ``log2 n`` levels (ours; the paper states one count). It never
    exceeds the calibration and the whole basis (``n^2 - 1`` wavelets, the solid frame being the DC).
    """
    levels = int(np.log2(n))
    scaled = int(round(budget * levels / np.log2(HAAR_BUDGET_N)))
    return min(scaled, len(calibration_frames(n)) + n * n - 1)


def make_haar_plan(n: int, budget: int = HAAR_BUDGET, s: float = 1.0, threshold: float = 0.02) -> PatternPlan:
    """Calibration frames, then the whole monitor's three Haar wavelets (level 0): Peers & Dutre's first round,
    the rest from the importance queue (``extract.peers_queue``). Records ``budget``, the images it allows
    at this ``n`` (``images``), Eq. (5)'s ``s`` and ``threshold`` in the manifest's ``plan`` for ``refine``.

    Raises
    ------
    ValueError
        If ``n`` is not a power of two, ``s`` or ``threshold`` is negative, or the budget leaves no room
        for the first round.
    """
    if n & (n - 1) or n < 2:
        msg = f"Haar wavelet backdrops need n a power of two, got n = {n}"
        raise ValueError(msg)
    frames = calibration_frames(n) + [{"family": "haar", "level": 0, "row": 0, "col": 0, "kind": k}
                                      for k in backdrops.HAAR_KINDS]
    for name, v in (("s", s), ("threshold", threshold)):
        if not np.isfinite(v) or v < 0:
            msg = f"{name} must be a finite number >= 0, got {v!r}"
            raise ValueError(msg)
    if int(budget) != budget or haar_images(n, int(budget)) < len(frames):
        msg = (f"budget must be an integer that leaves room for the first round's {len(frames)} images at n = {n} "
               f"(scaled by log2(n) / 10), got {budget!r}")
        raise ValueError(msg)
    return PatternPlan(frames, "haar", {"n": n, "budget": int(budget), "images": haar_images(n, int(budget)),
                                        "s": float(s), "threshold": float(threshold)})


def make_sweep_plan(n: int, angles=backdrops.CHUANG_SWEEPS, width: float = 4.0, step: float = 2.0) -> PatternPlan:
    """Calibration frames, then for each angle a Gaussian stripe of std ``width`` stepped by ``step`` texels
    from ``3 width`` before the monitor's first texel to ``3 width`` past its last.

    The defaults are Chuang et al.'s three sweeps (:data:`acquisition.backdrops.CHUANG_SWEEPS`) at a step that
    puts Table 2's ~1800 stripes at ``n = 1024``: 524 + 524 positions along the rows and the columns
    (``(1023 + 6 width) / step + 1``), 736 along the diagonal (its span is ``sqrt 2`` longer), 1784 in all.
    Until issue 30 they were four sweeps (both diagonals) at a step of 1.5: 3360 stripes.
    """
    if step <= 0:
        msg = f"sweep step must be > 0 texels, got {step}"
        raise ValueError(msg)
    frames = calibration_frames(n)
    for angle in angles:
        backdrops.gaussian_stripe(n, int(angle), 0.0, width)  # checks the angle and width
        lo, hi = backdrops.sweep_range(n, int(angle))
        positions = np.arange(lo - 3 * width, hi + 3 * width + 1e-9, step)
        frames += [{"family": "sweep", "angle": int(angle), "position": round(float(s), 6), "width": float(width)}
                   for s in positions]
    return PatternPlan(frames, "sweep", {"n": n, "angles": [int(a) for a in angles], "width": float(width),
                                         "step": float(step)})


def make_natural_plan(n: int, images: int = 42, seed: int = 0) -> PatternPlan:
    """Calibration frames, then ``images`` natural backdrops of the seeded family
    (:func:`acquisition.backdrops.natural_image`): Wexler et al.'s several natural backgrounds."""
    if int(images) != images or images < 1:
        msg = f"images must be a positive integer, got {images!r}"
        raise ValueError(msg)
    frames = calibration_frames(n) + [{"family": "natural", "seed": int(seed), "t": t} for t in range(int(images))]
    return PatternPlan(frames, "natural", {"n": n, "images": int(images), "seed": int(seed)})


def make_ramp_plan(n: int) -> PatternPlan:
    """Calibration frames, then Chuang et al.'s single colour backdrop (:func:`acquisition.backdrops.colour_ramp`)."""
    return PatternPlan(calibration_frames(n) + [{"family": "ramp"}], "ramp", {"n": n})


def make_block_plan(n: int, coarse: int = 16, fine: int = 8, coarse_images: int = 40, fine_images: int = 300,
                    seed: int = 0) -> PatternPlan:
    """Calibration frames, then random on/off patterns over a ``coarse x coarse`` block grid and over its
    ``coarse * fine`` refinement (each coarse block split into ``fine x fine``).

    Raises
    ------
    ValueError
        If the fine grid does not tile the monitor, or an image count is not positive.
    """
    for name, v in (("coarse", coarse), ("fine", fine), ("coarse_images", coarse_images),
                    ("fine_images", fine_images)):
        if int(v) != v or v < 1:
            msg = f"{name} must be a positive integer, got {v!r}"
            raise ValueError(msg)
    backdrops.check_blocks(n, coarse * fine)
    frames = calibration_frames(n)
    for level, G, M in (("coarse", coarse, coarse_images), ("fine", coarse * fine, fine_images)):
        frames += [{"family": "blocks", "level": level, "blocks": G, "seed": seed, "t": t} for t in range(M)]
    return PatternPlan(frames, "blocks", {"n": n, "coarse": coarse, "fine": fine, "coarse_images": coarse_images,
                                          "fine_images": fine_images, "seed": seed})


def profile(entry: dict, n: int):
    """A frame's backdrop as ``(kind, values)`` for composing it from a transport.

    Returns ``('const', b)``, ``('row', v)``/``('col', v)`` with ``v`` of shape
    ``(n,)`` for separable backdrops, ``('diag', v)``/``('anti', v)`` with ``v``
    ``(2n - 1,)`` for patterns constant along diagonals ``r + c`` / anti-diagonals
    ``r - c + n - 1``, ``('blocks', V)`` with ``V`` ``(G, G)`` for a block
    pattern, ``('image', B)`` with ``B`` ``(n, n)``, or ``('colour', B)`` with ``B`` ``(n, n, 3)`` (one image
    per display primary; each camera channel sees its mix of them).
    """
    fam = entry["family"]
    if fam == "black":
        return "const", 0.0
    if fam == "solid":
        return "const", float(entry.get("value", 1.0))
    if fam == "stripes":
        v = backdrops.stripe_profile(n, entry["level"], entry.get("levels"))
        return entry["axis"], 1.0 - v if entry.get("inverse") else v
    if fam == "frequency":
        lines = int(entry.get("n", n)) if entry["axis"] in DIAGONALS else n  # 2n lines, the last off the monitor
        table = backdrops.frequency_table(lines, entry["k"], entry["phases_deg"], [entry["t"]],
                                          entry["N"], entry.get("f_offset", backdrops.F_OFFSET))
        return entry["axis"], table[:2 * n - 1, 0] if entry["axis"] in DIAGONALS else table[:, 0]
    if fam == "blocks":
        return "blocks", backdrops.random_blocks(int(entry["blocks"]), int(entry["seed"]), int(entry["t"]))
    if fam == "haar":
        return "blocks", backdrops.haar_wavelet(int(entry["level"]), int(entry["row"]), int(entry["col"]),
                                                entry["kind"])
    if fam == "sweep":
        return backdrops.gaussian_stripe(n, int(entry["angle"]), float(entry["position"]), float(entry["width"]))
    if fam == "checkerboard":
        return "image", backdrops.checkerboard(n, entry["size"], entry.get("offset", 0))
    if fam == "ramp":
        return "colour", backdrops.colour_ramp(n)
    if fam == "natural":
        return "image", backdrops.natural_image(n, int(entry["seed"]), int(entry["t"]))
    msg = f"unknown backdrop family {fam!r} in frame entry {entry}"
    raise ValueError(msg)


def image(entry: dict, n: int) -> np.ndarray:
    """A frame's backdrop as a full ``(n, n)`` image (``(n, n, 3)`` primaries for a colour backdrop)."""
    kind, v = profile(entry, n)
    if kind == "const":
        return backdrops.solid(n, v)
    if kind in ("image", "colour"):
        return v
    if kind == "blocks":
        return backdrops.expand_blocks(v, n)
    if kind in ("diag", "anti"):
        r, c = np.indices((n, n))
        return np.asarray(v)[r + c if kind == "diag" else r - c + n - 1]
    return backdrops.expand(v, kind)
