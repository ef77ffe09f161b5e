"""The ``[[objects]]`` tables of a scene file: their keys and transforms (split from :mod:`simulate.scene`)."""

from __future__ import annotations

import numpy as np

from envmatte.errors import SceneError
from envmatte.errors import unknown as unknown_names

OBJECT_KEYS = {"name", "mesh", "material", "transform"}
TRANSFORM_KEYS = {"translate", "rotate", "scale"}


def validate_objects(s) -> None:
    """Each ``[[objects]]`` table: its keys, a mesh and a material table, its transform (:func:`check_transform`)."""
    if not isinstance(s.objects, list):
        raise SceneError(f"scene {s.name!r}: [[objects]] must be an array of tables")
    for i, o in enumerate(s.objects):
        if not isinstance(o, dict):
            raise SceneError(f"scene {s.name!r}: objects[{i}] must be a table, got {o!r}")
        label = o.get("name", f"objects[{i}]")
        extra = set(o) - OBJECT_KEYS
        if extra:
            raise SceneError(f"scene {s.name!r}: object {label!r} has unknown keys {unknown_names(extra, OBJECT_KEYS)}; "
                             f"known: {sorted(OBJECT_KEYS)}")
        for key in ("mesh", "material"):
            if not isinstance(o.get(key), dict):
                raise SceneError(f"scene {s.name!r}: object {label!r} needs a [{key}] table")
        o.setdefault("name", f"object{i}")
        t = o.setdefault("transform", {})
        if not isinstance(t, dict) or set(t) - TRANSFORM_KEYS:
            raise SceneError(f"scene {s.name!r}: object {label!r} transform keys must be in {sorted(TRANSFORM_KEYS)}")
        check_transform(s, label, t)


def check_transform(s, label, t: dict) -> None:
    """translate: 3 numbers; rotate: a list of [axis x, y, z, degrees]; scale: a number or 3 (all finite)."""
    def numbers(v, size):
        return isinstance(v, list) and len(v) == size and all(
            isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x) for x in v)

    where = f"scene {s.name!r}: object {label!r} transform"
    if "translate" in t and not numbers(t["translate"], 3):
        raise SceneError(f"{where}.translate must be [x, y, z], got {t['translate']!r}")
    rot = t.get("rotate", [])
    if not (isinstance(rot, list) and all(numbers(r, 4) and any(r[:3]) for r in rot)):
        raise SceneError(f"{where}.rotate must be a list of [axis x, axis y, axis z, degrees] (a non-zero axis), "
                         f"e.g. [[0, 1, 0, 30]]; got {rot!r}")
    sc = t.get("scale", 1.0)
    if not (numbers([sc], 1) and sc > 0) and not (numbers(sc, 3) and min(sc) > 0):
        raise SceneError(f"{where}.scale must be a positive number or three, got {sc!r}")
