"""Choose and activate a Mitsuba variant.

All rendering is monochromatic per wavelength bin (a channel is a weighted
sum of bins, see :func:`simulate.modes.channel_weights`), so we use the
``*_mono`` variants:
``cuda_ad_mono`` on a GPU, ``llvm_ad_mono`` otherwise. ``scalar_rgb`` needs
no LLVM and serves only the direct renderer, slowly, with a warning; the
transport tracer needs a JIT variant. ``ENVMATTE_VARIANT`` overrides the choice.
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


def mitsuba(jit_required: bool = True):
    """Return ``(mi, dr)`` with a suitable variant set."""
    mi, dr = _import()
    variant = choose_variant(jit_required)
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi, dr
