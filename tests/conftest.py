"""Shared fixtures: tiny versions of the built-in scenes, so tests run in seconds."""

from __future__ import annotations

import numpy as np
import pytest

from simulate.scene import from_dict, load_scene


def tiny(name: str = "sphere", res: int = 32, n: int = 32, spp: int = 16, **kw):
    """A built-in scene shrunk to ``res`` px and an ``n x n`` backdrop."""
    return load_scene(name).override(resolution=res, backdrop_res=n, spp=spp, **kw)


def custom(objects, camera=None, backdrop=None, **top):
    """A scene from tables, on the default camera and backdrop."""
    d = {"objects": objects, **top}
    if camera:
        d["camera"] = camera
    if backdrop:
        d["backdrop"] = backdrop
    return from_dict(d, name="test")


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
