"""``qian-diagonal``'s cost over its base, on the same acquisition: issue 31's "within 1.2x of its base".

Simulates one scene with ``qian-diagonal``'s backdrops (its base's row and column frames and the diagonal
families), then extracts it with the base alone (``qian-coherent`` by default, which reads the row and
column frames only) and with ``qian-diagonal`` (the base, then the cells' refit), alternating ``--repeats``
times in this process after one warm-up round each (the compiled kernels loaded), and prints each
extraction's seconds, each round's ratio and the median ratio.

    .venv/bin/python benchmarks/diagonal_overhead.py [--scene goblet] [--resolution 128] [--spp 16] [--workers 1]

The default is the size docs/methods/qian-diagonal.md profiles (128 x 128, n = 1024, 16 spp, one core);
``--resolution 512 --spp 64`` is the paper's scale.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from envmatte.extract.methods import get_method
from envmatte.extract.pipeline import extract
from envmatte.simulate.pipeline import simulate
from envmatte.simulate.scene import load_scene


def main(argv: list[str] | None = None) -> list[float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="goblet")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--n", type=int, default=1024, help="backdrop resolution")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=1, help="extraction threads (default 1)")
    args = parser.parse_args(argv)
    scene = load_scene(args.scene).override(resolution=args.resolution, backdrop_res=args.n, spp=args.spp,
                                            truth_spp=4)
    diagonal = get_method("qian-diagonal")
    base = diagonal.options()["base"]
    with tempfile.TemporaryDirectory() as tmp:
        plan = diagonal.make_plan(scene.n, scene.render["seed"])
        acq = simulate(scene, Path(tmp) / "acq", plan=plan, progress=False)
        print(f"{args.scene} {args.resolution} x {args.resolution}, n = {args.n}, {args.spp} spp: {plan.m} images, "
              f"{args.workers} worker(s); base {base}", flush=True)
        ratios = []
        for r in range(args.repeats + 1):
            took = {}
            for name in (base, "qian-diagonal"):
                t0 = time.perf_counter()
                m = extract(acq, method=name, progress=False, workers=args.workers)
                took[name] = time.perf_counter() - t0
            if r == 0:
                continue  # (the warm-up: the kernels' loading)
            ratios.append(took["qian-diagonal"] / took[base])
            print(f"round {r}: {base} {took[base]:.2f} s, qian-diagonal {took['qian-diagonal']:.2f} s "
                  f"({len(m.pixels)} px): {ratios[-1]:.3f}x", flush=True)
        print(f"median ratio {statistics.median(ratios):.3f}x over {len(ratios)} rounds "
              f"(min {min(ratios):.3f}x, max {max(ratios):.3f}x)")
    return ratios


if __name__ == "__main__":
    main()
