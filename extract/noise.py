"""The camera's noise, as the extraction knows it: given by the user, or estimated from the frames themselves.

The solvers stop fitting where a pixel's residual is down to the noise (the discrepancy principle), so they
need the noise's standard deviation at each intensity. A camera's is Poisson-Gaussian,

    var(x) = shot x + read,

(shot noise grows with the intensity ``x``; read noise and quantisation do not). A photograph does not say
what ``shot`` and ``read`` are, and a simulated acquisition must not hand its sensor's settings to the
extractor unasked, so by default they are **estimated from the frames**: every acquisition photographs the
calibration backdrops (black, solid, stripes) twice, with the object and without it (the reference, for the
mask), and a pixel the object does not touch sees the same backdrop both times, so there the two captures
differ by noise alone, ``var(C - C_ref) = 2 var(x)``. Over a sample of the pixels outside the mask, the
squared differences are binned by intensity and each bin's variance taken robustly (the median of the
squares over the chi-square median); a pixel the object does touch (a shadow the mask missed) differs alike
in every frame, which a sign test on its differences finds, and is left out. Non-negative least squares on
the bins gives ``shot`` (the slope) and ``read`` (the intercept); black and white stripes span the
intensities, so both are determined.

A user who knows the camera passes its sensor table, or a single number: the noise's standard deviation,
the same at every intensity.

The backdrops themselves are not exact either: a monitor shows ``2^bits`` codes, so a cosine of Eq. (2)
written as 8-bit codes differs from the pattern values the operators assume by about 0.0017 of full white (rms,
pre-compensated for gamma 2.2). That error is the same in both passes, so the difference above cannot see it,
yet it is a floor no fit should go below: without it a noise-free 16-bit camera left 73% of the sphere's pixels
fitting quantisation up to the most groups the frames allow (low confidence), where the simulator's exact
backdrops left 19%. :func:`backdrop_error` computes it from the display the acquisition records (bits, gamma,
pre-compensation: the user's own slides, not a simulator setting) and the frames' own patterns; a pixel's
frames carry at most ``rho`` times it (a weighted mean of texels' errors, the weights summing to one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import nnls
from scipy.special import bdtr

from envmatte.acquisition import devices
from envmatte.acquisition import plan as plan_mod
from envmatte.errors import AcquisitionError

from .stream import tiles

#: Pixels the estimate reads (each with every calibration frame: tens of thousands of differences).
SAMPLE = 4000
#: Fewest pixels outside the mask (and its margin) the estimate needs.
MIN_BACKGROUND = 200
#: The margin around the mask left out (pixels, and a fraction of the image side; the larger).
MARGIN, MARGIN_FRACTION = 3, 0.05
#: Pattern frames :func:`backdrop_error` reads.
PATTERN_SAMPLE = 8
#: Families whose frames show only black and white (no quantisation error), left out of the error's mean.
BINARY = ("black", "solid", "stripes")


@dataclass(frozen=True)
class NoiseModel:
    """``var(x, rho) = shot x + read + (rho pattern)^2`` (intensities in frame units).

    Attributes
    ----------
    shot, read : float
        Shot-noise slope and intensity-independent variance.
    source : str
        ``'estimated'`` (from the frames), ``'sensor'`` (a sensor table) or ``'given'`` (a standard deviation).
    pixels : int
        Pixels the estimate used (0 unless estimated).
    pattern : float
        The backdrops' own rms error (:func:`backdrop_error`, in units of the monitor's white); a pixel of
        attenuation ``rho`` sees at most ``rho`` times it.
    """

    shot: float
    read: float
    source: str
    pixels: int = 0
    pattern: float = 0.0

    @property
    def silent(self) -> bool:
        """No noise at all (a simulated ideal camera and display): the solvers then fit as closely as they can."""
        return self.shot <= 0 and self.read <= 0 and self.pattern <= 0

    def std(self, x, rho=0.0) -> np.ndarray:
        """The noise's standard deviation at intensity ``x``, for a pixel of attenuation ``rho``."""
        cam = self.shot * np.clip(np.asarray(x, dtype=float), 0.0, None) + self.read
        return np.sqrt(np.clip(cam + (np.asarray(rho, dtype=float) * self.pattern) ** 2, 0.0, None))

    def record(self) -> dict:
        """JSON-able, for the matte's ``meta``."""
        return {"model": "poisson-gaussian", "shot": self.shot, "read": self.read, "source": self.source,
                "pixels": self.pixels, "pattern": self.pattern}

    @classmethod
    def from_sensor(cls, s: dict) -> NoiseModel:
        """The model of a sensor table (``acquisition.devices``): the same ``std`` as ``devices.noise_std``."""
        from envmatte.acquisition.devices import noise_std

        # noise_std is exactly sqrt(shot x + read): read it off at two intensities
        v0, v1 = float(noise_std(0.0, s)) ** 2, float(noise_std(1.0, s)) ** 2
        return cls(shot=v1 - v0, read=v0, source="sensor")


def backdrop_error(manifest: dict, sample: int = PATTERN_SAMPLE) -> float:
    """RMS difference between the light a display shows for the frames' patterns and the pattern values.

    Parameters
    ----------
    manifest : dict
        An acquisition's manifest: its ``display`` (``bits``; ``gamma`` and ``precompensate`` or an import's
        ``precompensated``) and ``frames``. Slides not pre-compensated are linearised by the response ramp,
        which leaves the codes' own rounding: gamma 1 for the error.
    sample : int
        Pattern frames read, spread over the acquisition (black, white and stripe frames have no error).

    Returns
    -------
    float
        0 for an unquantised display (the simulator's default) or no pattern frames.
    """
    # only how the slides were encoded (their bits, the gamma they were pre-compensated for): what a capture
    # records from the user's own `envmatte backdrops` (import writes it), and the simulator alike; never the
    # monitor's measured or simulated behaviour (black level, an uncompensated gamma)
    d = manifest.get("display") or {}
    bits = int(d.get("bits") or 0)
    pattern = [e for e in manifest["frames"] if e["family"] not in BINARY]
    if not bits or not pattern:
        return 0.0
    pre = bool(d.get("precompensate", d.get("precompensated", False)))
    shown = {"gamma": (d.get("gamma") or 1.0) if pre else 1.0, "bits": bits, "black_level": 0.0, "precompensate": pre}
    n = int(manifest["n"])
    sq, count = 0.0, 0
    for j in np.linspace(0, len(pattern) - 1, min(sample, len(pattern))).round().astype(int):
        kind, v = plan_mod.profile(pattern[j], n)
        v = np.asarray(plan_mod.image(pattern[j], n) if kind in ("diag", "anti") else v, dtype=float)
        sq += float(np.sum((devices.show(v, shown) - np.clip(v, 0.0, 1.0)) ** 2))
        count += v.size
    return float(np.sqrt(sq / count))


#: Median of the chi-square distribution with one degree of freedom: median(z^2) = 0.4549 var(z) for Gaussian z.
CHI2_MEDIAN = 0.45493642311957184


def touched(d: np.ndarray, p: float = 1e-3, t: float = 5.0) -> np.ndarray:
    """Pixels whose differences ``d`` ``(P, frames)`` are not zero-mean noise, which is as often positive as
    negative: a sign test (two-sided binomial ``p``) or a t-test (``|mean| / (std / sqrt(frames)) > t``). An
    object the mask missed dims or brightens the frames alike."""
    pos, neg = (d > 0).sum(axis=1), (d < 0).sum(axis=1)
    # bdtr is the binomial CDF (scipy.stats.binom.cdf's own kernel, without the 0.5 s import of scipy.stats)
    sign = 2 * bdtr(np.minimum(pos, neg), pos + neg, 0.5) < p
    mean, std = d.mean(axis=1), d.std(axis=1, ddof=1)
    se = std / np.sqrt(d.shape[1])
    return sign | np.where(se > 0, np.abs(mean) > t * se, mean != 0)


def fit_variance(x: np.ndarray, r2: np.ndarray, bins: int = 32) -> tuple[float, float]:
    """``(shot, read) >= 0`` of ``var = shot x + read`` from squared zero-mean noise ``r2`` at intensities ``x``:
    each intensity bin's variance robustly (``median(r2) / CHI2_MEDIAN``) at its mean ``x``, then non-negative
    least squares weighted by the bins' counts (bins merge where many samples share a level: a black frame)."""
    x, r2 = np.ravel(x), np.ravel(r2)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    if len(edges) < 3:  # one intensity: only the total variance is known
        return 0.0, float(np.median(r2) / CHI2_MEDIAN)
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    xm, vm, cnt = [], [], []
    for j in range(len(edges) - 1):
        sel = which == j
        if sel.sum() >= 10:
            xm.append(x[sel].mean())
            vm.append(np.median(r2[sel]) / CHI2_MEDIAN)
            cnt.append(sel.sum())
    sw = np.sqrt(np.array(cnt, dtype=float))
    coef, _ = nnls(np.stack([np.array(xm), np.ones(len(xm))], axis=1) * sw[:, None], np.array(vm) * sw)
    return float(coef[0]), float(coef[1])


def clipped_fit(x: np.ndarray, d: np.ndarray, z: float = 6.0) -> tuple[float, float, np.ndarray]:
    """:func:`fit_variance` of differences ``d`` ``(P, frames)`` at levels ``x``, refitted once without the
    pixels any of whose differences lie beyond ``z`` of the first fit's ``std``: ``(shot, read, kept)``."""
    shot, read = fit_variance(x, d**2 / 2)
    std = np.sqrt(2 * (shot * np.clip(x, 0, None) + read))  # of a difference of two captures
    keep = ~(np.abs(d) > z * std + 1e-12).any(axis=1)
    if keep.sum() >= MIN_BACKGROUND and not keep.all():
        shot, read = fit_variance(x[keep], d[keep] ** 2 / 2)
    return shot, read, keep


def calibration_pairs(acq) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(frames, reference frames)`` that show the same calibration backdrop.

    Raises
    ------
    AcquisitionError
        Without reference frames, or none matching.
    """
    ref_entries = acq.manifest.get("reference") or []
    if acq.reference is None or not ref_entries:
        msg = (f"{acq.path}: the noise estimate compares the calibration frames with their references (the "
               "backdrops captured without the object), and there are none: pass the camera's noise standard "
               "deviation, a sensor table, or noise_model=None")
        raise AcquisitionError(msg)

    def ident(e):
        return e["family"], e.get("axis"), e.get("level"), bool(e.get("inverse")), e.get("value")

    key = {ident(e): i for i, e in enumerate(ref_entries)}
    pairs = [(i, key[ident(e)]) for i, e in enumerate(acq.entries) if ident(e) in key]
    if not pairs:
        msg = f"{acq.path}: no frame matches a reference frame; the noise cannot be estimated"
        raise AcquisitionError(msg)
    return tuple(np.array(p) for p in zip(*pairs, strict=True))


def estimate_noise(acq, fg: np.ndarray, sample: int = SAMPLE) -> NoiseModel:
    """The Poisson-Gaussian noise of an acquisition, from its calibration frames and their references.

    Parameters
    ----------
    acq : Acquisition
    fg : ndarray of bool, shape (h, w)
        The object mask: the estimate uses up to ``sample`` pixels outside it and a margin around it, read by
        whole chunk-aligned tiles (the tiles with the most such pixels first), each chunk once.

    Raises
    ------
    AcquisitionError
        Without references, or with fewer than ``MIN_BACKGROUND`` pixels outside the mask.
    """
    fi, ri = calibration_pairs(acq)
    # a margin around the mask: the object's shadows, reflections and caustics fall mostly near it
    margin = max(MARGIN, int(round(MARGIN_FRACTION * max(fg.shape))))
    free = ~ndimage.binary_dilation(np.asarray(fg, dtype=bool), iterations=margin)
    if free.sum() < MIN_BACKGROUND:
        msg = (f"{acq.path}: the noise estimate needs at least {MIN_BACKGROUND} pixels away from the object, and "
               f"the mask and a {margin}-pixel margin leave {int(free.sum())}: pass the camera's noise standard "
               "deviation or a sensor table")
        raise AcquisitionError(msg)
    order = sorted(tiles(acq.shape, acq.frames.chunks), key=lambda t: -free[t[0]:t[1], t[2]:t[3]].sum())
    diffs, means, got = [], [], 0
    for y0, y1, x0, x1 in order:
        sel = free[y0:y1, x0:x1]
        if got >= sample or not sel.any():
            break
        a = np.asarray(acq.frames[y0:y1, x0:x1], dtype=float)[sel][..., fi][:sample - got]
        b = np.asarray(acq.reference[y0:y1, x0:x1], dtype=float)[sel][..., ri][:sample - got]
        diffs.append(a - b)
        means.append((a + b) / 2)  # uncorrelated with a - b for equal noise: binning by it selects nothing
        got += len(a)
    d, x = np.concatenate(diffs).reshape(got, -1), np.concatenate(means).reshape(got, -1)
    keep = ~touched(d)
    if keep.sum() < MIN_BACKGROUND:
        msg = (f"{acq.path}: only {int(keep.sum())} of the {got} pixels outside the mask look untouched by the "
               "object (their captures differ systematically): pass the camera's noise standard deviation")
        raise AcquisitionError(msg)
    shot, read, kept = clipped_fit(x[keep], d[keep])
    return NoiseModel(shot, read, "estimated", int(kept.sum()))
