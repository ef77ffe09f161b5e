"""Locate a libLLVM that drjit's LLVM backend accepts (major version >= 16).

Mitsuba 3.9 / drjit 1.5 run their ``llvm_ad_*`` variants on a shared libLLVM
loaded at run time. Versions below 16 either are refused (14) or abort inside
code generation (15: ``Cannot select ... fmaximum``), so an old system LLVM
must be skipped, not merely found. drjit only looks where
``DRJIT_LIBLLVM_PATH`` points, so we set it before drjit is imported.

Run ``python -m simulate.llvm --install`` to install Debian's ``libllvm19``
when no suitable library exists (needs root and apt).
"""

from __future__ import annotations

import glob
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

MIN_MAJOR = 16
DEBIAN_PACKAGE = "libllvm19"

_SEARCH_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/usr/lib/llvm-*/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)
_NAME = re.compile(r"libLLVM(?:-(\d+)(?:\.\d+)*\.(?:so|dylib)(?:\.\d+)*|\.so\.(\d+)(?:\.\d+)*|\.(\d+)\.dylib)$")

INSTRUCTIONS = (
    "No libLLVM >= {min} was found; Mitsuba's llvm_ad_* variants need one.\n"
    "  Debian/Ubuntu: sudo apt-get install {pkg}   (or: python -m simulate.llvm --install as root)\n"
    "  macOS:         brew install llvm\n"
    "  elsewhere:     install LLVM >= {min} and set DRJIT_LIBLLVM_PATH=/path/to/libLLVM.so\n"
    "A GPU with CUDA uses the cuda_ad_* variants and needs no LLVM."
)


def llvm_major(path: str | os.PathLike) -> int | None:
    """Major LLVM version encoded in a library file name, or None."""
    m = _NAME.search(Path(path).name)
    if m is None:
        return None
    return int(next(g for g in m.groups() if g is not None))


def candidates() -> list[Path]:
    """All libLLVM files in the usual places, newest major version first."""
    found = {}
    for pattern in _SEARCH_DIRS:
        for d in glob.glob(pattern):
            for f in glob.glob(os.path.join(d, "libLLVM*")):
                major = llvm_major(f)
                if major is not None and os.path.exists(f):
                    found.setdefault(os.path.realpath(f), (major, Path(f)))
    return [p for _, p in sorted(found.values(), key=lambda mp: -mp[0])]


def find_libllvm() -> Path | None:
    """The libLLVM drjit should load: ``DRJIT_LIBLLVM_PATH`` if valid, else the newest >= 16."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and os.path.exists(env):
        major = llvm_major(env)
        if major is None or major >= MIN_MAJOR:
            return Path(env)
    for path in candidates():
        if llvm_major(path) >= MIN_MAJOR:
            return path
    return None


def configure() -> Path | None:
    """Point drjit at a suitable libLLVM (call before importing drjit)."""
    path = find_libllvm()
    if path is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = str(path)
    return path


def install() -> Path:
    """Install Debian's ``libllvm19`` if nothing suitable is present, then locate it.

    Raises
    ------
    RuntimeError
        With exact instructions when installation is impossible here.
    """
    path = find_libllvm()
    if path is not None:
        return path
    can_apt = shutil.which("apt-get") is not None and hasattr(os, "geteuid") and os.geteuid() == 0
    if not can_apt:
        raise RuntimeError(INSTRUCTIONS.format(min=MIN_MAJOR, pkg=DEBIAN_PACKAGE))
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-qq"], check=False, env=env)
    done = subprocess.run(["apt-get", "install", "-y", "-qq", DEBIAN_PACKAGE], env=env)
    path = find_libllvm()
    if done.returncode != 0 or path is None:
        raise RuntimeError(INSTRUCTIONS.format(min=MIN_MAJOR, pkg=DEBIAN_PACKAGE))
    return path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        path = install() if "--install" in argv else find_libllvm()
    except RuntimeError as err:
        print(err, file=sys.stderr)
        if shutil.which("nvidia-smi"):
            print("A CUDA GPU is present: continuing with the cuda_ad_* variants only.", file=sys.stderr)
            return 0
        return 1
    if path is None:
        print(INSTRUCTIONS.format(min=MIN_MAJOR, pkg=DEBIAN_PACKAGE), file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
