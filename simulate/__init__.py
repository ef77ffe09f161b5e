"""envmatte simulator: scene -> light transport -> acquisition (frames + manifest + ground truth).

Public API: :func:`load_scene`, :func:`list_scenes`, :func:`simulate`,
:func:`open_acquisition`. Which backdrops an acquisition shows is a method's
plan (:data:`envmatte.extract.methods.METHODS`), handed to :func:`simulate`.
"""

from envmatte import __version__  # noqa: F401  (one version for the whole package)
from envmatte.acquisition.store import open_acquisition  # noqa: E402

from .scene import list_scenes, load_scene  # noqa: E402


def simulate(*args, **kwargs):
    """See :func:`envmatte.simulate.pipeline.simulate` (imported lazily: it loads Mitsuba)."""
    from .pipeline import simulate as _simulate

    return _simulate(*args, **kwargs)


__all__ = ["list_scenes", "load_scene", "open_acquisition", "simulate"]
