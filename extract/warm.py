"""Compile the extraction's kernels once, into numba's cache on disk, before many processes need them.

Every numba kernel (``cache=True``) is compiled by the first process that calls it and loaded from
``__pycache__`` by the processes after it. A fresh checkout has no cache: a test suite, a sweep's process
pool or a Dask cluster then starts many processes that each compile the same kernels at once (on 2 cores,
the suite took 5:26 with an empty cache and 4:21 with a full one, run back to back). Here every
registered method extracts a tiny acquisition composed exactly by Eq. (1) (nothing rendered, so the
renderer is not needed), the methods shared out over a few processes, which is enough to compile each
kernel at the argument types an extraction gives it. A kernel called at other types later compiles then, as
without this step: the warm-up changes no result, only when the compiling happens.

``python -m envmatte.extract.warm [METHOD ...]``: ``run.sh`` runs it at every setup (a second or two once
the cache is full: only kernels whose code changed compile again).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from envmatte.acquisition import compose
from envmatte.acquisition import store as acquisition
from envmatte.cores import usable_cores
from envmatte.errors import EnvmatteError

#: The tiny acquisition: a backdrop of N x N texels (every built-in plan tiles it), H x W camera pixels.
N = 128
H, W = 8, 8
#: Colour channels see one display primary each; a mono channel all three alike.
MIX = {"mono": np.full(3, 1 / 3), "red": np.eye(3)[0], "green": np.eye(3)[1], "blue": np.eye(3)[2]}


def transport(n: int = N, h: int = H, w: int = W, seed: int = 0, mixtures: bool = True) -> sp.csr_matrix:
    """``rho W`` of ``h x w`` camera pixels on an ``n x n`` backdrop.

    Each pixel sees a rectangle of 2-6 texels a side that moves 2 texels from one pixel to the next (so
    neighbours' supports overlap, as on an object); with ``mixtures``, every third pixel also a second,
    smaller one elsewhere (a reflection and a refraction). Enough for each method to take the paths a real
    scene takes (neighbour passes, pairing, cells), not only the simplest.

    Returns
    -------
    csr_matrix, shape (h * w, n * n)
    """
    rng = np.random.default_rng(seed)
    T = np.zeros((h * w, n, n))
    for i in range(h * w):
        y, x = divmod(i, w)
        r, c = 16 + 2 * y + rng.integers(0, 2), 16 + 2 * x + rng.integers(0, 2)
        hr, hc = rng.integers(2, 7, 2)
        T[i, r:r + hr, c:c + hc] = rng.uniform(0.3, 0.9) / (hr * hc)
        if mixtures and i % 3 == 0:
            r2, c2 = r + n // 2, c + n // 3
            T[i, r2:r2 + 2, c2:c2 + 3] += rng.uniform(0.1, 0.4) / 6
    return sp.csr_matrix(T.reshape(h * w, -1))


def _frames(T: sp.csr_matrix, F: np.ndarray, entries: list[dict], n: int, channels) -> np.ndarray:
    """Eq. (1)'s ``F + T B`` of ``entries``, per channel: ``(P, channels, frames)``."""
    b = compose.group(entries, n)
    return np.stack([compose.compose(T, F, b, mix=MIX[c]) for c in channels], axis=1)


def composed(path: Path, entries: list[dict], n: int, channels: tuple[str, ...], mixtures: bool = True) -> Path:
    """An acquisition of ``entries`` through :func:`transport` (ambient 0.02), written to ``path``; its
    reference the monitor seen straight on (every pixel is the object's)."""
    P = H * W
    frames = _frames(transport(n, mixtures=mixtures), np.full(P, 0.02), entries, n, channels)
    ref_entries = [e for e in entries if e["family"] in acquisition.REFERENCE_FAMILIES]
    ref = _frames(sp.identity(n * n, format="csr")[:P], np.zeros(P), ref_entries, n, channels)
    return acquisition.write_acquisition(path, frames.reshape(H, W, len(channels), -1), entries, n,
                                         channels=channels, reference=ref.reshape(H, W, len(channels), -1),
                                         reference_entries=ref_entries)


def warm_method(name: str) -> tuple[str, float, str]:
    """Extract a tiny composed acquisition with method ``name``.

    Mono, or colour where the method reads colour, and without mixtures where the method refuses them (a
    single-image method's assumption): the first variant it accepts.

    Returns
    -------
    (name, seconds, what happened) : tuple
        ``what`` starts with ``compiled`` (its kernels compiled, or loaded where the cache had them), ``no
        plan``, ``refused both`` or ``failed`` (an error that is not a refusal: its type and message).
    """
    from .methods import get_method
    from .pipeline import extract

    t0 = time.perf_counter()
    try:
        plan = get_method(name).make_plan(N, 0)
    except (EnvmatteError, ValueError) as err:
        return name, time.perf_counter() - t0, f"no plan at n = {N}: {err}"
    said = ""
    with tempfile.TemporaryDirectory(prefix="envmatte-warm-") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (a tiny acquisition is thin evidence: what methods say of it is moot)
        for mixtures in (True, False):
            for channels in (("mono",), ("red", "green", "blue")):
                where = Path(tmp) / f"{'-'.join(channels)}-{mixtures}"
                try:
                    acq = acquisition.open_acquisition(composed(where, plan.frames, N, channels, mixtures))
                    extract(acq, method=name, mask="all", progress=False, workers=1)
                except EnvmatteError as err:  # (a method refuses what it cannot read: the next is tried)
                    said = str(err).splitlines()[0]
                    continue
                except Exception as err:  # noqa: BLE001 (reported with the others, not lost with the pool)
                    return name, time.perf_counter() - t0, f"failed: {type(err).__name__}: {err}"
                return name, time.perf_counter() - t0, (f"compiled ({len(channels)} channel(s)"
                                                        f"{'' if mixtures else ', no mixtures'})")
    return name, time.perf_counter() - t0, f"refused both: {said}"


def warm_methods(names: list[str]) -> list[tuple[str, float, str]]:
    """:func:`warm_method` of each of ``names`` in turn, in this process."""
    return [warm_method(name) for name in names]


def groups(entries: dict) -> list[list[str]]:
    """The methods ``entries`` (name -> entry) in groups, each run one after another in one process.

    A method whose parameter defaults to another of them (``qian-diagonal``'s ``base``; the first such
    parameter) joins that method's group, after it, so that the two do not compile the same kernels at once
    in two processes (measured: 17 s compiled twice on 2 cores). Largest groups first: a pool takes them in
    turn as its processes free up.
    """
    base = {name: next((p.default for p in e.parameters if isinstance(p.default, str) and p.default in entries
                        and p.default != name), None) for name, e in entries.items()}

    def chain(name: str) -> list[str]:  # name, its base, the base's base, ... (a cycle stops it)
        out = [name]
        while base[out[-1]] is not None and base[out[-1]] not in out:
            out.append(base[out[-1]])
        return out

    def root(name: str) -> str:  # the chain's end; in a cycle, its first member by name (the same for each)
        c = chain(name)
        return c[-1] if base[c[-1]] is None else min(c[c.index(base[c[-1]]):])

    out: dict[str, list[str]] = {}
    for name in entries:
        out.setdefault(root(name), []).append(name)
    return sorted((sorted(g, key=lambda m: len(chain(m))) for g in out.values()), key=len, reverse=True)


def warm(names=None, processes: int | None = None, log=print) -> list[tuple[str, float, str]]:
    """:func:`warm_method` of every registered method (or ``names``), in ``processes`` processes (default:
    the cores this process may use), a method and the one it builds on in one process (:func:`groups`).
    ``log`` gets a line per method and one for the whole; returns each method's ``(name, seconds, what)``."""
    from .methods import METHODS, get_method

    names = list(METHODS) if names is None else list(names)
    work = groups({name: get_method(name) for name in names})
    t0 = time.perf_counter()
    out = []
    if work:
        with ProcessPoolExecutor(min(processes or usable_cores(), len(work))) as pool:
            for done in pool.map(warm_methods, work):
                for name, seconds, what in done:
                    log(f"  {name}: {seconds:.1f} s, {what}")
                    out.append((name, seconds, what))
    log(f"the extraction's kernels in numba's cache: {time.perf_counter() - t0:.1f} s")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envmatte.extract.warm", description=__doc__.splitlines()[0])
    parser.add_argument("methods", nargs="*", help="registered methods (default: all)")
    parser.add_argument("--processes", type=int, default=None, help="default: every core")
    args = parser.parse_args(argv)
    got = warm(args.methods or None, args.processes)
    return 0 if all(what.startswith("compiled") for _, _, what in got) else 1


if __name__ == "__main__":
    sys.exit(main())
