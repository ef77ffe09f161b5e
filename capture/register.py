"""Camera shake: each photo's offset, measured to a fraction of a pixel, and a bumped tripod named.

A camera that moves by ``s_j`` between photos records ``x_j(p) = I_j(p - s_j)``.
The pixels that see the monitor directly (the background) see it through one
projective map ``H`` from the camera to the monitor (a plane through a
pinhole), fitted here to the decoded stripe cells of :mod:`capture.order`
(RANSAC: the pixels that see the monitor through the object are its outliers).
Each slide is known, so each photo's background is predicted at any offset:
its emission sampled at ``H(p - s)``, blurred by what the lens and the pixel's
footprint spread (one Gaussian of ``sigma`` camera pixels, fitted to the
photos), scaled by the share of contrast the photo keeps (``alpha + beta B``).
The offset is the least squares fit of that prediction (:mod:`capture.shift`).
A photo whose background shows nothing that moves (a solid slide, or detail
the lens averages away or the camera aliases) has no offset of its own; the
solid photos are registered among themselves instead on what the object shows
(:func:`capture.shift.image_offset`), and tied to the others through the
average of the photos of fine detail (:mod:`capture.checked`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, optimize
from skimage.measure import ransac
from skimage.transform import ProjectiveTransform

from envmatte.acquisition import plan as plan_mod

from .shift import GRID, GRID_SPAN, affine_fit, affine_residuals, fit_shift, image_model, image_offset

#: Least share of the fitted pixels RANSAC must find on one plane for the background to be used.
MIN_INLIERS = 0.2
#: A photo's offset is measured when its prediction's contrast over the background (std, 0-1 scale) is at least
#: this and the lens keeps at least a quarter of it.
MIN_CONTRAST = 0.05
MIN_BETA = 0.25
#: ... and when at most FINE_SHARE of its slide's variance lies at periods under MIN_PERIOD camera pixels:
#: finer detail aliases, and its offset would rest on the pixels' exact footprint.
MIN_PERIOD = 2.0
FINE_SHARE = 0.1
#: A photo's offset along an axis is measured only where at least MIN_INFORMATIVE pixels change by more than
#: INFORMATIVE (of the 0-1 scale) when the camera moves half a pixel along it.
INFORMATIVE = 0.05
MIN_INFORMATIVE = 20
#: Points per texel at which a profile's squares of light are blurred (1-D slides).
SUB = 8
#: Blocks across the monitor, and how uniform (std of the block means) a slide must be over them, for its
#: photo to join the average that ties the solid photos' frame to the pattern photos'.
BLOCKS = 16
TIE_UNIFORM = 0.1
#: The tie's standard error may reach this (px): it averages photos whose own offsets are not measured, so it
#: is no surer than their mean shake anyway.
TIE_SURE = 0.05
#: Fewest photos averaged for the tie.
TIE_MIN = 6
#: Solid photos this dim (share of white) are not registered: their image is mostly noise.
SOLID_MIN = 0.2


def homography(yx: np.ndarray, r: np.ndarray, c: np.ndarray, n: int, cells: dict):
    """The camera-to-monitor projective map of the background, from decoded cells; ``(H, inliers)``.

    ``yx`` ``(P, 2)`` pixel centres, ``r``, ``c`` their decoded row and column cells, ``cells`` ``{axis:
    cells across}``. Monitor coordinates in texels (a line ``i`` covers ``[i, i + 1)``). None when fewer than
    :data:`MIN_INLIERS` of the pixels lie on one plane.
    """
    size = {a: n / cells[a] for a in ("row", "col")}
    dst = np.column_stack([(c + 0.5) * size["col"], (r + 0.5) * size["row"]])
    src = yx[:, ::-1].astype(np.float64)
    if len(src) < 8:
        return None
    rng = np.random.default_rng(0)
    H, inl = ransac((src, dst), ProjectiveTransform, min_samples=4, residual_threshold=max(size.values()),
                    max_trials=200, rng=rng)
    if H is None or inl is None or inl.mean() < MIN_INLIERS:
        return None
    H = ProjectiveTransform.from_estimate(src[inl], dst[inl])  # over every inlier: the cells' quantisation averages out
    return (H, inl) if H else None


def pass_offset(H, m, H_ref, m_ref, yx: np.ndarray):
    """The camera's move ``s`` ``(dy, dx)`` from one pass's frame to another's, or None when it cannot be fitted.

    A pass whose photos were moved back about their median offset ``m`` sees the monitor through
    ``p -> H(p - m)``; the move is the ``s`` with ``H_ref(p - m_ref) = H(p - m - s)`` over the second pass's
    background pixels ``yx`` (least squares, in texels).
    """
    if len(yx) < 8:
        return None
    target = H_ref((yx - m_ref)[:, ::-1].astype(np.float64))

    def resid(s):
        return (H((yx - m - s)[:, ::-1].astype(np.float64)) - target).ravel()

    fit = optimize.least_squares(resid, np.zeros(2), x_scale=0.1)
    return fit.x if fit.success and np.all(np.abs(fit.x) < 20) else None


def _jacobian(H, yx: np.ndarray) -> np.ndarray:
    """The median ``d(u, v) / d(y, x)`` of the camera-to-monitor map (texels per pixel), ``[[du/dy, du/dx],
    [dv/dy, dv/dx]]``."""
    p = H(yx[:, ::-1].astype(np.float64))
    dy = H(yx[:, ::-1] + [0.0, 1.0]) - p
    dx = H(yx[:, ::-1] + [1.0, 0.0]) - p
    return np.array([[np.median(dy[:, 0]), np.median(dx[:, 0])], [np.median(dy[:, 1]), np.median(dx[:, 1])]])


def _project(M: np.ndarray, yx: np.ndarray) -> np.ndarray:
    """``(u, v)`` of camera positions ``yx`` ``(P, 2)`` through the projective map ``M`` (3 x 3, acting on ``(x,
    y, 1)``): what ``ProjectiveTransform(M)(yx[:, ::-1])`` gives, without its overhead (the fits ask for it
    tens of thousands of times per photo sequence)."""
    x, y = yx[:, 1], yx[:, 0]
    w = M[2, 0] * x + M[2, 1] * y + M[2, 2]
    return np.column_stack([(M[0, 0] * x + M[0, 1] * y + M[0, 2]) / w, (M[1, 0] * x + M[1, 1] * y + M[1, 2]) / w])


class Predictor:
    """Each slide's emission on the background at camera positions, through ``H`` and a Gaussian blur.

    ``gamma``: the display's response (1 when pre-compensated). The blur ``sigma`` is in camera pixels (the
    lens), to which the pixel's footprint (a box of one pixel: variance 1/12) is added, and converted to
    texels along each monitor axis.
    """

    def __init__(self, slides: list[dict], n: int, H, yx: np.ndarray, gamma: float = 1.0):
        self.slides, self.n, self.H, self.gamma = slides, n, H, gamma
        J = _jacobian(H, yx)
        self.scale = (float(np.hypot(*J[0])), float(np.hypot(*J[1])))  # texels per pixel along u and v
        self._J = np.abs(J)
        self._cache: dict = {}

    def _emission(self, j: int):
        # (a profile is kept; a full image is made again when asked: a plan of many images would not fit)
        if ("e", j) in self._cache:
            return self._cache["e", j]
        got = self._emit(j)
        self._cache["kind", j] = got[0]
        if got[0] != "image":
            self._cache["e", j] = got
        return got

    def _kind(self, j: int) -> str:
        return self._cache["kind", j] if ("kind", j) in self._cache else self._emission(j)[0]

    def _emit(self, j: int):
        s = self.slides[j]
        if s["role"] == "response":
            return "const", float(s["level"]) ** self.gamma
        kind, v = plan_mod.profile(s["entry"], self.n)
        if kind == "const":
            return "const", float(v) ** self.gamma
        if kind in ("row", "col"):
            return kind, np.asarray(v, float) ** self.gamma
        img = np.asarray(plan_mod.image(s["entry"], self.n), float) ** self.gamma
        return "image", img.mean(axis=-1) if img.ndim == 3 else img

    def varies(self, j: int) -> bool:
        return self._kind(j) != "const"

    def fine_share(self, j: int) -> float:
        """The share of a row or column slide's variance at periods under :data:`MIN_PERIOD` camera pixels
        (0 for others): detail the camera aliases, whose offset would rest on the pixels' exact footprint."""
        kind, e = self._emission(j)
        if kind not in ("row", "col"):
            return 0.0
        power = np.abs(np.fft.rfft(e - e.mean())) ** 2
        period = self.n / np.maximum(np.arange(len(power)), 1) / self.scale[1 if kind == "row" else 0]
        return float(power[period < MIN_PERIOD].sum() / max(power.sum(), 1e-300))

    def axes(self, j: int) -> tuple[int, ...]:
        """The camera axes (0: y, 1: x) along which slide ``j``'s background moves when the camera does: both
        for a pattern, the one its varying monitor axis runs along most for a profile of rows or columns (a
        shift along its lines changes nothing)."""
        kind = self._kind(j)
        if kind == "const":
            return ()
        if kind in ("row", "col"):
            return (int(np.argmax(self._J[1 if kind == "row" else 0])),)
        return (0, 1)

    def __call__(self, j: int, yx: np.ndarray, sigma: float) -> np.ndarray:
        """Slide ``j``'s blurred emission seen at camera positions ``yx`` ``(P, 2)`` (fractional pixels)."""
        kind = self._kind(j)
        if kind == "const":
            return np.full(len(yx), self._emission(j)[1])
        uv = _project(self.H.params, np.asarray(yx, np.float64)) - 0.5  # texel centres at integers
        sd = np.sqrt(sigma**2 + 1.0 / 12.0)
        key = round(sigma, 4)
        # (each slide's latest blur only: the fits ask one blur many times, the blur's own fit many blurs once)
        if self._cache.get(("blur", j), (None,))[0] != key:
            e = self._emission(j)[1]
            if kind in ("row", "col"):
                # the monitor shows each texel as a square of constant light: its profile at SUB points per
                # texel, then blurred (in those points)
                b = ndimage.gaussian_filter1d(np.repeat(e, SUB), sd * self.scale[1 if kind == "row" else 0] * SUB,
                                              mode="nearest")
            else:
                b = ndimage.gaussian_filter(e, (sd * self.scale[1], sd * self.scale[0]), mode="nearest")
            self._cache["blur", j] = (key, b)
        b = self._cache["blur", j][1]
        if kind in ("row", "col"):
            axis = 1 if kind == "row" else 0
            return np.interp((uv[:, axis] + 0.5) * SUB - 0.5, np.arange(self.n * SUB), b)
        return ndimage.map_coordinates(b, [uv[:, 1], uv[:, 0]], order=1, mode="nearest")


def refine(pred: Predictor, z: np.ndarray, yx: np.ndarray, offsets: dict[int, np.ndarray], sigma: float):
    """The camera-to-monitor map refitted to the photos themselves, each at its offset (``offsets``: photo ->
    ``(dy, dx)``, NaN taken as 0): the stripes' cells place the map to a fraction of a cell only, and a map
    slightly off shifts each slide's prediction by an amount that depends on its frequency. Sets ``pred.H``.
    """
    H0 = pred.H.params.copy()
    photos = list(offsets)
    moves = {j: np.nan_to_num(np.asarray(offsets[j], float)) for j in photos}

    def resid(q):
        M = H0.copy()
        M.ravel()[:8] = q
        pred.H = ProjectiveTransform(M)
        return np.concatenate([affine_residuals(z[:, j], pred(j, yx - moves[j], sigma))[2] for j in photos])

    scale = np.abs(H0.ravel()[:8]) * 1e-3 + 1e-9
    fit = optimize.least_squares(resid, H0.ravel()[:8], x_scale=scale, diff_step=1e-6)
    M = H0.copy()
    M.ravel()[:8] = fit.x
    pred.H = ProjectiveTransform(M)


def fit_blur(pred: Predictor, z: np.ndarray, yx: np.ndarray, photos: list[int], offsets=None) -> float:
    """The lens blur (camera pixels) under which the slides best predict photos ``photos``: at their
    ``offsets`` (``(S, 2)``, NaN taken as 0) jointly, or without offsets the median of each photo's own."""
    moves = {j: np.zeros(2) if offsets is None else np.nan_to_num(offsets[j]) for j in photos}

    def best(group):
        def cost(sigma):
            return sum(affine_fit(z[:, j], pred(j, yx - moves[j], sigma))[2] for j in group)

        return float(optimize.minimize_scalar(cost, bounds=(0.0, 3.0), method="bounded",
                                              options={"xatol": 0.02}).x)

    if offsets is not None:
        return best(photos)
    # each photo's own, and their median: a photo the camera has moved away from (a bump) fits a wider blur
    return float(np.median([best([j]) for j in photos]))


def fit_offset(pred: Predictor, j: int, z: np.ndarray, yx: np.ndarray, sigma: float):
    """Photo ``j``'s offset ``(dy, dx)`` from its background ``z`` ``(P,)`` (:func:`fit_shift`, NaN along an
    axis it does not show: :meth:`Predictor.axes`); None when nothing there moves or the offset is unsure."""
    axes = pred.axes(j)
    if not axes or pred.fine_share(j) > FINE_SHARE:
        return None
    b0 = pred(j, yx, sigma)
    if b0.std() < MIN_CONTRAST or affine_fit(z, b0)[1] < MIN_BETA:
        return None
    # pixels whose prediction a quarter-pixel move changes: the stripes' edges, say, are not among the decoded
    # pixels (they read neither black nor white), and flat pixels alone place nothing
    for ax in axes:
        e = np.zeros(2)
        e[ax] = GRID
        if (np.abs(pred(j, yx - e, sigma) - pred(j, yx + e, sigma)) > INFORMATIVE).sum() < MIN_INFORMATIVE:
            return None
    return fit_shift(lambda p: pred(j, p, sigma), z, yx, axes, grid=GRID_SPAN)


def level(slide: dict) -> float:
    """A solid slide's level (the ramp's, the white's value, the black's 0); 0 for any other."""
    if slide["role"] == "response":
        return float(slide["level"])
    e = slide["entry"]
    return float(e.get("value", 1.0)) if e["family"] == "solid" else 0.0


def solid_offsets(lin, solid, pattern, known, slides, n):
    """The solid photos' offsets, in the pattern photos' frame where it can be found; ``(offsets, tie)``.

    Their background is uniform, so they are registered on what the object shows, each (divided by its level)
    against their median (:func:`image_offset`, two rounds). The pattern photos whose slides are
    uniform over blocks of 1/16 of the monitor (within :data:`TIE_UNIFORM`), moved back by what is known of
    their offsets (``known``: filled in as :func:`capture.checked._filled` does), average to the object in
    front of a uniform grey: it shows the
    object as a solid slide does, and its offset from the solid photos' median ties the two frames (``tie``,
    or None: then no solid photo's offset is used). Most such slides are fine detail whose own offsets are not
    measured, so the tie is no surer than
    their mean shake (about the shake over the square root of their number).
    """
    out = np.full((len(solid), 2), np.nan)
    if len(solid) < 2:
        return out, None
    h = lin.shape[0]
    imgs = [lin.rows(0, h, [j])[..., 0].mean(axis=-1) / level(slides[j]) for j in solid]
    rel = np.zeros((len(solid), 2))
    for rnd in range(2):
        ref = np.median([ndimage.shift(im, -o, order=3, mode="nearest") for im, o in zip(imgs, rel, strict=True)],
                        axis=0)
        model = image_model(ref)
        got = [image_offset(ref, im, model=model) for im in imgs]
        ok = np.array([g is not None for g in got])
        if not ok.any():
            return out, None
        rel = np.array([g if g is not None else [0.0, 0.0] for g in got])
        if rnd == 0:  # (the last round's offsets stay against its ``ref``, which the tie is measured against)
            rel[ok] -= np.median(rel[ok], axis=0)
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
    # without a tie the solid photos' offsets are in a frame of their own: none is used (each keeps the median
    # of its side, as a photo that shows nothing of its offset)
    if len(use) < TIE_MIN or np.std(np.mean(blocks, axis=0)) > TIE_UNIFORM / 2:
        return out, None
    avg = np.mean([ndimage.shift(lin.rows(0, h, [j])[..., 0].mean(axis=-1), -known[j], order=3, mode="nearest")
                   for j in use], axis=0)
    tie = image_offset(ref, avg, sure=TIE_SURE, model=model)
    if tie is None:
        return out, None
    out[ok] = rel[ok] - tie
    return out, [round(float(v), 4) for v in tie]
