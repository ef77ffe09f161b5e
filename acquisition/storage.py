"""Reading stored arrays so that a broken file is named: a truncated or corrupt chunk is an AcquisitionError.

zarr reports a damaged chunk with its codec's error (``Zstd decompression error``, a short read, a missing
chunk file), which says nothing of which acquisition, which array or which pixels. :class:`StoredArray`
wraps a read-only zarr array and turns any read failure into a message naming the file and the region.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envmatte.errors import AcquisitionError


def _region(key) -> str:
    key = key if isinstance(key, tuple) else (key,)
    parts = []
    for k in key:
        if isinstance(k, slice):
            parts.append(f"{'' if k.start is None else k.start}:{'' if k.stop is None else k.stop}")
        elif k is Ellipsis:
            parts.append("...")
        else:
            parts.append(str(k) if np.ndim(k) == 0 else f"[{len(k)} indices]")
    return "[" + ", ".join(parts) + "]"


class StoredArray:
    """A read-only zarr array (``shape``, ``chunks``, ``dtype``, slicing, ``np.asarray``) whose read errors
    name ``path`` and the region read."""

    def __init__(self, array, path: str | Path):
        self._array, self.path = array, Path(path)

    shape = property(lambda self: tuple(self._array.shape))
    chunks = property(lambda self: tuple(self._array.chunks))
    dtype = property(lambda self: self._array.dtype)
    ndim = property(lambda self: self._array.ndim)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key):
        try:
            return self._array[key]
        except (IndexError, TypeError):
            raise  # a caller's bad index is the caller's error
        except Exception as err:  # noqa: BLE001 - codecs and stores raise many types for a damaged chunk
            msg = (f"{self.path}: cannot read {_region(key)} ({type(err).__name__}: {err}); the file is truncated "
                   "or corrupt: copy it again, or capture or simulate it again")
            raise AcquisitionError(msg) from err

    def __array__(self, dtype=None, copy=None):
        a = self[...]
        return a if dtype is None else a.astype(dtype)

    def __repr__(self) -> str:
        return f"<StoredArray {self.path} shape={self.shape} dtype={self.dtype}>"
