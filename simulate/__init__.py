"""envmatte simulator: scene -> light transport -> acquisition (frames + manifest + ground truth).

Public API: :func:`load_scene`, :func:`list_scenes`, :func:`simulate`,
:func:`open_acquisition`.
"""

__version__ = "0.1.0"

from .acquisition import open_acquisition  # noqa: E402
from .scene import list_scenes, load_scene  # noqa: E402


def simulate(*args, **kwargs):
    """See :func:`simulate.pipeline.simulate` (imported lazily: it loads Mitsuba)."""
    from .pipeline import simulate as _simulate

    return _simulate(*args, **kwargs)


__all__ = ["list_scenes", "load_scene", "open_acquisition", "simulate"]
