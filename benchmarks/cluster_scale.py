"""Benchmark: a 2048 x 2048 camera capture extracted on a local Dask cluster of 1, 2 and 8 workers (issue 31).

The capture is written tile by tile (32 x 32 pixels, every frame of ``qian``'s plan at n = 1024: 226 frames
and the 22 references), never whole in memory: 3.8 GB of frames at 2048 x 2048. Its object is synthetic and
separable, so that composing it costs seconds, not a Mitsuba trace of 4 million pixels: a glass disc in the
middle of the image (radius ``--radius`` of the image side) that shows each pixel an inverted, magnified and
blurred spot of the monitor (a Gaussian row and column marginal whose width grows towards the rim, from 1 to
4 texels; ``rho`` 0.85), and around it the monitor seen directly (one texel per 2 x 2 pixels).

Each worker count gets a fresh ``LocalCluster`` of single-threaded worker processes (as
``docs/extraction.md#on-a-cluster`` tells a user to start them), extracts the acquisition with
``extract(..., scheduler=client)`` and prints: the wall time, the client's and each worker's peak resident
memory (``VmHWM``), and the task stream's busy seconds. Eight workers on a 2-core machine share its
cores; the line "8 (projected)" schedules the 1-worker run's measured task times on eight cores (longest
first, each task to the earliest free worker) and adds the run's time outside tasks (mask reading on the
client's side, noise estimate, gathering): what eight cores would take, from measured parts.

    .venv/bin/python benchmarks/cluster_scale.py [--resolution 2048] [--radius 0.15] [--workers 1 2 8]
    .venv/bin/python benchmarks/cluster_scale.py --keep DIR   # keep the capture (a rerun with it reuses it)
    .venv/bin/python benchmarks/cluster_scale.py --local      # and each worker count's run without a cluster
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp


def _gauss(centre: np.ndarray, width: np.ndarray, n: int, reach: int = 8) -> sp.csr_matrix:
    """Rows of Gaussian weights over ``n`` lines (each summing to 1), centred at ``centre`` (texels)."""
    off = np.arange(-reach, reach + 1)
    lines = np.floor(centre)[:, None].astype(int) + off
    wts = np.exp(-0.5 * ((lines + 0.5 - centre[:, None]) / width[:, None]) ** 2)
    wts[(lines < 0) | (lines >= n)] = 0.0
    wts /= wts.sum(axis=1, keepdims=True)
    P = len(centre)
    return sp.csr_matrix((wts.ravel(), np.clip(lines, 0, n - 1).ravel(), np.arange(0, P * len(off) + 1, len(off))),
                         shape=(P, n))


def margins(y: np.ndarray, x: np.ndarray, res: int, n: int, radius: float, direct: bool = False) -> sp.csr_matrix:
    """``[rho, rho W_row, rho W_col]`` (``(P, 1 + 2n)``, :func:`acquisition.compose.marginal_operators`'s
    layout) of pixels ``(y, x)``: the disc's refraction, or (``direct``, and outside the disc) the monitor."""
    c = (res - 1) / 2
    u, v = (x - c) / (radius * res), (y - c) / (radius * res)
    r2 = u**2 + v**2
    inside = (r2 < 1.0) & (not direct)
    row = np.where(inside, n / 2 - 0.45 * n * v * (1 + 0.3 * r2), (y + 0.5) * n / res)
    col = np.where(inside, n / 2 - 0.45 * n * u * (1 + 0.3 * r2), (x + 0.5) * n / res)
    width = np.where(inside, 1.0 + 3.0 * r2, 0.3)
    rho = np.where(inside, 0.85, 1.0)
    Wr = sp.diags(rho) @ _gauss(np.clip(row, 0, n - 1e-6), width, n)
    Wc = sp.diags(rho) @ _gauss(np.clip(col, 0, n - 1e-6), width, n)
    return sp.hstack([sp.csr_matrix(rho[:, None]), Wr, Wc], format="csr")


def write_capture(path: Path, res: int, n: int, radius: float, seed: int = 0) -> Path:
    """The capture (module docstring), written tile by tile into ``path``."""
    from tqdm.auto import tqdm

    from envmatte.acquisition import compose, store
    from envmatte.extract.methods import get_method

    entries = get_method("qian").make_plan(n, seed).frames
    ref_entries = [e for e in entries if e["family"] in store.REFERENCE_FAMILIES]
    manifest = {"format": store.FORMAT, "version": store.VERSION, "width": res, "height": res,
                "channels": ["mono"], "n": n, "frames": [dict(e, index=i) for i, e in enumerate(entries)],
                "reference": [dict(e, index=i) for i, e in enumerate(ref_entries)],
                "provenance": {"benchmark": "cluster_scale.py", "radius": radius}}
    store.validate_manifest(manifest, str(path))
    b, b_ref = compose.group(entries, n), compose.group(ref_entries, n)
    with store.staged(path, overwrite=False) as tmp:
        frames = store.create_frames(tmp / "frames.zarr", res, res, 1, len(entries))
        ref = store.create_frames(tmp / "reference.zarr", res, res, 1, len(ref_entries))
        chunk = store.CHUNK
        tiles = [(y0, x0) for y0 in range(0, res, chunk) for x0 in range(0, res, chunk)]
        for y0, x0 in tqdm(tiles, desc="writing the capture", unit="tile"):
            y, x = (a.ravel().astype(float) for a in np.mgrid[y0:y0 + chunk, x0:x0 + chunk])
            F = np.full(len(y), 0.01)
            frames[y0:y0 + chunk, x0:x0 + chunk] = compose.compose(
                None, F, b, margins(y, x, res, n, radius)).reshape(chunk, chunk, 1, -1)
            ref[y0:y0 + chunk, x0:x0 + chunk] = compose.compose(
                None, F, b_ref, margins(y, x, res, n, radius, direct=True)).reshape(chunk, chunk, 1, -1)
        store.write_manifest(tmp, manifest)
    return path


def _peak_mb() -> float:
    """This process's peak resident memory (MB): ``VmHWM``, which starts again at an ``exec`` (``ru_maxrss``
    keeps the forking parent's, so that every worker spawned by a grown client reported the client's)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def projected(durations: list[float], workers: int) -> float:
    """The makespan of ``durations`` on ``workers`` (longest first, each to the earliest free worker)."""
    free = [0.0] * workers
    for d in sorted(durations, reverse=True):
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def run(acq: Path, workers: int, method: str) -> dict:
    """Extract ``acq`` on a fresh local cluster of ``workers`` single-threaded processes."""
    from dask.distributed import Client, LocalCluster

    from envmatte.extract.pipeline import extract

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      memory_limit=0) as cl, Client(cl) as client:
        with _task_stream(client) as ts:
            t0 = time.perf_counter()
            matte = extract(acq, method=method, progress=False, scheduler=client)
            wall = time.perf_counter() - t0
        peaks = client.run(_peak_mb)
    tasks = [sum(s["stop"] - s["start"] for s in t["startstops"] if s["action"] == "compute") for t in ts.data]
    return {"workers": workers, "wall_s": wall, "pixels": int(matte.pixels.size), "tasks": len(tasks),
            "client_peak_mb": _peak_mb(),
            "task_s": sum(tasks), "durations": tasks, "worker_peak_mb": sorted(peaks.values()),
            "low_confidence": float(matte.low_confidence.mean()), "seconds": matte.meta["seconds"]}


def run_here(acq: Path, workers: int, method: str) -> dict:
    """Extract ``acq`` on this machine's ``workers`` cores, no cluster (in a child process: its own peak)."""
    code = ("import json, resource, sys, time; from envmatte.extract.pipeline import extract; t = time.perf_counter(); "
            f"m = extract({str(acq)!r}, method={method!r}, progress=False, workers={workers}); "
            "print(json.dumps({'wall_s': time.perf_counter() - t, 'pixels': int(m.pixels.size), "
            "'peak_mb': int(open('/proc/self/status').read().split('VmHWM:')[1].split()[0]) / 1024}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return {"workers": workers, **json.loads(out.splitlines()[-1])}


def _task_stream(client):
    from dask.distributed import get_task_stream

    return get_task_stream(client)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", type=int, default=2048)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--radius", type=float, default=0.15, help="the disc's radius, a fraction of the image side")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 8])
    ap.add_argument("--method", default="qian")
    ap.add_argument("--keep", type=Path, help="keep the capture here (reused when it exists)")
    ap.add_argument("--local", action="store_true",
                    help="also extract without a cluster on as many cores (a child process each): the overhead")
    ap.add_argument("--child", nargs=3, metavar=("ACQ", "WORKERS", "METHOD"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run(Path(args.child[0]), int(args.child[1]), args.child[2])))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        acq = (args.keep or Path(tmp)) / f"disc-{args.resolution}-{args.n}"
        t0 = time.perf_counter()
        if not acq.exists():
            write_capture(acq, args.resolution, args.n, args.radius)
        print(f"capture {args.resolution} x {args.resolution}, n = {args.n}: {acq} "
              f"({time.perf_counter() - t0:.1f} s to write; client peak so far {_peak_mb():.0f} MB)", flush=True)
        rows = []
        for w in args.workers:
            # each worker count's client in a child process of its own (its peak memory its own)
            out = subprocess.run([sys.executable, __file__, "--child", str(acq), str(w), args.method],
                                 capture_output=True, text=True, check=True).stdout
            r = json.loads(out.splitlines()[-1])
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "durations"}), flush=True)
        one = next((r for r in rows if r["workers"] == 1), rows[0])
        outside = one["wall_s"] - one["task_s"] / one["workers"]
        print(f"\n{args.method}, {one['pixels']} foreground pixels, {one['tasks']} tasks\n")
        print("| workers | wall (s) | speed-up | task seconds | peak per worker (MB) | client peak (MB) |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['workers']} | {r['wall_s']:.1f} | {one['wall_s'] / r['wall_s']:.2f}x | {r['task_s']:.1f} | "
                  f"{max(r['worker_peak_mb']):.0f} | {r['client_peak_mb']:.0f} |")
        p8 = outside + projected(one["durations"], 8)
        print(f"| 8 (projected) | {p8:.1f} | {one['wall_s'] / p8:.2f}x | {one['task_s']:.1f} | "
              f"{max(one['worker_peak_mb']):.0f} | {one['client_peak_mb']:.0f} |")
        if args.local:
            print("\n| cores, no cluster | wall (s) | the cluster's over it | peak (MB) |\n|---|---|---|---|")
            for r in (r for r in rows if r["workers"] <= (os.cpu_count() or 1)):
                here = run_here(acq, r["workers"], args.method)
                print(f"| {r['workers']} | {here['wall_s']:.1f} | {r['wall_s'] / here['wall_s']:.2f}x | "
                      f"{here['peak_mb']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
