"""Benchmark: where a method's extraction spends its time, by cProfile, on one tile of an acquisition.

The pixel solves normally run in worker threads or forked processes, which cProfile does not see; here
the extraction's pool is replaced by one that runs each batch at once in this thread, so the profile
holds every batch's solve (and the stages around it: mask, ``F``, ``rho``, a second pass). Only the
foreground pixels of the tile ``--tile Y0 Y1 X0 X1`` are extracted (default: the whole image).

    .venv/bin/python benchmarks/profile_tile.py ACQ --method wexler --tile 96 128 96 160

prints the extraction's seconds, then the ``--top`` functions by their own time, with their calls, their
share of the total and their time per call. The docs' profiles of ``wexler``, ``chuang`` and
``qian-coherent`` come from it (docs/methods/*.md, "Run-time").
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from concurrent.futures import Future

import numpy as np


class _Here:
    """A pool that runs each task when it is submitted, in the caller's thread (so cProfile sees it)."""

    def submit(self, fn, *args):
        done = Future()
        done.set_result(fn(*args))
        return done

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def main(argv=None) -> list[tuple[str, float]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("acquisition")
    ap.add_argument("--method", default="qian")
    ap.add_argument("--tile", nargs=4, type=int, metavar=("Y0", "Y1", "X0", "X1"))
    ap.add_argument("--top", type=int, default=12)
    args = ap.parse_args(argv)

    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract import stream
    from envmatte.extract.pipeline import extract

    acq = open_acquisition(args.acquisition)
    mask = stream.compute_mask(acq)
    if args.tile:
        y0, y1, x0, x1 = args.tile
        inside = np.zeros_like(mask)
        inside[y0:y1, x0:x1] = True
        mask &= inside
    real = stream._executor
    stream._executor = lambda workers, processes, solve: (_Here(), False)
    profile = cProfile.Profile()
    try:
        t = time.perf_counter()
        profile.enable()
        matte = extract(acq, method=args.method, mask=mask, progress=False, workers=1)
        profile.disable()
        took = time.perf_counter() - t
    finally:
        stream._executor = real
    print(f"{args.method}: {len(matte.pixels)} pixels in {took:.2f} s (profiled)")
    stats = pstats.Stats(profile)
    total = sum(v[2] for v in stats.stats.values())  # (the functions' own times)
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:args.top]
    print("| function | calls | own s | share | us per call |")
    print("|---|---|---|---|---|")
    out = []
    for (file, line, name), (_, calls, own, _, _) in rows:
        where = f"{file.rsplit('/', 1)[-1]}:{line}({name})" if line else name
        print(f"| {where} | {calls} | {own:.3f} | {own / total:.1%} | {1e6 * own / max(calls, 1):.1f} |")
        out.append((where, own / total))
    return out


if __name__ == "__main__":
    main()
