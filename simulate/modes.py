"""The two rendering modes behind one interface: ``write(entries, out)``.

- ``transport``: trace the light transport once per wavelength bin, then
  compose every frame as ``F + T B`` (:mod:`simulate.compose`), pixel tile by
  pixel tile, so thousands of frames never sit in memory at once.
- ``direct``: Mitsuba's path integrator renders every frame, the backdrop
  bitmap swapped with ``mi.traverse`` + ``params.update()``. The reference.

``out`` is any array-like of shape ``(height, width, channels, frames)``
supporting slice assignment (a zarr array, or numpy).
"""

from __future__ import annotations

import numpy as np

from . import compose, mitsuba_scene, seeds, transport
from . import plan as plan_mod
from .backend import mitsuba
from .registry import lookup

#: Pixel rows composed at once in transport mode (matches the zarr chunking).
TILE = 32
#: Frames buffered before a write in direct mode.
FRAME_BLOCK = 64


def channel_weights(scene) -> list[dict[float, float]]:
    """For each channel, ``{wavelength: weight}`` with weights summing to 1."""
    out = []
    for c in scene.channels:
        total = float(sum(c["weights"]))
        w = {}
        for wl, wt in zip(c["wavelengths"], c["weights"], strict=True):
            w[float(wl)] = w.get(float(wl), 0.0) + wt / total
        out.append(w)
    return out


def trace_channels(scene, with_objects: bool = True, seed: int | None = None, spp: int | None = None,
                   progress=None) -> list[transport.Transport]:
    """Transport of every channel: the weighted sum of its wavelength bins' transports."""
    seed = scene.render["seed"] if seed is None else seed
    spp = scene.render["spp"] if spp is None else spp
    per_bin = {}
    for wl in scene.bins():
        mi_scene = mitsuba_scene.load(scene, wl, with_objects)
        per_bin[wl] = transport.trace(mi_scene, scene.n, spp, scene.render["max_depth"],
                                      scene.ambient["radiance"], seed=seed, progress=progress)
    result = []
    for weights in channel_weights(scene):
        parts = [per_bin[wl].scaled(w) for wl, w in weights.items()]
        total = parts[0]
        for p in parts[1:]:
            total = total + p
        result.append(total)
    return result


class TransportMode:
    """Frames composed from traced transports (exact by linearity)."""

    name = "transport"

    def __init__(self, scene, with_objects: bool = True, transports=None, progress=None):
        self.scene = scene
        self.transports = transports if transports is not None else trace_channels(
            scene, with_objects, progress=progress)

    def write(self, entries: list[dict], out, progress=None) -> None:
        w, h = self.scene.resolution
        n = self.scene.n
        b = compose.group(entries, n)
        R = compose.marginal_operators(n)
        margins = [(t.T @ R).tocsr() for t in self.transports]
        for y0 in range(0, h, TILE):
            y1 = min(h, y0 + TILE)
            p = slice(y0 * w, y1 * w)
            block = np.stack([compose.compose(t.T[p], t.F[p], b, margins[c][p])
                              for c, t in enumerate(self.transports)], axis=1)
            out[y0:y1, :, :, :] = block.reshape(y1 - y0, w, len(self.transports), -1)
            if progress is not None:
                progress(len(entries) * (y1 - y0) / h)


class DirectMode:
    """Frames rendered one by one by Mitsuba's path integrator."""

    name = "direct"

    def __init__(self, scene, with_objects: bool = True, spp: int | None = None, seed: int | None = None):
        self.scene = scene
        self.spp = scene.render["spp"] if spp is None else spp
        self.seed = scene.render["seed"] if seed is None else seed
        self.mi, _ = mitsuba(jit_required=False)
        self.weights = channel_weights(scene)
        self.scenes = {}
        for wl in scene.bins():
            s = self.mi.load_dict(mitsuba_scene.scene_dict(scene, wl, with_objects, jit_required=False))
            self.scenes[wl] = (s, self.mi.traverse(s))

    def render(self, backdrop: np.ndarray, seed: int) -> np.ndarray:
        """One frame ``(height, width, channels)`` in front of a backdrop image.

        Large ``spp`` is split into passes of at most ``transport.WAVEFRONT``
        samples (an LLVM render holds every sample's state at once).
        """
        w, h = self.scene.resolution
        per_pass = max(1, min(self.spp, transport.WAVEFRONT // (w * h)))
        passes = [per_pass] * (self.spp // per_pass) + ([self.spp % per_pass] if self.spp % per_pass else [])
        per_bin = {}
        for wl, (s, params) in self.scenes.items():
            mitsuba_scene.set_backdrop(s, backdrop, params)
            acc = 0.0
            for i, spp in enumerate(passes):
                sub = seeds.derive(int(seed), "pass", i) if len(passes) > 1 else int(seed)
                acc = acc + spp * np.asarray(self.mi.render(s, spp=spp, seed=sub))[..., 0]
            per_bin[wl] = acc / self.spp
        return np.stack([sum(wt * per_bin[wl] for wl, wt in w.items()) for w in self.weights], axis=-1)

    def write(self, entries: list[dict], out, progress=None) -> None:
        n = self.scene.n
        w, h = self.scene.resolution
        for j0 in range(0, len(entries), FRAME_BLOCK):
            chunk = entries[j0:j0 + FRAME_BLOCK]
            buf = np.empty((h, w, len(self.weights), len(chunk)), np.float32)
            for j, e in enumerate(chunk):
                # a fresh seed per frame: independent noise, as in a real capture
                buf[..., j] = self.render(plan_mod.image(e, n), seed=seeds.derive(self.seed, "frame", j0 + j))
                if progress is not None:
                    progress(1)
            out[:, :, :, j0:j0 + len(chunk)] = buf


MODES = {"transport": TransportMode, "direct": DirectMode}


def get_mode(name: str):
    """Rendering mode class by name."""
    return lookup(MODES, name, "render mode")
