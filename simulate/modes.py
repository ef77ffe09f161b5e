"""The two rendering modes behind one interface: ``write(entries, out)``.

- ``transport``: trace the light transport once per wavelength bin, then
  compose every frame as ``F + T B`` (:mod:`acquisition.compose`), pixel tile by
  pixel tile, so thousands of frames never sit in memory at once.
- ``direct``: Mitsuba's path integrator renders every frame, the backdrop
  bitmap swapped with ``mi.traverse`` + ``params.update()``. The reference.

``out`` is any array-like of shape ``(height, width, channels, frames)``
supporting slice assignment (a zarr array, or numpy).
"""

from __future__ import annotations

import json
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from envmatte.acquisition import compose, devices, seeds
from envmatte.acquisition import plan as plan_mod
from envmatte.cores import usable_cores
from envmatte.registry import lookup

from . import materials, mitsuba_scene, testimages, transport
from .backend import mitsuba, packed_variant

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


def optics(scene, with_objects: bool = True) -> dict[float, str]:
    """For each wavelength bin, a key of what the scene's optics are at that wavelength.

    Bins with equal keys (every object's BSDF the same, e.g. no dispersion) have
    identical transports: they are traced or rendered once.
    """
    objects = scene.objects if with_objects else []
    return {wl: json.dumps([materials.bsdf(o["material"], wl) for o in objects], sort_keys=True)
            for wl in scene.bins()}


def distinct_bins(scene, with_objects: bool = True) -> dict[float, float]:
    """Map every wavelength bin to the representative bin it shares optics with."""
    first, out = {}, {}
    for wl, key in optics(scene, with_objects).items():
        out[wl] = first.setdefault(key, wl)
    return out


def trace_count(scene, with_objects: bool = True) -> int:
    """Number of transports a scene needs traced (one per distinct optics)."""
    return len(set(distinct_bins(scene, with_objects).values()))


def trace_channels(scene, with_objects: bool = True, seed: int | None = None, spp: int | None = None,
                   progress=None) -> list[transport.Transport]:
    """Transport of every channel: the weighted sum of its wavelength bins' transports.

    Only bins with distinct optics are traced (:func:`distinct_bins`): a
    scene without dispersion traces once, however many channels it has.
    """
    seed = scene.render["seed"] if seed is None else seed
    spp = scene.render["spp"] if spp is None else spp
    rep = distinct_bins(scene, with_objects)
    traced = {}
    for wl in sorted(set(rep.values())):
        mi_scene = mitsuba_scene.load(scene, wl, with_objects)
        traced[wl] = transport.trace(mi_scene, scene.n, spp, scene.render["max_depth"],
                                     scene.ambient["radiance"], seed=seed, progress=progress)
    per_bin = {wl: traced[r] for wl, r in rep.items()}
    result = []
    for weights in channel_weights(scene):
        parts = [per_bin[wl].scaled(w) for wl, w in weights.items()]
        total = parts[0]
        for p in parts[1:]:
            total = total + p
        result.append(total)
    return result


def _devices(scene, use: bool):
    """The scene's display and sensor tables, or ``(None, None)`` for ideal devices (ground truth)."""
    return (scene.display, scene.sensor) if use else (None, None)


def in_order(fn, items, threads: int):
    """``fn`` of each item, in ``threads`` threads, yielded in the items' order; at most ``threads + 1``
    results held at once (each a tile of every frame: ``threads + 1`` tiles' memory, where one thread held
    one). Composing is sparse products, which release the GIL: two threads compose the frames in about
    half the time (``benchmarks/simulate_modes.py``)."""
    if threads <= 1:
        yield from map(fn, items)
        return
    pool, pending = ThreadPoolExecutor(threads), deque()
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) > threads:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:  # a failure here or in the caller's write: the tiles not started are not composed
        pool.shutdown(cancel_futures=True)


def _sensor_rng(scene, stream: str, block: int) -> np.random.Generator:
    return np.random.default_rng(seeds.derive(scene.sensor["seed"], scene.render["seed"], stream, block))


class TransportMode:
    """Frames composed from traced transports (exact by linearity).

    With ``devices`` the scene's display shapes every pattern and its camera
    records every frame (:mod:`acquisition.devices`); without, both are ideal.
    """

    name = "transport"

    def __init__(self, scene, with_objects: bool = True, transports=None, progress=None, devices: bool = True):
        self.scene = scene
        self.display, self.sensor = _devices(scene, devices)
        self.transports = transports if transports is not None else trace_channels(
            scene, with_objects, progress=progress)
        self._margins = None  # (made at the first write: margins())

    def margins(self) -> list:
        """Each channel's transport times the monitor's row and column sums (``T^T R``, CSR), made once: an
        adaptive capture writes a round at a time through one mode (they were 40% of a round's time)."""
        if self._margins is None:
            R = compose.marginal_operators(self.scene.n)
            self._margins = [(t.T @ R).tocsr() for t in self.transports]
        return self._margins

    def write(self, entries: list[dict], out, progress=None, stream: str = "frames",
              threads: int | None = None) -> None:
        """Compose ``entries``' frames into ``out`` (``(h, w, c, frames)``), a tile of rows at a time in
        ``threads`` threads (default: one per core; the same frames for any count)."""
        w, h = self.scene.resolution
        n = self.scene.n
        b = compose.group(entries, n, self.display)
        mix = testimages.channel_mix(self.scene)
        margins = self.margins()

        def tile(y0):
            y1 = min(h, y0 + TILE)
            p = slice(y0 * w, y1 * w)
            block = np.stack([compose.compose(t.T[p], t.F[p], b, margins[c][p], mix[c])
                              for c, t in enumerate(self.transports)], axis=1)
            # (each tile's noise from its own stream: the frames are the same in any order of the tiles)
            block = devices.capture(block, self.sensor, _sensor_rng(self.scene, stream, y0))
            return y0, y1, block.reshape(y1 - y0, w, len(self.transports), -1)

        for y0, y1, block in in_order(tile, range(0, h, TILE), usable_cores() if threads is None else threads):
            out[y0:y1, :, :, :] = block
            if progress is not None:
                progress(len(entries) * (y1 - y0) / h)


class DirectMode:
    """Frames rendered one by one by Mitsuba's path integrator."""

    name = "direct"

    def __init__(self, scene, with_objects: bool = True, spp: int | None = None, seed: int | None = None,
                 devices: bool = True):
        self.scene, self.with_objects = scene, with_objects
        self.display, self.sensor = _devices(scene, devices)
        self.spp = scene.render["spp"] if spp is None else spp
        self.seed = scene.render["seed"] if seed is None else seed
        self.mi, _ = mitsuba(jit_required=False)
        self.weights = channel_weights(scene)
        self.rep = distinct_bins(scene, with_objects)
        self.scenes = {wl: self._load(wl, False) for wl in sorted(set(self.rep.values()))}
        self.packed = {}  # the rgb scenes of render_shared, loaded when first needed

    def _load(self, wl: float, packed: bool):
        s = self.mi.load_dict(mitsuba_scene.scene_dict(self.scene, wl, self.with_objects, jit_required=False,
                                                       packed=packed))
        return s, self.mi.traverse(s)

    def _render_bin(self, wl: float, backdrops: np.ndarray, seed: int) -> np.ndarray:
        """Frames ``(height, width, P)`` of one bin in front of ``P`` backdrops ``(n, n, P)`` sharing ``seed``:
        one mono render for ``P = 1``, one packed render for ``1 < P <= PACK``."""
        # Large spp is split into passes of at most transport.WAVEFRONT samples
        # (an LLVM render holds every sample's state at once).
        w, h = self.scene.resolution
        p = backdrops.shape[-1]
        packed = p > 1
        if packed and wl not in self.packed:
            self.packed[wl] = self._load(wl, True)
        s, params = (self.packed if packed else self.scenes)[wl]
        if packed:  # the rgb scene's bitmap has PACK channels; the unused ones stay black
            backdrops = np.concatenate([backdrops, np.zeros((*backdrops.shape[:2], mitsuba_scene.PACK - p))], -1)
        mitsuba_scene.set_backdrop(s, backdrops, params, packed=packed)
        # the variant the scene was loaded in (a trace between two renders sets the mono one)
        mi, _ = mitsuba(False, packed)
        per_pass = max(1, min(self.spp, transport.WAVEFRONT // (w * h)))
        passes = [per_pass] * (self.spp // per_pass) + ([self.spp % per_pass] if self.spp % per_pass else [])
        acc = 0.0
        for i, spp in enumerate(passes):
            sub = seeds.derive(int(seed), "pass", i) if len(passes) > 1 else int(seed)
            acc = acc + spp * np.asarray(mi.render(s, spp=spp, seed=sub))[..., :p]
        return acc / self.spp

    def render(self, backdrop: np.ndarray, seed: int) -> np.ndarray:
        """One frame ``(height, width, channels)`` in front of a backdrop image (emitted radiance).

        ``backdrop`` is ``(n, n)``, shown in every channel, or ``(n, n, channels)``:
        channel ``c`` sees ``backdrop[..., c]`` (its primary's part of a colour image).
        """
        backdrop = np.asarray(backdrop, dtype=float)
        per_channel = backdrop.ndim == 3
        if per_channel and backdrop.shape[2] != len(self.weights):
            msg = f"a per-channel backdrop needs {len(self.weights)} channels, got {backdrop.shape[2]}"
            raise ValueError(msg)
        cache, out = {}, []
        for c, weights in enumerate(self.weights):
            img = backdrop[..., c] if per_channel else backdrop
            total = 0.0
            for wl, wt in weights.items():
                key = (self.rep[wl], c if per_channel else -1)
                if key not in cache:
                    cache[key] = self._render_bin(self.rep[wl], img[..., None], seed)[..., 0]
                total = total + wt * cache[key]
            out.append(total)
        return np.stack(out, axis=-1)

    def render_shared(self, backdrops: list[np.ndarray], seed: int, progress=None) -> np.ndarray:
        """Frames ``(height, width, channels, len(backdrops))`` in front of backdrops ``(n, n)`` that share one
        sample stream: each equal to :meth:`render` ``(backdrop, seed)`` to float rounding, ``PACK`` backdrops
        per render where :func:`simulate.backend.packed_variant` has an rgb variant (the ground truth's
        renders, whose backdrops need independent noise only from the other half's; not captured frames,
        which need their own noise each, as in a photograph)."""
        pack = mitsuba_scene.PACK if packed_variant(False) else 1
        w, h = self.scene.resolution
        out = np.empty((h, w, len(self.weights), len(backdrops)), np.float32)
        for j0 in range(0, len(backdrops), pack):
            group = np.stack([np.asarray(b, float) for b in backdrops[j0:j0 + pack]], -1)
            per_bin = {wl: self._render_bin(wl, group, seed) for wl in self.scenes}  # the distinct bins
            for c, weights in enumerate(self.weights):
                out[:, :, c, j0:j0 + group.shape[-1]] = sum(wt * per_bin[self.rep[wl]] for wl, wt in weights.items())
            if progress is not None:
                progress(group.shape[-1])
        return out

    def write(self, entries: list[dict], out, progress=None, stream: str = "frames") -> None:
        n = self.scene.n
        w, h = self.scene.resolution
        mix = testimages.channel_mix(self.scene)
        for j0 in range(0, len(entries), FRAME_BLOCK):
            chunk = entries[j0:j0 + FRAME_BLOCK]
            buf = np.empty((h, w, len(self.weights), len(chunk)), np.float32)
            for j, e in enumerate(chunk):
                # a fresh seed per frame: independent noise, as in a real capture
                img = devices.show(plan_mod.image(e, n), self.display)
                if img.ndim == 3:  # one image per display primary (as emitted): each channel sees its mix
                    img = img @ mix.T
                buf[..., j] = self.render(img, seed=seeds.derive(self.seed, "frame", j0 + j))
                if progress is not None:
                    progress(1)
            out[:, :, :, j0:j0 + len(chunk)] = devices.capture(buf, self.sensor, _sensor_rng(self.scene, stream, j0))


MODES = {"transport": TransportMode, "direct": DirectMode}


def get_mode(name: str):
    """Rendering mode class by name."""
    return lookup(MODES, name, "render mode")
