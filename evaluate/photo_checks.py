"""A matte from a real capture, scored against photographs: its composites in front of the checkerboards that
``envmatte import`` stored (``checks.zarr``), the paper's check on real objects (Section 5.2's figures)."""

from __future__ import annotations

import numpy as np
import zarr

from envmatte.acquisition import plan as plan_mod
from envmatte.acquisition.storage import StoredArray


def has_checks(acq) -> bool:
    return bool(acq.manifest.get("checks")) and (acq.path / "checks.zarr").exists()


def photo_errors(matte, acq) -> dict:
    """MSE over the matte's mask between ``F + rho W B`` and the photograph of ``B``, per checkerboard.

    Returns ``photo_mse`` (mean over checkerboards and channels), ``photo_mse_per_checkerboard``,
    ``photo_psnr`` and ``photo_checks`` (their sizes). The photographs carry the camera's noise, which this
    does not subtract: compare mattes of one capture with each other, not with a simulated noise floor.
    """
    path = acq.path / "checks.zarr"
    photos = StoredArray(zarr.open_array(str(path), mode="r"), path)
    n, mask = int(acq.manifest["n"]), matte.mask
    per = []
    for j, e in enumerate(acq.manifest["checks"]):
        comp = matte.composite(plan_mod.image(e, n))
        d = (comp - np.asarray(photos[..., j], dtype=float)) ** 2
        per.append(float(d[mask].mean()) if mask.any() else 0.0)
    mse = float(np.mean(per)) if per else float("nan")
    return {"photo_mse": mse, "photo_mse_per_checkerboard": per,
            "photo_psnr": float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf"),
            "photo_checks": [int(e.get("size", 0)) for e in acq.manifest["checks"]]}
