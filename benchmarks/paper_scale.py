"""Benchmark: one scene at the paper's scale end to end, the CS method beside the DFT method (issue 12).

Simulates ``goblet`` (512 x 512 camera, n = 1024, k = 2, sigma = 0.1, 64 spp, truth 64 spp unless told),
then the DFT method's full-sampling acquisition from the same traced transport (``simulate(reuse=...)``:
only its frames are new), and extracts each method in its own child process (so each one's peak memory is
its own), alternating the methods ``--repeats`` times so a slow spell of the machine falls on all of them.
Prints the simulation's stages (trace, frames, references, ground truth) and, per method: mask, solve and
write seconds (and ``load``: the compiled kernels' start-up, once per process, apart from the
solve), pixels per second, peak memory (RSS), the checkerboard
MSE, the low-confidence fraction and the mean relative residual (so no speed-up hides a change of result),
and each round's ratio of every method's solve to the DFT
method's. The number issue 12 quotes; ``extract_throughput.py`` keeps the per-pixel solver comparison.

    .venv/bin/python benchmarks/paper_scale.py [--scene goblet] [--resolution 512] [--repeats 1] [METHOD ...]
    .venv/bin/python benchmarks/paper_scale.py --keep DIR     # keep the acquisitions (a rerun with it reuses them)

``--in-process`` extracts in this process instead of a child per method (the smoke test's: peak memory is then
this process's, not each method's own).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Methods timed by default (``qian-coherent``: 33 s at this scale since issue 31, 707 s before).
DEFAULT = ("qian", "dft", "qian-coherent")


def child(method: str, acq_path: str, out: str, workers: int | None) -> None:
    """Extract, write and score one matte; print one JSON line (run in a fresh process)."""
    print(json.dumps(extract_one(method, acq_path, out, workers)))


def extract_one(method: str, acq_path: str, out: str, workers: int | None) -> dict:
    """Extract, write and score one matte: its seconds by stage, pixels, images, MSE, low-confidence share,
    mean residual and this process's peak memory."""
    from envmatte.acquisition.store import open_acquisition
    from envmatte.evaluate.metrics import composite_errors
    from envmatte.extract.pipeline import extract

    acq = open_acquisition(acq_path)
    t0 = time.perf_counter()
    matte = extract(acq, method=method, progress=False, workers=workers)
    t1 = time.perf_counter()
    matte.save(out, overwrite=True)
    t2 = time.perf_counter()
    mse = float(sum(composite_errors(matte, acq, acq.truth["mask"][:])) / len(acq.manifest["truth"]["checkerboards"]))
    sec = matte.meta["seconds"]
    return {"mask": sec["mask"], "load": sec.get("load", 0.0), "solve": sec["solve"], "write": t2 - t1,
            "total": t2 - t0,
            "pixels": len(matte.pixels), "images": int(matte.meta.get("m", 0)), "mse": mse,
            "low": float(matte.low_confidence.mean()) if len(matte.pixels) else 0.0,
            "residual": float(matte.residual.mean()) if len(matte.pixels) else 0.0,
            "peak_gb": _peak_gb()}


def _peak_gb() -> float:
    """This process's peak resident memory (GiB): Linux's ``VmHWM``, which belongs to the process's own
    address space; ``ru_maxrss`` keeps the parent's high-water mark across fork and exec, so a child of a
    parent that simulated first (1.2 GB) reported the parent's peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def simulate_all(args, root: Path, methods) -> dict:
    """Each method's acquisition: the first simulated in full (timed), the others from its traced transport."""
    from envmatte.extract.methods import get_method
    from envmatte.simulate.pipeline import simulate
    from envmatte.simulate.scene import load_scene

    scene = load_scene(args.scene).override(resolution=args.resolution, backdrop_res=args.n, spp=args.spp,
                                            truth_spp=args.truth_spp)  # k and sigma are the plan's (_capture)
    paths, first = {}, None
    for name in methods:
        paths[name] = root / name
        if paths[name].exists():
            print(f"{name}: reusing {paths[name]}")
        else:
            plan = get_method(name).make_plan(scene.n, scene.render["seed"], **_capture(name, args))
            t0 = time.perf_counter()
            simulate(scene, paths[name], plan=plan, method=name, progress=False, reuse=first)
            stages = json.loads((paths[name] / "manifest.json").read_text())["provenance"].get("seconds", {})
            what = "from the same transport" if first else "simulated"
            print(f"{name}: {plan.m} images {what} in {time.perf_counter() - t0:.1f} s ("
                  + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items()) + ")", flush=True)
        first = first or paths[name]
    return paths


def _capture(name: str, args) -> dict:
    from envmatte.extract.methods import get_method

    declared = {p.name for p in get_method(name).parameters if p.stage == "capture"}
    return {key: getattr(args, key) for key in ("k", "sigma") if key in declared}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("methods", nargs="*", default=list(DEFAULT), help=f"registry names (default: {' '.join(DEFAULT)})")
    ap.add_argument("--scene", default="goblet")
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--k", type=int, default=2)
    ap.add_argument("--sigma", type=float, default=0.1)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--truth-spp", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None, help="extraction threads (default: all cores)")
    ap.add_argument("--keep", type=Path, default=None, help="keep (or reuse) the acquisitions in this folder")
    ap.add_argument("--in-process", action="store_true",
                    help="extract in this process, not in a child each (peak memory is then this process's)")
    ap.add_argument("--child", nargs=3, metavar=("METHOD", "ACQ", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(*args.child, args.workers)
        return
    from envmatte.evaluate.tables import fixed_row, heading

    methods = list(dict.fromkeys(args.methods))
    with tempfile.TemporaryDirectory(prefix="envmatte-paper-scale-") as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        paths = simulate_all(args, root, methods)
        print(f"{args.scene} {args.resolution} x {args.resolution}, n = {args.n}, k = {args.k}, "
              f"sigma = {args.sigma}, {args.spp} spp\n")
        widths = [5, -14, 6, 7, 6, 8, 7, 7, 7, 8, 8, 8, None]
        print(fixed_row(["round", "method", "images", "mask s", "load s", "solve s", "write s", "px/s", "peak GB",
                         heading("mse"), "low conf", "residual", " solve / dft"], widths))
        for r in range(args.repeats):
            rows = {}
            for name in methods:
                matte = str(Path(tmp) / f"{name}.zarr")
                if args.in_process:
                    rows[name] = extract_one(name, str(paths[name]), matte, args.workers)
                    continue
                cmd = [sys.executable, __file__, "--child", name, str(paths[name]), matte]
                if args.workers:
                    cmd += ["--workers", str(args.workers)]
                out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
                rows[name] = json.loads(out.strip().splitlines()[-1])
            base = rows.get("dft", {}).get("solve")
            for name, x in rows.items():
                ratio = f" {x['solve'] / base:.2f}x" if base else " -"
                print(fixed_row([r + 1, name, x["images"], x["mask"], x["load"], x["solve"], x["write"],
                                 x["pixels"] / x["solve"], x["peak_gb"], x["mse"], x["low"], x["residual"], ratio], widths,
                                [None, None, None, ".1f", ".2f", ".1f", ".1f", ".0f", ".2f", ".5f", ".3f", ".5f", None]),
                      flush=True)


if __name__ == "__main__":
    main()
