"""Meshes for scene objects: trimesh generators, user files, and validity checks.

Every generator returns a :class:`trimesh.Trimesh` in scene units with +y up.
A refractive object must be a closed, consistently wound, outward-facing
surface: otherwise a ray's inside/outside state (and so the IOR it sees) is
undefined and the render would be silently wrong. :func:`check` raises; with
``repair = true`` in the scene file, :func:`repair` tries trimesh's repairs
first and reports what it changed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from envmatte.errors import EnvmatteError


class MeshError(EnvmatteError):
    """A mesh that cannot be rendered correctly as specified."""


def icosphere(radius: float = 1.0, subdivisions: int = 5) -> trimesh.Trimesh:
    """A geodesic sphere."""
    return trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=float(radius))


def shell(radius: float = 1.0, thickness: float = 0.05, subdivisions: int = 5) -> trimesh.Trimesh:
    """A thin hollow sphere: outer surface outward, inner surface inward."""
    if not 0 < thickness < radius:
        msg = f"shell thickness must be in (0, radius={radius}), got {thickness}"
        raise MeshError(msg)
    outer = icosphere(radius, subdivisions)
    inner = icosphere(radius - thickness, subdivisions)
    inner.invert()
    return trimesh.util.concatenate([outer, inner])


def box(extents=(1.0, 1.0, 1.0)) -> trimesh.Trimesh:
    """An axis-aligned box (a slab when one extent is small)."""
    return trimesh.creation.box(extents=np.asarray(extents, dtype=float))


def cylinder(radius: float = 0.5, height: float = 1.0, sections: int = 64) -> trimesh.Trimesh:
    """A cylinder along +y."""
    m = trimesh.creation.cylinder(radius=float(radius), height=float(height), sections=int(sections))
    return _z_up_to_y_up(m)


def prism(apex_deg: float = 60.0, side: float = 1.0, depth: float = 1.0) -> trimesh.Trimesh:
    """A triangular prism, apex up (+y), extruded along z, apex angle in degrees."""
    half = np.deg2rad(apex_deg) / 2
    h = side * np.cos(half)
    w = side * np.sin(half)
    tri = np.array([[0.0, h / 2], [-w, -h / 2], [w, -h / 2]])
    pts = np.array([[x, y, z] for x, y in tri for z in (-depth / 2, depth / 2)])
    return trimesh.convex.convex_hull(pts)


def revolve(profile, sections: int = 96) -> trimesh.Trimesh:
    """Revolve a closed ``(radius, height)`` profile about the y axis.

    The profile must start and end on the axis (radius 0) so the surface is
    closed; orientation is fixed so normals face outward.
    """
    prof = np.asarray(profile, dtype=float)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 3:
        msg = f"revolve profile must be a list of >= 3 [radius, height] pairs, got shape {prof.shape}"
        raise MeshError(msg)
    if np.any(prof[:, 0] < 0):
        msg = "revolve profile radii must be >= 0"
        raise MeshError(msg)
    if prof[0, 0] != 0 or prof[-1, 0] != 0:
        msg = "revolve profile must start and end on the axis (radius 0) to give a closed surface"
        raise MeshError(msg)
    m = trimesh.creation.revolve(prof, sections=int(sections))
    m = _z_up_to_y_up(m)
    if m.volume < 0:
        m.invert()
    return m


def torus_knot(p: int = 2, q: int = 3, radius: float = 1.0, tube: float = 0.3,
               segments: int = 400, sides: int = 24) -> trimesh.Trimesh:
    """A closed tube along a (p, q) torus knot: many overlapping refractive layers."""
    s = np.linspace(0, 2 * np.pi, int(segments), endpoint=False)
    r = radius * (0.5 * np.cos(q * s) + 1.0)
    c = np.stack([r * np.cos(p * s), r * np.sin(p * s), -0.5 * radius * np.sin(q * s)], axis=1)
    tangent = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    # a rotation-minimising-enough frame: project a fixed axis off the tangent
    ref = np.where(np.abs(tangent[:, 2:3]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]])
    normal = np.cross(tangent, np.cross(ref, tangent))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    binormal = np.cross(tangent, normal)
    a = np.linspace(0, 2 * np.pi, int(sides), endpoint=False)
    verts = (c[:, None] + tube * (np.cos(a)[None, :, None] * normal[:, None]
                                  + np.sin(a)[None, :, None] * binormal[:, None])).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    v00 = i * sides + j
    v01 = i * sides + (j + 1) % sides
    v10 = ((i + 1) % segments) * sides + j
    v11 = ((i + 1) % segments) * sides + (j + 1) % sides
    faces = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3),
                            np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    m = trimesh.Trimesh(verts, faces, process=True)
    if m.volume < 0:
        m.invert()
    return m


def _z_up_to_y_up(m: trimesh.Trimesh) -> trimesh.Trimesh:
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return m


GENERATORS = {
    "icosphere": icosphere,
    "shell": shell,
    "box": box,
    "cylinder": cylinder,
    "prism": prism,
    "revolve": revolve,
    "torus_knot": torus_knot,
}


def from_spec(spec: dict, base: Path | None = None) -> trimesh.Trimesh:
    """Build a mesh from a scene file's ``mesh`` table.

    ``{generator = NAME, ...parameters}`` or ``{file = PATH}`` (``.obj``,
    ``.ply``, ``.stl``; relative to the scene file).
    """
    spec = dict(spec)
    if "file" in spec:
        path = Path(spec.pop("file"))
        if not path.is_absolute() and base is not None:
            path = base / path
        if not path.exists():
            msg = f"mesh file not found: {path}"
            raise MeshError(msg)
        try:
            m = trimesh.load(path, force="mesh", process=True)
        except Exception as err:  # noqa: BLE001 - trimesh raises many types on corrupt files
            msg = f"cannot read mesh file {path}: {err}"
            raise MeshError(msg) from err
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            msg = f"mesh file {path} holds no triangles"
            raise MeshError(msg)
        return m
    name = spec.pop("generator", None)
    if name not in GENERATORS:
        msg = f"mesh needs 'file' or 'generator' in {sorted(GENERATORS)}, got {name!r}"
        raise MeshError(msg)
    try:
        return GENERATORS[name](**spec)
    except TypeError as err:
        msg = f"bad parameters for mesh generator {name!r}: {err}"
        raise MeshError(msg) from err


def problems(m: trimesh.Trimesh) -> list[str]:
    """What makes ``m`` unfit as a closed refractive surface (empty when fine)."""
    out = []
    if not np.all(np.isfinite(m.vertices)):
        out.append("vertices that are NaN or infinite")
    if not m.is_watertight:
        out.append("holes (the surface is not watertight)")
    if not m.is_winding_consistent:
        out.append("inconsistent face winding (flipped normals)")
    elif m.is_watertight and m.volume < 0:
        out.append("inward-facing normals (negative volume)")
    return out


def repair(m: trimesh.Trimesh) -> tuple[trimesh.Trimesh, list[str]]:
    """Try trimesh's repairs; return the mesh and a list of what was done."""
    m = m.copy()
    done = []
    before = len(m.faces)
    m.update_faces(m.nondegenerate_faces())
    m.merge_vertices()
    if len(m.faces) != before:
        done.append(f"removed {before - len(m.faces)} degenerate faces")
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        done.append("filled holes")
    if not m.is_winding_consistent or (m.is_watertight and m.volume < 0):
        trimesh.repair.fix_normals(m)
        done.append("fixed face winding and normal direction")
    return m, done


def check(m: trimesh.Trimesh, name: str, closed: bool, allow_repair: bool) -> tuple[trimesh.Trimesh, list[str]]:
    """Validate (and optionally repair) a mesh; raise MeshError if unusable.

    Parameters
    ----------
    closed : bool
        True for dielectrics, which need a closed outward-facing surface.
    allow_repair : bool
        The scene file's ``repair`` flag.
    """
    if not np.all(np.isfinite(m.vertices)):
        msg = f"object {name!r}: mesh has NaN or infinite vertices"
        raise MeshError(msg)
    if not closed:
        return m, []
    issues = problems(m)
    if not issues:
        return m, []
    if not allow_repair:
        msg = (f"object {name!r}: refractive mesh has {'; '.join(issues)}; a render would be "
               "silently wrong. Fix the mesh, or set repair = true in its [objects.mesh] table "
               "to let trimesh fill holes and fix normals.")
        raise MeshError(msg)
    fixed, done = repair(m)
    left = problems(fixed)
    if left:
        msg = f"object {name!r}: repair ({', '.join(done)}) left {'; '.join(left)}"
        raise MeshError(msg)
    return fixed, done
