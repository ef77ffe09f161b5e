"""Choose and activate a Mitsuba variant.

All rendering is monochromatic per wavelength bin (a channel is a weighted
sum of bins, see :func:`simulate.modes.channel_weights`), so we use the
``*_mono`` variants:
``cuda_ad_mono`` on a GPU, ``llvm_ad_mono`` otherwise. ``scalar_rgb`` needs
no LLVM and serves only the direct renderer, slowly, with a warning; the
transport tracer needs a JIT variant. ``ENVMATTE_VARIANT`` overrides the choice.

Renders of several backdrops that share one sample stream (the ground truth)
go up to three at a time through the variant's ``*_rgb`` counterpart
(:func:`packed_variant`): with grey materials and no Russian roulette the
paths do not depend on the radiance, so each colour channel of one rgb render
is the mono render of its own backdrop (equal to float rounding) at the cost
of one.
"""

from __future__ import annotations

import functools
import os
import shutil
import warnings

from envmatte.errors import EnvmatteError

from . import llvm


class BackendError(EnvmatteError, RuntimeError):
    """No Mitsuba variant can run the requested renderer."""


@functools.cache
def _import():
    llvm.configure()
    import drjit as dr
    import mitsuba as mi

    return mi, dr


def _has_cuda(dr) -> bool:
    if shutil.which("nvidia-smi") is None and not os.path.exists("/dev/nvidia0"):
        return False
    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # noqa: BLE001 - a broken CUDA install means no CUDA
        return False


def _has_llvm(dr) -> bool:
    if llvm.find_libllvm() is None:
        return False
    try:
        return bool(dr.has_backend(dr.JitBackend.LLVM))
    except Exception:  # noqa: BLE001
        return False


@functools.cache
def choose_variant(jit_required: bool = True) -> str:
    """Name of the Mitsuba variant to use.

    Parameters
    ----------
    jit_required : bool
        True for the transport tracer (wavefront drjit code); False allows the
        ``scalar_rgb`` fallback for direct rendering (Mitsuba's wheels ship no
        ``scalar_mono``; our scenes are grey, so every rgb channel is equal).
    """
    mi, dr = _import()
    forced = os.environ.get("ENVMATTE_VARIANT")
    if forced:
        if forced not in mi.variants():
            msg = f"ENVMATTE_VARIANT={forced!r} is not one of Mitsuba's variants {mi.variants()}"
            raise BackendError(msg)
        if jit_required and forced.startswith("scalar"):
            msg = (f"ENVMATTE_VARIANT={forced!r}: the transport tracer needs a JIT variant "
                   "(llvm_ad_mono or cuda_ad_mono); scalar variants serve direct rendering only")
            raise BackendError(msg)
        return forced
    if _has_cuda(dr):
        return "cuda_ad_mono"
    if _has_llvm(dr):
        return "llvm_ad_mono"
    if jit_required:
        raise BackendError(llvm.INSTRUCTIONS.format(min=llvm.MIN_MAJOR, pkg=llvm.DEBIAN_PACKAGE))
    warnings.warn(
        "No libLLVM >= 16 and no CUDA: falling back to Mitsuba's scalar_rgb variant "
        "for direct rendering, which is orders of magnitude slower.\n"
        + llvm.INSTRUCTIONS.format(min=llvm.MIN_MAJOR, pkg=llvm.DEBIAN_PACKAGE),
        stacklevel=2,
    )
    return "scalar_rgb"


@functools.cache
def packed_variant(jit_required: bool = True) -> str | None:
    """The variant that renders three backdrops at once: the rgb counterpart of :func:`choose_variant`'s.

    ``llvm_ad_mono`` -> ``llvm_ad_rgb``, ``cuda_ad_mono`` -> ``cuda_ad_rgb``; ``scalar_rgb`` is its own. None
    where there is none (a forced spectral or polarized variant): such renders then go one backdrop at a time.
    """
    mi, _ = _import()
    variant = choose_variant(jit_required)
    rgb = variant if variant.endswith("_rgb") else variant.removesuffix("_mono") + "_rgb"
    return rgb if variant.endswith(("_mono", "_rgb")) and rgb in mi.variants() else None


def mitsuba(jit_required: bool = True, packed: bool = False):
    """Return ``(mi, dr)`` with a suitable variant set (:func:`packed_variant`'s where ``packed``)."""
    mi, dr = _import()
    variant = packed_variant(jit_required) if packed else choose_variant(jit_required)
    if variant is None:
        msg = f"no rgb counterpart of Mitsuba variant {choose_variant(jit_required)!r} to render backdrops packed"
        raise BackendError(msg)
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi, dr
