"""envmatte extraction: acquisition -> environment matte (Sections 3 and 4 of the paper).

Names follow the paper: ``F`` ambient, ``rho`` attenuation, ``W`` light
transport (Eq. (1)); ``k`` phase regions, ``N`` period, ``omega`` frame ids,
``X`` the complex frequency content of a pixel's signal (Eq. (3)).
"""


def extract(*args, **kwargs):
    """See :func:`extract.pipeline.extract`."""
    from .pipeline import extract as _extract

    return _extract(*args, **kwargs)
