"""Photographs held as their codes, linearised a tile or a few pixels at a time (memory: the codes, not floats).

A capture of a few thousand photographs of a megapixel camera is gigabytes as 8-bit codes and four times that
as float32; nothing in ``import`` needs all of it as floats at once.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from . import response

#: Rows of pixels linearised at a time.
TILE = 32
#: Rows read beyond a tile for shifting it (besides the shift itself): a cubic spline's prefilter decays as
#: 0.27^k, so 8 rows leave 3e-5 of it.
HALO = 8


class Linear:
    """``codes`` ``(h, w, c, S)`` of ``bits`` bits, read through the camera's ``gamma`` less a dark frame.

    :meth:`shifted` gives them moved back by each photo's camera offset (:mod:`capture.register`), and
    :meth:`normalised` in the acquisition's units: each photo divided by its exposure gain and each pixel by
    its white (:mod:`capture.units`).
    """

    def __init__(self, codes: np.ndarray, bits: int, gamma, dark: np.ndarray | None = None, gains=None, white=None,
                 offsets=None):
        self.codes, self.bits, self.gamma = codes, bits, gamma
        self.dark = None if dark is None else np.asarray(dark, np.float32)  # (h, w, c), already linear
        self.gains = None if gains is None else np.asarray(gains, np.float32)  # (S,)
        self.white = None if white is None else np.asarray(white, np.float32)  # (h, w)
        self.offsets = None if offsets is None else np.asarray(offsets, np.float64)  # (S, 2): (dy, dx) px
        self.shape = codes.shape

    def normalised(self, gains=None, white=None) -> Linear:
        """The same photos divided by ``gains`` ``(S,)`` per photo and ``white`` ``(h, w)`` per pixel."""
        return Linear(self.codes, self.bits, self.gamma, self.dark, gains, white, self.offsets)

    def shifted(self, offsets) -> Linear:
        """The same photos, each moved back by its camera offset ``(dy, dx)`` (``(S, 2)``: photo ``j`` recorded
        ``I(p - s_j)``, so ``x_j(p + s_j)`` is read; a cubic spline between the pixels)."""
        return Linear(self.codes, self.bits, self.gamma, self.dark, self.gains, self.white, offsets)

    def _read(self, y0: int, y1: int, slides) -> np.ndarray:
        if self.offsets is None:
            x = response.linearise(self.codes[y0:y1][..., slides], self.bits, self.gamma)
            if self.dark is not None:
                x -= self.dark[y0:y1, :, :, None]
            return x
        idx = np.arange(self.shape[3])[slides]
        off = self.offsets[idx]
        h = self.shape[0]
        a, b = (max(0, y0 - int(np.ceil(np.abs(off[:, 0]).max())) - HALO),
                min(h, y1 + int(np.ceil(np.abs(off[:, 0]).max())) + HALO))
        x = response.linearise(self.codes[a:b][..., idx], self.bits, self.gamma)
        if self.dark is not None:
            x -= self.dark[a:b, :, :, None]
        for k, (dy, dx) in enumerate(off):
            if dy or dx:
                # each channel a 2-D image: a spline over the channel axis too, at no move along it, gives the
                # same numbers at four times the taps (and its prefilter): 15 times the time at one channel
                for c in range(x.shape[2]):
                    x[:, :, c, k] = ndimage.shift(x[:, :, c, k], (-dy, -dx), order=3, mode="nearest")
        return x[y0 - a:y1 - a]

    def rows(self, y0: int, y1: int, slides=slice(None)) -> np.ndarray:
        """Linear intensities of rows ``y0:y1`` (float32, ``(y1 - y0, w, c, S')``)."""
        x = self._read(y0, y1, slides)
        if self.gains is not None:
            x /= self.gains[slides]
        if self.white is not None:
            x /= self.white[y0:y1, :, None, None]
        return x

    def pixels(self, flat: np.ndarray) -> np.ndarray:
        """Linear intensities of pixels ``flat`` (``y * w + x``), ``(P, c, S)``."""
        h, w = self.shape[:2]
        flat = np.asarray(flat)
        if self.offsets is not None:
            # a shift needs the pixels' neighbours: read the tiles they lie in
            x = np.empty((len(flat), *self.shape[2:]), np.float32)
            y = flat // w
            for y0 in np.unique(y // TILE) * TILE:
                at = np.flatnonzero((y >= y0) & (y < y0 + TILE))
                t = self._read(y0, min(h, y0 + TILE), slice(None))
                x[at] = t.reshape(-1, *self.shape[2:])[flat[at] - y0 * w]
        else:
            c = self.codes.reshape(h * w, *self.shape[2:])[flat]
            x = response.linearise(c, self.bits, self.gamma)
            if self.dark is not None:
                x -= self.dark.reshape(h * w, -1)[flat][..., None]
        if self.gains is not None:
            x /= self.gains
        if self.white is not None:
            x /= self.white.reshape(-1)[flat][:, None, None]
        return x

    def tiles(self, slides=slice(None)):
        for y0 in range(0, self.shape[0], TILE):
            y1 = min(self.shape[0], y0 + TILE)
            yield y0, y1, self.rows(y0, y1, slides)

    def clipped(self, level: float) -> np.ndarray:
        """Per pixel ``(h, w)``: a code at ``level`` of full scale or above in any channel and photo."""
        top = np.ceil(level * ((1 << self.bits) - 1))
        out = np.zeros(self.shape[:2], bool)
        for y0 in range(0, self.shape[0], TILE):
            out[y0:y0 + TILE] = (self.codes[y0:y0 + TILE] >= top).any(axis=(2, 3))
        return out

    def span(self) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel, the channels' mean at its darkest and brightest photo (``(h w,)`` each)."""
        lo, hi = [], []
        for _, _, x in self.tiles():
            m = x.mean(axis=2)
            lo.append(m.min(axis=-1).ravel())
            hi.append(m.max(axis=-1).ravel())
        return np.concatenate(lo), np.concatenate(hi)
