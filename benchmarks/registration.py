"""How fast and how well ``envmatte import`` registers a shaken camera: random rigs, each photo's offset against
the photographer's own.

The sphere (64 x 64 camera, n = 128, ``qian``'s slides at k = 2, sigma = 0.2, 8-bit for gamma 2.2) is
photographed through random rigs drawn as ``tests/test_rig.py`` draws them (blur to 1 px, vignetting,
flicker, a non-uniform monitor, noise, JPEG for half), with shake of 0.3 to 0.6 px. Each capture is imported
(the object pass), timed, and its measured offsets compared with the rig's: the rms error of the pattern
photos and of the solid photos, each group about its own median (each is measured in a frame of its own before
the tie), and of all of them about one median (the tie included), with how many photos each group measured.

    .venv/bin/python benchmarks/registration.py [--rigs 8] [--resolution 64]

Prints one line per rig and a summary row (means over the rigs) as a Markdown table.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from envmatte.acquisition import seeds
from envmatte.acquisition.store import open_acquisition
from envmatte.capture.importer import import_capture
from envmatte.capture.slides import read_capture_manifest, write_backdrops
from envmatte.extract.methods import get_method
from envmatte.simulate import rig
from envmatte.simulate.photograph import photograph
from envmatte.simulate.pipeline import simulate
from envmatte.simulate.scene import load_scene
from envmatte.simulate.transport import transports

PARAMS = {"k": 2, "sigma": 0.2}
GAMMA = 2.2
DISPLAY = {"gamma": GAMMA, "bits": 0, "black_level": 0.0, "precompensate": False}
NOISY = {"shot_noise": True, "read_noise": 5.0, "full_well": 20000.0, "exposure": 1.0, "saturate": True, "bits": 0}


def random_rig(seed: int) -> dict:
    """``tests/test_rig.py``'s random rig, with shake of 0.3 to 0.6 px (the test's reaches 0.3)."""
    g = np.random.default_rng(seed)
    kw = {"rig": {"blur": float(g.uniform(0, 1.0)), "shake": float(g.uniform(0.3, 0.6)),
                  "vignetting": float(g.uniform(0, 0.4)), "flicker": float(g.uniform(0, 0.02)),
                  "nonuniformity": float(g.uniform(0, 0.15))},
          "display": dict(DISPLAY, gamma=float(g.uniform(2.0, 2.5)), black_level=float(g.uniform(0, 0.005))),
          "sensor": dict(NOISY, full_well=float(g.uniform(5000, 40000)), seed=seed),
          "gain": float(g.uniform(0.4, 0.9)), "bits": 8, "seed": seed, "camera_gamma": GAMMA}
    if g.random() < 0.5:
        kw.update(camera_gamma="srgb", names="{:04d}.jpg", quality=int(g.integers(85, 96)))
    return kw


def _rms(e: np.ndarray) -> float:
    """The rms of the measured offsets' errors about their median per axis (NaN when none was measured)."""
    e = e[:, np.isfinite(e).any(axis=0)]
    if not e.size:
        return float("nan")
    e = e - np.nanmedian(e, axis=0)
    return float(np.sqrt(np.nanmean(e**2)))


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rigs", type=int, default=8)
    ap.add_argument("--resolution", type=int, default=64)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        res = args.resolution
        scene = load_scene("sphere").override(resolution=res, backdrop_res=2 * res, spp=8, truth_spp=4,
                                              channels="mono")
        method = get_method("qian")
        plan = method.plan(scene.n, scene.render["seed"], **method.capture_args(PARAMS))
        acq = open_acquisition(simulate(scene, root / "sim", plan=plan, method="qian", progress=False))
        T = transports(acq)
        bd = write_backdrops(root / "bd", method, n=scene.n, seed=scene.render["seed"], display_gamma=GAMMA, bits=8,
                             **PARAMS)
        slides = read_capture_manifest(bd / "manifest.json")["passes"]["object"]
        solid = np.array([s["role"] == "response" or s.get("entry", {}).get("family") in ("solid", "black")
                          for s in slides])
        rows = []
        for seed in range(args.rigs):
            kw = random_rig(seed)
            shots = root / f"rig-{seed}" / "object"  # (the photographer seeds its offsets with the folder name)
            photograph(T, bd, [s["file"] for s in slides], shots, **kw)
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # (a clipped pixel's warning, say)
                a = open_acquisition(import_capture(shots, root / f"acq-{seed}", bd / "manifest.json"))
            seconds = time.perf_counter() - t
            reg = a.manifest["capture"]["order_check"]["object"]["registration"]
            got = np.array([[np.nan if v is None else v for v in o] for o in reg["offsets"]])
            truth = rig.offsets(rig.check_rig(kw["rig"]), len(slides),
                                np.random.default_rng(seeds.derive(seed, "photograph", "object")))
            err = got - truth
            row = {"rig": seed, "shake": kw["rig"]["shake"], "blur": kw["rig"]["blur"], "seconds": seconds,
                   "pattern_rms": _rms(err[~solid]), "solid_rms": _rms(err[solid]), "all_rms": _rms(err),
                   "pattern_measured": int(np.isfinite(got[~solid]).any(axis=1).sum()),
                   "solid_measured": int(np.isfinite(got[solid]).any(axis=1).sum())}
            rows.append(row)
            print(row, flush=True)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows + [{k: "mean" if k == "rig" else float(np.mean([r[k] for r in rows])) for k in keys}]:
        print("| " + " | ".join(f"{r[k]:.3f}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    return rows


if __name__ == "__main__":
    main()
