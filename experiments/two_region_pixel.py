"""A Fig. 6-style panel: one two-region pixel's sources from ``qian`` and ``qian-diagonal`` against the truth.

Simulates a scene with ``qian-diagonal``'s backdrops (which hold ``qian``'s), extracts both methods from the
same acquisition, picks, among the ambiguous pixels whose truth holds exactly two regions (the second at least a fifth of the
first), the one the product of its marginals misplaces most (:func:`evaluate.separability.product_error`), and draws each transport over the backdrop:

    .venv/bin/python experiments/two_region_pixel.py --scene goblet-on-pan -o docs/figures/two-region-pixel.png
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envmatte.evaluate.separability import product_error, regions  # noqa: E402
from envmatte.extract.methods import get_method  # noqa: E402
from envmatte.extract.pipeline import extract  # noqa: E402
from envmatte.extract.separability import ambiguous  # noqa: E402
from envmatte.simulate.acquisition import open_acquisition  # noqa: E402
from envmatte.simulate.pipeline import simulate  # noqa: E402
from envmatte.simulate.scene import load_scene  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="goblet-on-pan")
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--n", type=int, default=128)
    parser.add_argument("--sigma", type=float, default=0.3)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("-o", "--output", type=Path, default=Path("two-region-pixel.png"))
    args = parser.parse_args()
    scene = load_scene(args.scene).override(resolution=args.resolution, backdrop_res=args.n, spp=args.spp,
                                            truth_spp=4, channels="mono")
    method = get_method("qian-diagonal")
    plan = method.plan(scene.n, scene.render["seed"], **method.capture_args({"sigma": args.sigma}))
    with tempfile.TemporaryDirectory() as tmp:
        acq = open_acquisition(simulate(scene, Path(tmp) / "a", plan=plan, method=method.name, progress=False))
        q = extract(acq, method="qian", threshold=0.1, progress=False)
        d = extract(acq, method="qian-diagonal", progress=False)
        T = acq.transport(0)
        amb = np.flatnonzero(ambiguous(q)[:, 0])
        # a clean case: exactly two regions in the truth, the second at least a fifth of the first
        Tc = T.tocsr()
        two = [i for i in amb if len(s := regions(Tc.data[Tc.indptr[q.pixels[i]]:Tc.indptr[q.pixels[i] + 1]],
                                                  Tc.indices[Tc.indptr[q.pixels[i]]:Tc.indptr[q.pixels[i] + 1]],
                                                  scene.n)) == 2 and s[1] >= 0.2 * s[0]]
        if not two:
            raise SystemExit("no ambiguous pixel with exactly two regions in the truth; try another scene or n")
        err = product_error(T, q.pixels[two], scene.n)
        i = two[int(np.nanargmax(err))]
        p = int(q.pixels[i])
        n = scene.n
        maps = {"truth (traced)": T[p].toarray().reshape(n, n),
                f"qian: rows x columns (misplaces {err.max():.0%} of the truth's weight on 8-texel cells)":
                    q.transport()[p].toarray().reshape(n, n),
                "qian-diagonal: refitted with the diagonal frames": d.transport()[p].toarray().reshape(n, n)}
    lit = np.argwhere(sum(np.abs(m) for m in maps.values()) > 0)
    (r0, c0), (r1, c1) = lit.min(0) - 3, lit.max(0) + 4
    fig, axes = plt.subplots(1, 3, figsize=(13, 5.2))
    top = max(m.max() for m in maps.values())
    for ax, (title, m) in zip(axes, maps.items(), strict=True):
        ax.imshow(m[max(r0, 0):r1, max(c0, 0):c1], cmap="magma", vmin=0, vmax=top, interpolation="nearest",
                  extent=(max(c0, 0) - 0.5, c1 - 0.5, r1 - 0.5, max(r0, 0) - 0.5))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("backdrop column")
    axes[0].set_ylabel("backdrop row")
    y, x = divmod(p, acq.shape[1])
    fig.suptitle(f"{args.scene}, pixel ({y}, {x}): {args.resolution} px, n = {n}, sigma = {args.sigma}, "
                 f"{args.spp} spp; {len(plan.frames)} images", fontsize=10)
    fig.tight_layout(rect=(0, 0.02, 1, 0.97))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}: pixel ({y}, {x})")


if __name__ == "__main__":
    main()
