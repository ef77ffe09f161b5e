"""Benchmark: transport mode against direct mode on one acquisition, side by side.

A 400-frame acquisition of the ``sphere`` scene at 256x256 px and 16 spp is
rendered in both modes in one run (machines are noisy: compare ratios, not
absolute times). Prints the times, their ratio, and how well the frames agree
(mean absolute difference and the mean over all pixels and frames).

    .venv/bin/python benchmarks/simulate_modes.py [--frames 400] [--resolution 256] [--spp 16]

Target (issue 2): transport at least 50x faster than direct at equal spp.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from envmatte.acquisition import backdrops, phases, plan
from envmatte.cores import usable_cores
from envmatte.simulate import modes
from envmatte.simulate.scene import load_scene


def frames_for(n: int, k: int, total: int) -> list[dict]:
    """A plan with ``total`` frames: calibration, stripes, then frequency frames."""
    fixed = 2 + 2 * backdrops.stripe_levels(n)
    M = (total - fixed) // (2 * phases.n_settings(k))
    p = plan.make_plan(n, k, sigma=M * phases.n_settings(k) / n, seed=0)
    return p.frames[:total]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="sphere")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--backdrop-res", type=int, default=256)
    ap.add_argument("--spp", type=int, default=16)
    args = ap.parse_args(argv)

    scene = load_scene(args.scene).override(resolution=args.resolution, backdrop_res=args.backdrop_res, spp=args.spp)
    entries = frames_for(scene.n, 2, args.frames)
    w, h = scene.resolution
    out, times, made = {}, {}, {}
    # warm-up: compile the kernels of both modes once, outside the timings
    small = entries[:2]
    modes.TransportMode(scene).write(small, np.empty((h, w, 1, len(small)), np.float32))
    modes.DirectMode(scene).write(small, np.empty((h, w, 1, len(small)), np.float32))
    for name in ("transport", "direct"):
        buf = np.empty((h, w, 1, len(entries)), np.float32)
        t0 = time.perf_counter()
        mode = modes.get_mode(name)(scene)
        mode.write(entries, buf)
        times[name] = time.perf_counter() - t0
        made[name] = mode
        out[name] = buf
    # composing alone (the trace done), on one thread and on every core: the same frames
    mode, compose_s = made["transport"], {}
    for threads in (1, usable_cores()):
        buf = np.empty_like(out["transport"])
        t0 = time.perf_counter()
        mode.write(entries, buf, threads=threads)
        compose_s[threads] = (time.perf_counter() - t0, np.array_equal(buf, out["transport"]))
    diff = np.abs(out["transport"] - out["direct"])
    # agreement in noise units: a second direct render of some frames with other seeds
    pick = np.linspace(0, len(entries) - 1, 8).astype(int)
    again = modes.DirectMode(scene, seed=scene.render["seed"] + 1)
    repeat = np.stack([again.render(plan.image(entries[i], scene.n), seed=10_000 + i) for i in pick], axis=-1)
    mse_dd = float(((repeat - out["direct"][..., pick]) ** 2).mean())
    mse_td = float(((out["transport"][..., pick] - out["direct"][..., pick]) ** 2).mean())
    print(f"scene={args.scene} frames={len(entries)} resolution={w}x{h} n={scene.n} spp={args.spp}")
    per = times["transport"] / len(entries) * 1e3
    print(f"transport mode: {times['transport']:8.2f} s  ({per:.2f} ms/frame, trace included)")
    print(f"direct mode:    {times['direct']:8.2f} s  ({times['direct'] / len(entries) * 1e3:.2f} ms/frame)")
    print(f"ratio direct / transport: {times['direct'] / times['transport']:.1f}x (target >= 50x)")
    (one, same1), (many, same) = compose_s[1], compose_s[max(compose_s)]
    print(f"composing the frames (trace done): 1 thread {one:.2f} s, {max(compose_s)} threads {many:.2f} s "
          f"({one / many:.2f}x); frames identical: {same1 and same}")
    print(f"agreement: mean |difference| {diff.mean():.4f}, means {out['transport'].mean():.4f} vs {out['direct'].mean():.4f}")
    print(f"  MSE transport vs direct {mse_td:.5f}; direct vs direct (new seeds) {mse_dd:.5f}: "
          f"ratio {mse_td / mse_dd:.2f} (about 1 when the modes differ by Monte Carlo noise only)")


if __name__ == "__main__":
    main()
