"""Materials: dispersion laws for glasses and Mitsuba BSDF dictionaries.

Mitsuba's dielectric has one fixed IOR, so dispersion is simulated by tracing
each wavelength bin with ``ior(lambda)`` (see :mod:`simulate.spectra`).
"""

from __future__ import annotations

import numpy as np

#: Sellmeier coefficients ``n^2 = 1 + sum B_i l^2 / (l^2 - C_i)``, l in micrometres.
#: Sources: SCHOTT optical glass data sheets (N-BK7, N-SF11); Malitson 1965
#: (fused silica); Peter 1923 (diamond); Daimon & Masumura 2007 (water, 20 C).
SELLMEIER = {
    "N-BK7": ((1.03961212, 0.231792344, 1.01046945), (0.00600069867, 0.0200179144, 103.560653)),
    "fused-silica": ((0.6961663, 0.4079426, 0.8974794), (0.0684043**2, 0.1162414**2, 9.896161**2)),
    "N-SF11": ((1.73759695, 0.313747346, 1.89878101), (0.013188707, 0.0623068142, 155.23629)),
    "diamond": ((0.3306, 4.3356), (0.1750**2, 0.1060**2)),
    "water": ((5.684027565e-1, 1.726177391e-1, 2.086189578e-2, 1.130748688e-1),
              (5.101829712e-3, 1.821153936e-2, 2.620722293e-2, 1.069792721e1)),
}


def sellmeier(wavelength_nm, B, C) -> np.ndarray:
    """Refractive index from Sellmeier coefficients.

    Notes
    -----
    :math:`n^2(\\lambda) = 1 + \\sum_i B_i \\lambda^2 / (\\lambda^2 - C_i)`, with
    :math:`\\lambda` in micrometres.
    """
    l2 = (np.asarray(wavelength_nm, dtype=float) / 1000.0) ** 2
    n2 = 1.0 + sum(b * l2 / (l2 - c) for b, c in zip(B, C, strict=True))
    return np.sqrt(n2)


def cauchy(wavelength_nm, A: float, B: float = 0.0, C: float = 0.0) -> np.ndarray:
    r"""Refractive index from Cauchy's law (simple glasses over the visible range).

    Notes
    -----
    :math:`n(\lambda) = A + B / \lambda^2 + C / \lambda^4`, with :math:`\lambda` in micrometres.
    """
    l2 = (np.asarray(wavelength_nm, dtype=float) / 1000.0) ** 2
    return A + B / l2 + C / l2**2


def abbe(material: dict) -> float:
    """Abbe number ``V_d = (n_d - 1) / (n_F - n_C)`` (d, F, C lines: 587.56, 486.13, 656.27 nm)."""
    return (ior(material, 587.56) - 1.0) / (ior(material, 486.13) - ior(material, 656.27))


def ior(material: dict, wavelength_nm: float) -> float:
    """IOR of a dielectric material table at one wavelength.

    The table gives ``ior`` (no dispersion), ``glass`` (a name in
    :data:`SELLMEIER`), ``sellmeier = {B = [...], C = [...]}`` or
    ``cauchy = {A = ..., B = ...}``.
    """
    if "ior" in material:
        return float(material["ior"])
    if "glass" in material:
        name = material["glass"]
        if name not in SELLMEIER:
            msg = f"unknown glass {name!r}; known: {sorted(SELLMEIER)}"
            raise ValueError(msg)
        return float(sellmeier(wavelength_nm, *SELLMEIER[name]))
    if "sellmeier" in material:
        s = material["sellmeier"]
        return float(sellmeier(wavelength_nm, s["B"], s["C"]))
    if "cauchy" in material:
        c = material["cauchy"]
        return float(cauchy(wavelength_nm, c["A"], c.get("B", 0.0), c.get("C", 0.0)))
    msg = f"dielectric material needs 'ior', 'glass', 'sellmeier' or 'cauchy', got keys {sorted(material)}"
    raise ValueError(msg)


def is_dispersive(material: dict) -> bool:
    return material.get("type") == "dielectric" and "ior" not in material


def bsdf(material: dict, wavelength_nm: float) -> dict:
    """Mitsuba BSDF dictionary for a material table at one wavelength."""
    kind = material.get("type")
    if kind == "dielectric":
        eta = ior(material, wavelength_nm)
        if not 1.0 <= eta <= 4.0:
            msg = f"IOR {eta:.4g} at {wavelength_nm} nm is outside [1, 4]"
            raise ValueError(msg)
        return {"type": "dielectric", "int_ior": eta, "ext_ior": 1.0}
    if kind == "conductor":
        eta, k = float(material.get("eta", 1.66)), float(material.get("k", 8.06))  # aluminium near 550 nm
        alpha = float(material.get("roughness", 0.0))
        if alpha < 0:
            msg = f"conductor roughness must be >= 0, got {alpha}"
            raise ValueError(msg)
        if alpha == 0:
            return {"type": "conductor", "eta": eta, "k": k}
        return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "eta": eta, "k": k}
    msg = f"material type must be 'dielectric' or 'conductor', got {kind!r}"
    raise ValueError(msg)
