"""The acquisition format: frames plus a manifest (the contract with extract/).

An acquisition is a directory (see ``docs/acquisition-format.md``)::

    manifest.json     format, version, image size, channels, every frame's backdrop
    frames.zarr       float32 (height, width, channels, frames), chunked over pixels
    reference.zarr    optional: backdrop-only frames (no object), for the mask
    truth.zarr        optional (simulated): true transport, F, rho, mask, checkerboard renders
    preview.png

Frames are chunked ``(32, 32, channels, all frames)`` so a reader streams
pixel tiles with every frame of a pixel together. This module imports no
renderer: users writing acquisitions from photographs need only numpy and zarr.
"""

from __future__ import annotations

import json
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import zarr

from envmatte.errors import AcquisitionError

# the format's names and its checks live in .manifest; they are part of this module's interface too
from .manifest import FAMILIES, FORMAT, VERSION, validate_manifest  # noqa: F401
from .storage import StoredArray

CHUNK = 32
#: Families captured again without the object (reference.zarr): what the mask, F and rho need.
REFERENCE_FAMILIES = {"black", "solid", "stripes"}




def create_frames(path: Path, height: int, width: int, channels: int, frames: int):
    """An empty on-disk frame stack, chunked over pixels."""
    return zarr.open_array(
        store=str(path), mode="w", shape=(height, width, channels, frames), dtype="float32",
        chunks=(min(CHUNK, height), min(CHUNK, width), channels, max(1, frames)), fill_value=np.nan,
    )


def write_manifest(directory: Path, manifest: dict) -> None:
    """Write ``manifest.json`` atomically (temp file + rename)."""
    tmp = directory / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, default=_json_default))
    os.replace(tmp, directory / "manifest.json")


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    msg = f"cannot store {type(o).__name__} in a manifest"
    raise TypeError(msg)


def write_sparse(group, name: str, m: sp.csr_matrix) -> None:
    """Store a CSR matrix as three 1-D arrays plus its shape."""
    m = m.tocsr()
    g = group.create_group(name, overwrite=True)
    g.create_array("data", data=m.data.astype(np.float32))
    g.create_array("indices", data=m.indices.astype(np.int32))
    g.create_array("indptr", data=m.indptr.astype(np.int64))
    g.attrs["shape"] = list(m.shape)


def read_sparse(group, name: str) -> sp.csr_matrix:
    g = group[name]
    return sp.csr_matrix((g["data"][:], g["indices"][:], g["indptr"][:]), shape=tuple(g.attrs["shape"]))


@dataclass
class Acquisition:
    """An opened acquisition: manifest plus lazily read arrays."""

    path: Path
    manifest: dict
    frames: zarr.Array

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(height, width, channels)``."""
        return tuple(self.frames.shape[:3])

    @property
    def entries(self) -> list[dict]:
        return self.manifest["frames"]

    def select(self, **match) -> np.ndarray:
        """Indices of frames whose entries match all given key/values (e.g. ``family='frequency'``)."""
        return np.array([i for i, e in enumerate(self.entries)
                         if all(e.get(k) == v for k, v in match.items())], dtype=np.int64)

    @property
    def reference(self) -> zarr.Array | None:
        p = self.path / "reference.zarr"
        if not p.exists():
            return None
        try:
            return StoredArray(zarr.open_array(str(p), mode="r"), p)
        except Exception as err:  # noqa: BLE001 - zarr raises several types for a broken store
            msg = f"{p} is unreadable: {type(err).__name__}: {err}"
            raise AcquisitionError(msg) from err

    @property
    def truth(self):
        """The ground-truth group (simulated acquisitions only), else None."""
        p = self.path / "truth.zarr"
        return zarr.open_group(str(p), mode="r") if p.exists() else None

    def transport(self, channel: int = 0) -> sp.csr_matrix:
        """True transport ``T`` (pixels x texels) of a channel, from the ground truth."""
        if self.truth is None:
            msg = f"{self.path} has no ground truth (truth.zarr)"
            raise AcquisitionError(msg)
        return read_sparse(self.truth, f"transport/{self.manifest['channels'][channel]}")


def open_acquisition(path: str | os.PathLike) -> Acquisition:
    """Open and check an acquisition directory.

    Raises
    ------
    AcquisitionError
        If the directory, manifest or frames are missing, unreadable, or the
        manifest does not describe the frames.
    """
    path = Path(path)
    mpath = path / "manifest.json"
    if not mpath.is_file():
        msg = f"{path} is not an acquisition: no manifest.json"
        raise AcquisitionError(msg)
    try:
        manifest = json.loads(mpath.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        msg = f"{mpath} is corrupt: {err}"
        raise AcquisitionError(msg) from err
    validate_manifest(manifest, str(mpath))
    fpath = path / "frames.zarr"
    try:
        frames = zarr.open_array(str(fpath), mode="r")
    except Exception as err:  # noqa: BLE001 - zarr raises several types for a broken store
        msg = f"{fpath} is missing or unreadable: {err}"
        raise AcquisitionError(msg) from err
    expect = (manifest["height"], manifest["width"], len(manifest["channels"]), len(manifest["frames"]))
    if tuple(frames.shape) != expect:
        msg = (f"{path}: frames.zarr has shape {tuple(frames.shape)} but the manifest describes "
               f"(height, width, channels, frames) = {expect}")
        raise AcquisitionError(msg)
    return Acquisition(path, manifest, StoredArray(frames, fpath))


def write_acquisition(directory: str | os.PathLike, frames, entries: list[dict], n: int,
                      channels=("mono",), reference=None, reference_entries=None,
                      overwrite: bool = False, **meta) -> Path:
    """Write an acquisition from in-memory frames, e.g. photographs of a real object.

    Parameters
    ----------
    directory : path
        Acquisition directory to create (appears only when complete).
    frames : array_like, shape (height, width, channels, frames) or (height, width, frames)
        Linear intensities, one frame per entry (undo the camera's gamma first).
    entries : list of dict
        What backdrop each frame showed (see ``docs/acquisition-format.md``);
        e.g. the ``frames`` of :func:`acquisition.plan.make_plan`.
    n : int
        Monitor resolution the backdrops were drawn at.
    reference, reference_entries : optional
        Frames of the same backdrops without the object (for the mask).
    **meta
        Extra manifest keys (``camera``, ``provenance``, ...).

    Raises
    ------
    AcquisitionError
        If the frames and entries disagree, or the frames hold NaN or Inf.
    """
    directory = Path(directory)
    frames = _as_stack(frames, len(channels), "frames")
    if frames.shape[3] != len(entries):
        msg = f"{frames.shape[3]} frames but {len(entries)} entries describe them"
        raise AcquisitionError(msg)
    h, w = frames.shape[:2]
    manifest = {"format": FORMAT, "version": VERSION, "width": w, "height": h, "channels": list(channels),
                "n": int(n), "frames": [dict(e, index=i) for i, e in enumerate(entries)], **meta}
    if reference is not None:
        reference = _as_stack(reference, len(channels), "reference")
        if reference_entries is None or reference.shape[3] != len(reference_entries):
            msg = "reference frames need one reference_entries item each"
            raise AcquisitionError(msg)
        if reference.shape[:3] != frames.shape[:3]:
            msg = f"reference frames are {reference.shape[:3]}, frames are {frames.shape[:3]}"
            raise AcquisitionError(msg)
        manifest["reference"] = [dict(e, index=i) for i, e in enumerate(reference_entries)]
    validate_manifest(manifest, str(directory))
    if directory.exists() and not overwrite:
        msg = f"{directory} already exists; pass overwrite=True to replace it"
        raise FileExistsError(msg)
    directory.parent.mkdir(parents=True, exist_ok=True)
    with staged(directory, overwrite) as tmp:
        create_frames(tmp / "frames.zarr", h, w, len(channels), frames.shape[3])[:] = frames
        if reference is not None:
            create_frames(tmp / "reference.zarr", h, w, len(channels), reference.shape[3])[:] = reference
        write_manifest(tmp, manifest)
    return directory


def _as_stack(frames, channels: int, what: str) -> np.ndarray:
    a = np.asarray(frames, dtype=np.float32)
    if a.ndim == 3 and channels == 1:
        a = a[:, :, None, :]
    if a.ndim != 4 or a.shape[2] != channels:
        msg = f"{what} must have shape (height, width, {channels}, frames), got {a.shape}"
        raise AcquisitionError(msg)
    bad = ~np.isfinite(a)
    if bad.any():
        y, x, c, f = np.argwhere(bad)[0]
        msg = f"{what} hold {int(bad.sum())} NaN or Inf values (first at pixel ({y}, {x}), channel {c}, frame {f})"
        raise AcquisitionError(msg)
    return a


@contextmanager
def staged(final: str | os.PathLike, overwrite: bool, tag: str = "partial", make: bool = True):
    """A temporary folder beside ``final`` to write a result into: moved into place (:func:`commit`) when the
    block finishes, removed when anything in it fails (a full disk, an interrupt), so a failure never leaves a
    partial result under the final name nor touches the one already there.

    ``make``: create the folder (False: the block creates it, e.g. by copying or by a zarr group).
    """
    final = Path(final)
    tmp = final.with_name(f".{final.name}.{tag}-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        if make:
            tmp.mkdir(parents=True)
        yield tmp
        commit(tmp, final, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def commit(tmp: Path, final: Path, overwrite: bool) -> None:
    """Move a finished acquisition into place; never clobber existing work unasked."""
    if final.exists():
        if not overwrite:
            msg = f"{final} already exists; pass --overwrite to replace it"
            raise FileExistsError(msg)
        old = final.with_name(final.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old)
    else:
        os.replace(tmp, final)
