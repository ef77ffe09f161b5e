"""The sweep's content-addressed cache: every stage's result stored under a hash of what it depends on.

A stage (an acquisition, a matte, its metrics, its pictures) is an entry plus
a timing record beside it (``ENTRY.json``). A rerun finds both and does no
work; an interrupted or corrupt entry fails its check and is redone. Writes
are atomic (a temporary name, then a rename), so a killed run never leaves
a half-written entry that looks finished. A stage holds a lock on its entry
(``ENTRY.lock``, POSIX ``lockf``) while it checks and makes it, so two sweeps
sharing one cache never make the same entry twice: the second waits and finds
it done. The operating system drops the lock of a killed process.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

#: The packages whose source is part of every cache key: any edit invalidates cached results.
SOURCE_PACKAGES = ("envmatte.acquisition", "envmatte.simulate", "envmatte.extract", "envmatte.evaluate")


def digest(obj) -> str:
    """Content hash of a JSON-able object (the cache key of a stage)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:20]


def write_json(path: Path, obj) -> None:
    """Write JSON atomically."""
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, default=str))
    os.replace(tmp, path)


def read_json(path: Path):
    """The JSON in ``path``, or None when it is missing or unreadable."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


@contextlib.contextmanager
def locked(entry: Path):
    """Hold an exclusive lock on ``entry`` (another process waits here until it is released)."""
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): one sweep per cache
        yield
        return
    entry.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(entry.with_name(entry.name + ".lock"), os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def stage(entry: Path, make, check) -> tuple[float, bool]:
    """Run ``make(entry)`` unless ``entry`` holds a valid result; return (seconds, computed).

    A result is valid when ``check(entry)`` succeeds and its timing record
    exists; anything else (missing, interrupted, corrupt) is removed and redone.
    Another process making the same entry is waited for (:func:`locked`).
    """
    with locked(entry):
        return _stage(entry, make, check)


def _stage(entry: Path, make, check) -> tuple[float, bool]:
    record = entry.with_name(entry.name + ".json")
    info = read_json(record)
    if info is not None and entry.exists():
        try:
            check(entry)
            return float(info["seconds"]), False
        except Exception:  # noqa: BLE001 - any failure to read means the entry is corrupt
            pass
    for p in (entry, record):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    t0 = time.perf_counter()
    make(entry)
    seconds = time.perf_counter() - t0
    write_json(record, {"seconds": seconds})
    return seconds, True


def versions() -> dict:
    """Versions of envmatte (with a hash of its source) and of the libraries its numbers depend on."""
    import numpy
    import zarr

    from envmatte import __version__

    src = hashlib.sha256()
    for pkg in SOURCE_PACKAGES:
        for root in importlib.util.find_spec(pkg).submodule_search_locations:
            for f in sorted(Path(root).rglob("*.py")):
                src.update(f.read_bytes())
    out = {"envmatte": __version__, "source": src.hexdigest()[:16], "numpy": numpy.__version__,
           "zarr": zarr.__version__}
    try:
        import drjit
        import mitsuba

        out.update(mitsuba=mitsuba.__version__, drjit=drjit.__version__)
    except ImportError:
        pass
    return out


def code_digest(*functions) -> str:
    """Hash of the source files that define ``functions`` (a plug-in method's code is part of its cache keys).

    envmatte's own source is already in :func:`versions`; a user's method
    from a file or another package is not, so editing it must invalidate its
    cached mattes.
    """
    import inspect

    h = hashlib.sha256()
    for path in sorted({inspect.getsourcefile(f) or "" for f in functions}):
        h.update(path.encode())
        if path and Path(path).is_file():
            h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


def git_commit() -> str | None:
    """The commit of the checkout envmatte runs from, if it is one."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def acquisition_path(cache: Path, key: str) -> Path:
    """Where a sweep's cache keeps the acquisition of ``key`` (the cache's one layout: every reader asks here)."""
    return Path(cache) / "acquisitions" / key


def matte_path(cache: Path, key: str) -> Path:
    """Where a sweep's cache keeps the matte of ``key``."""
    return Path(cache) / "mattes" / f"{key}.zarr"


def metrics_path(cache: Path, key: str) -> Path:
    """Where a sweep's cache keeps the metrics of the matte ``key``."""
    return Path(cache) / "metrics" / f"{key}.metrics"
