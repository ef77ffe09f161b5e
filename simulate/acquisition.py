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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import zarr

FORMAT = "envmatte-acquisition"
VERSION = 1
CHUNK = 32
FAMILIES = {"black", "solid", "stripes", "frequency", "checkerboard", "image"}


class AcquisitionError(ValueError):
    """An acquisition directory that is missing, malformed or inconsistent."""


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
        return zarr.open_array(str(p), mode="r") if p.exists() else None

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


def validate_manifest(m: dict, where: str) -> None:
    """Raise AcquisitionError naming the first problem in a manifest."""
    if m.get("format") != FORMAT:
        msg = f"{where}: not an envmatte acquisition (format={m.get('format')!r}, expected {FORMAT!r})"
        raise AcquisitionError(msg)
    if m.get("version") != VERSION:
        msg = f"{where}: acquisition format version {m.get('version')!r}, this envmatte reads version {VERSION}"
        raise AcquisitionError(msg)
    for key in ("width", "height", "channels", "n", "frames"):
        if key not in m:
            msg = f"{where}: manifest lacks {key!r}"
            raise AcquisitionError(msg)
    for i, e in enumerate(m["frames"]):
        fam = e.get("family")
        if fam not in FAMILIES:
            msg = f"{where}: frame {i} has unknown family {fam!r}; known: {sorted(FAMILIES)}"
            raise AcquisitionError(msg)
        need = {"stripes": ("axis", "level"), "frequency": ("axis", "k", "phase_setting", "phases_deg", "t", "N"),
                "checkerboard": ("size",)}.get(fam, ())
        missing = [k for k in need if k not in e]
        if missing:
            msg = f"{where}: frame {i} ({fam}) lacks {missing}"
            raise AcquisitionError(msg)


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
    return Acquisition(path, manifest, frames)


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
