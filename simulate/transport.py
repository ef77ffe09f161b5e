"""Light-transport capture: where every camera sample lands on the backdrop.

A wavefront tracer in drjit follows each camera sample through the scene's
BSDFs (refraction, reflection, total internal reflection, rough metal) until
it hits the monitor, escapes to the ambient light, or exceeds ``max_depth``
object interactions. Hits are accumulated into a sparse matrix ``T``
(pixels x backdrop texels); escapes into the ambient image ``F``. Because
light transport is linear in the emitted radiance, any backdrop frame is then
``C = F + T @ B`` (Eq. (1) with ``rho W = T``): the true transport is the
ground-truth environment matte.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from envmatte.acquisition import seeds
from envmatte.errors import AcquisitionError

from .backend import mitsuba
from .mitsuba_scene import texel_index

#: Rays per wavefront; bounds memory (about 200 bytes of drjit state per ray).
WAVEFRONT = 1 << 21


@dataclass
class Transport:
    """Transport of one wavelength bin (or a weighted sum of bins: one channel).

    Attributes
    ----------
    T : scipy.sparse.csr_matrix, shape (P, n*n)
        Mean throughput from texel ``row * n + col`` to pixel ``y * width + x``.
    F : ndarray, shape (P,)
        Ambient light collected by escaped paths.
    coverage : ndarray, shape (P,)
        Fraction of samples whose first hit is an object.
    cut_fraction : ndarray, shape (P,)
        Fraction of samples still alive after ``max_depth`` interactions.
    cut_energy : ndarray, shape (P,)
        Their mean throughput (an upper bound on the radiance lost, per unit backdrop radiance).
    """

    T: sp.csr_matrix
    F: np.ndarray
    coverage: np.ndarray
    cut_fraction: np.ndarray
    cut_energy: np.ndarray
    width: int
    height: int
    n: int

    @property
    def rho(self) -> np.ndarray:
        """Attenuation ``rho = sum_i T_i`` (so that ``W = T / rho`` has unit L1 norm, Eq. (1))."""
        return np.asarray(self.T.sum(axis=1)).ravel()

    def scaled(self, w: float) -> Transport:
        return Transport(self.T * w, self.F * w, self.coverage * w, self.cut_fraction * w,
                         self.cut_energy * w, self.width, self.height, self.n)

    def __add__(self, other: Transport) -> Transport:
        return Transport(self.T + other.T, self.F + other.F, self.coverage + other.coverage,
                         self.cut_fraction + other.cut_fraction, self.cut_energy + other.cut_energy,
                         self.width, self.height, self.n)

    def marginals(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Row and column marginals ``(P, n)``: transport summed over columns / rows."""
        from envmatte.acquisition.compose import marginal_operators

        m = (self.T @ marginal_operators(self.n)).tocsr()
        return m[:, 1:self.n + 1], m[:, self.n + 1:]


def transports(a) -> list:
    """The true transport of every channel of a simulated acquisition, as :class:`Transport` objects."""
    t = a.truth
    if t is None:
        msg = f"{a.path} has no ground truth (truth.zarr)"
        raise AcquisitionError(msg)
    h, w, _ = a.shape
    F, cov = t["F"][:], t["coverage"][:].ravel().astype(float)
    cut_f, cut_e = t["cut_fraction"][:], t["cut_energy"][:]
    return [Transport(a.transport(c).astype(np.float64), F[..., c].ravel().astype(float), cov,
                      cut_f[..., c].ravel().astype(float), cut_e[..., c].ravel().astype(float), w, h,
                      int(a.manifest["n"])) for c in range(a.shape[2])]


def trace(mi_scene, n: int, spp: int, max_depth: int, ambient: float, seed: int = 0,
          progress=None) -> Transport:
    """Trace ``spp`` samples per pixel and accumulate the transport.

    Parameters
    ----------
    mi_scene : mitsuba.Scene
        From :func:`simulate.mitsuba_scene.load`; its backdrop must be the only
        emitting shape.
    n : int
        Backdrop resolution.
    max_depth : int
        Object interactions followed before a path is cut (and reported).
    ambient : float
        Radiance of the constant ambient light seen by escaping paths.
    progress : callable, optional
        Called with the number of samples per pixel finished in each pass.
    """
    mi, dr = mitsuba(jit_required=True)
    sensor = mi_scene.sensors()[0]
    width, height = (int(v) for v in sensor.film().crop_size())
    P = width * height
    per_pass = max(1, min(spp, WAVEFRONT // P))
    T = sp.csr_matrix((P, n * n), dtype=np.float64)
    F = np.zeros(P)
    coverage = np.zeros(P)
    cut_n = np.zeros(P)
    cut_e = np.zeros(P)
    done = 0
    pass_id = 0
    while done < spp:
        s = min(per_pass, spp - done)
        t, f, c, cn, ce = _trace_pass(mi, dr, mi_scene, sensor, width, height, n, s, max_depth,
                                      ambient, seeds.derive(seed, "trace", pass_id))
        T = T + t
        F += f
        coverage += c
        cut_n += cn
        cut_e += ce
        done += s
        pass_id += 1
        if progress is not None:
            progress(s)
    T = (T / spp).tocsr()
    T.sum_duplicates()
    return Transport(T, F / spp, coverage / spp, cut_n / spp, cut_e / spp, width, height, n)


def _trace_pass(mi, dr, mi_scene, sensor, width, height, n, s, max_depth, ambient, seed):
    """One pass of ``s`` samples per pixel; the wavefront is compacted after every bounce."""
    P = width * height
    S = P * s
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seeds.derive(seed, "camera"), S)
    pixel = dr.arange(mi.UInt32, S) // s
    pos = mi.Point2f(mi.Float(pixel % width), mi.Float(pixel // width)) + sampler.next_2d()
    pos = pos / mi.ScalarPoint2f(width, height)
    ray, weight = sensor.sample_ray(0.0, sampler.next_1d(), pos, sampler.next_2d())
    throughput = dr.zeros(mi.Float, S) + weight[0]
    ctx = mi.BSDFContext()

    rows, cols, vals = [], [], []
    F = np.zeros(P)
    coverage = np.zeros(P)
    for depth in range(max_depth + 1):
        # every ray in the wavefront is alive here: finished ones were compacted away
        si = mi_scene.ray_intersect(ray)
        valid = si.is_valid()
        on_object = valid & (si.emitter(mi_scene) == None)  # noqa: E711 - drjit pointer test
        hit = valid & ~on_object & (mi.Frame3f.cos_theta(si.wi) > 0)  # front of the monitor
        dr.eval(si, on_object, hit)
        pix = np.asarray(pixel, dtype=np.int64)
        tp = np.asarray(throughput)
        hit_np, esc_np = np.asarray(hit), ~np.asarray(valid)
        if depth == 0:
            coverage = np.bincount(pix, weights=np.asarray(on_object, dtype=float), minlength=P)
        if hit_np.any():
            uv = np.asarray(si.uv)
            rows.append(pix[hit_np])
            cols.append(texel_index(uv[0][hit_np], uv[1][hit_np], n))
            vals.append(tp[hit_np])
        if esc_np.any():
            F += np.bincount(pix[esc_np], weights=tp[esc_np] * ambient, minlength=P)
        if depth == max_depth or not dr.any(on_object):
            alive = on_object
            break
        sampler.seed(seeds.derive(seed, "bounce", depth), dr.width(ray))
        bs, bsdf_weight = si.bsdf(ray).sample(ctx, si, sampler.next_1d(), sampler.next_2d(), on_object)
        throughput = throughput * bsdf_weight[0]
        alive = on_object & (throughput > 0)
        if not dr.any(alive):  # every path was absorbed here: tracing an empty wavefront crashes Dr.Jit
            alive = None
            break
        ray = si.spawn_ray(si.to_world(bs.wo))
        keep = dr.compress(alive)
        ray = dr.gather(type(ray), ray, keep)
        throughput = dr.gather(mi.Float, throughput, keep)
        pixel = dr.gather(mi.UInt32, pixel, keep)
        dr.eval(ray, throughput, pixel)
        alive = None
    if alive is not None:
        cut = np.asarray(alive)
        pix_cut = np.asarray(pixel, dtype=np.int64)[cut]
        cut_n = np.bincount(pix_cut, minlength=P).astype(float)
        cut_e = np.bincount(pix_cut, weights=np.asarray(throughput)[cut], minlength=P)
    else:
        cut_n, cut_e = np.zeros(P), np.zeros(P)
    if rows:
        T = sp.coo_matrix((np.concatenate(vals).astype(np.float64),
                           (np.concatenate(rows), np.concatenate(cols))), shape=(P, n * n)).tocsr()
    else:
        T = sp.csr_matrix((P, n * n))
    return T, F, coverage, cut_n, cut_e
