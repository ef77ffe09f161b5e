"""envmatte extraction: acquisition -> environment matte (Sections 3 and 4 of the paper).

Names follow the paper: ``F`` ambient, ``rho`` attenuation, ``W`` light
transport (Eq. (1)); ``k`` phase regions, ``N`` period, ``omega`` frame ids,
``X`` the complex frequency content of a pixel's signal (Eq. (3)).
Methods are registry entries (:data:`extract.methods.METHODS`).
"""


def extract(*args, **kwargs):
    """See :func:`envmatte.extract.pipeline.extract`."""
    from .pipeline import extract as _extract

    return _extract(*args, **kwargs)
