"""Turn a scene spec into a Mitsuba scene, one per wavelength bin.

The backdrop is a one-sided emitting rectangle (a monitor) with a black BSDF
and a nearest-filtered bitmap radiance, one texel per monitor pixel, so a
backdrop frame is swapped in with ``mi.traverse`` + ``params.update()``. The
bitmap is stored upside down relative to our backdrop images (Mitsuba's
texture row 0 sits at v = 0, the bottom of the rectangle), see
:func:`to_texture`.
"""

from __future__ import annotations

import hashlib
import os
import tempfile

import numpy as np
import trimesh

from . import materials, meshes
from .backend import mitsuba

BACKDROP = "backdrop"
#: Backdrops one packed (rgb) render shows at once.
PACK = 3
#: Vertex normals are interpolated across edges flatter than this (radians).
SMOOTH_ANGLE = np.deg2rad(30)


def to_texture(image: np.ndarray) -> np.ndarray:
    """Backdrop image ``(n, n)`` (row 0 at the top) to Mitsuba texture data ``(n, n, 1)``; a stack ``(n, n, P)``
    of ``P`` backdrops (a packed render's, one per colour channel) to ``(n, n, P)``."""
    image = np.asarray(image)
    return np.ascontiguousarray(image[::-1, :, None] if image.ndim == 2 else image[::-1], dtype=np.float32)


def texel_index(u, v, n: int):
    """Backdrop texel ``row * n + col`` hit at rectangle coordinates ``(u, v)``."""
    col = np.clip(np.floor(u * n).astype(np.int64), 0, n - 1)
    row = np.clip(n - 1 - np.floor(v * n).astype(np.int64), 0, n - 1)
    return row * n + col


_MESHES: dict = {}
_TMP = None


def _build_mesh(o: dict, base):
    """Validated, transformed trimesh mesh of one object table."""
    mesh_spec = dict(o["mesh"])
    allow = bool(mesh_spec.pop("repair", False))
    smooth = bool(mesh_spec.pop("smooth", True))
    m = meshes.from_spec(mesh_spec, base)
    m, _ = meshes.check(m, o["name"], closed=o["material"]["type"] == "dielectric", allow_repair=allow)
    t = o.get("transform", {})
    mat = np.eye(4)
    if "scale" in t:
        mat = np.diag([*np.broadcast_to(np.asarray(t["scale"], float), 3), 1.0]) @ mat
    for axis_angle in t.get("rotate", []):
        *axis, angle = axis_angle
        mat = trimesh.transformations.rotation_matrix(np.deg2rad(angle), axis) @ mat
    if "translate" in t:
        mat = trimesh.transformations.translation_matrix(t["translate"]) @ mat
    m = m.copy()
    m.apply_transform(mat)
    return m, smooth


def object_mesh(scene, index: int) -> tuple[trimesh.Trimesh, bool]:
    """Mesh of object ``index`` (cached by its table: generators can be slow)."""
    o = scene.objects[index]
    base = scene.path.parent if scene.path is not None else None
    key = (repr(o), str(base))
    if key not in _MESHES:
        _MESHES[key] = _build_mesh(o, base)
    return _MESHES[key]


def _ply_file(name: str, m: trimesh.Trimesh, smooth: bool) -> str:
    """Write a mesh once to a per-process temporary PLY file (works in every Mitsuba variant)."""
    global _TMP
    if _TMP is None:
        _TMP = tempfile.TemporaryDirectory(prefix="envmatte-meshes-")
    key = hashlib.sha1(m.vertices.tobytes() + m.faces.tobytes() + bytes([smooth])).hexdigest()[:16]
    path = os.path.join(_TMP.name, f"{key}.ply")
    if not os.path.exists(path):
        if smooth:
            m = trimesh.graph.smooth_shade(m, angle=SMOOTH_ANGLE)
        with open(path + ".tmp", "wb") as f:
            f.write(trimesh.exchange.ply.export_ply(m, encoding="binary", vertex_normal=smooth))
        os.replace(path + ".tmp", path)
    return path


def _mesh_dict(name: str, m: trimesh.Trimesh, smooth: bool, bsdf: dict) -> dict:
    return {"type": "ply", "filename": _ply_file(name, m, smooth), "face_normals": not smooth, "bsdf": bsdf}


def scene_dict(scene, wavelength: float, with_objects: bool = True, max_depth: int | None = None,
               jit_required: bool = True, packed: bool = False) -> dict:
    """Mitsuba scene dictionary for one wavelength bin.

    Parameters
    ----------
    with_objects : bool
        False gives the backdrop-only reference scene (for the object mask).
    max_depth : int, optional
        Object interactions allowed; the path integrator gets ``max_depth + 1``
        because it also counts the vertex on the backdrop.
    packed : bool
        A scene of :func:`simulate.backend.packed_variant` (rgb) that shows three backdrops at once, one per
        colour channel of its bitmap and film (materials are grey at ``wavelength`` either way).
    """
    mi, dr = mitsuba(jit_required, packed)
    cam, bd = scene.camera, scene.backdrop
    w, h = scene.resolution
    n = scene.n
    depth = scene.render["max_depth"] if max_depth is None else max_depth
    center = np.asarray(bd["center"], float)
    to_world = (mi.ScalarTransform4f().look_at(origin=center.tolist(),
                                               target=(center + np.asarray(bd["normal"], float)).tolist(),
                                               up=bd["up"])
                @ mi.ScalarTransform4f().scale([bd["size"][0] / 2, bd["size"][1] / 2, 1.0]))
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": depth + 1, "rr_depth": 10_000},
        "sensor": {
            "type": "perspective",
            "fov": float(cam["fov"]),
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=cam["origin"], target=cam["target"], up=cam["up"]),
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"},
                     "pixel_format": "rgb" if packed else "luminance"},
            "sampler": {"type": "independent", "sample_count": scene.render["spp"]},
        },
        BACKDROP: {
            "type": "rectangle",
            "to_world": to_world,
            "bsdf": {"type": "diffuse", "reflectance": 0.0},
            "emitter": {"type": "area", "radiance": {
                "type": "bitmap", "data": mi.TensorXf(np.zeros((n, n, PACK if packed else 1), np.float32)),
                "filter_type": "nearest", "raw": True, "wrap_mode": "clamp"}},
        },
    }
    if scene.ambient["radiance"] > 0:
        d["ambient"] = {"type": "constant", "radiance": {"type": "uniform", "value": float(scene.ambient["radiance"])}}
    if with_objects:
        for i, o in enumerate(scene.objects):
            m, smooth = object_mesh(scene, i)
            d[f"object_{i}"] = _mesh_dict(o["name"], m, smooth, materials.bsdf(o["material"], wavelength))
    return d


def load(scene, wavelength: float, with_objects: bool = True, jit_required: bool = True):
    """Load the Mitsuba scene of one wavelength bin."""
    mi, _ = mitsuba(jit_required)
    return mi.load_dict(scene_dict(scene, wavelength, with_objects, jit_required=jit_required))


def set_backdrop(mi_scene, image: np.ndarray, params=None, packed: bool = False):
    """Show a backdrop image on the monitor (``mi.traverse`` + ``update``); a ``packed`` scene takes a stack
    ``(n, n, PACK)``."""
    mi, _ = mitsuba(False, packed)
    params = mi.traverse(mi_scene) if params is None else params
    params[f"{BACKDROP}.emitter.radiance.data"] = mi.TensorXf(to_texture(image))
    params.update()
    return params
