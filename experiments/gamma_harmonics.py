"""What display gamma does to the frequency peaks: harmonics at 2f, 3f alias onto other rows.

A pixel that sees exactly one monitor row ``r`` (frequency ``f``) records the
row's pattern as the display emits it. With gamma 2.2 and no pre-compensation,
``((cos + 1) / 2) ** 2.2`` is a sum of harmonics ``h f``; sampled at ``N``
frames per period each lands at ``|h f mod N|`` folded about ``N / 2``, which
is another row's frequency. The DFT method then gives that row weight.
Pre-compensated patterns put the energy back into ``f`` alone.

    .venv/bin/python experiments/gamma_harmonics.py -o out/gamma-harmonics.png

Prints the largest peaks of the emitted signal's spectrum (the test
tests/test_colour.py::test_uncompensated_gamma_aliases_harmonics_onto_other_rows checks the
row weights the DFT method then recovers).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from simulate import backdrops, devices  # noqa: E402


def alias(freq: int, N: int) -> int:
    """Where a frequency lands when sampled at N frames per period (folded about N / 2)."""
    a = freq % N
    return min(a, N - a)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="backdrop resolution (k = 1)")
    ap.add_argument("--row", type=int, default=20, help="the row the pixel sees")
    ap.add_argument("--gamma", type=float, default=2.2)
    ap.add_argument("-o", "--output", default="out/gamma-harmonics.png")
    args = ap.parse_args()
    n, k = args.n, 1
    N = backdrops.period(n, k)
    f = backdrops.frequencies(n, k)
    t = np.arange(N)
    pattern = backdrops.frequency_table(n, k, [0.0], t, N)[args.row]  # the row's values, all frames
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, pre in zip(axes, (False, True), strict=True):
        d = {"gamma": args.gamma, "precompensate": pre, "black_level": 0.0, "bits": 0}
        emitted = devices.show(pattern, d)
        spec = np.abs(np.fft.rfft(emitted - emitted.mean())) / (N / 2)
        ax.stem(np.arange(len(spec)), spec, basefmt=" ", markerfmt=".")
        fr = int(f[args.row])
        marks = {f"f = {fr} (row {args.row})": fr}
        for h in (2, 3):
            a = alias(h * fr, N)
            if f.min() <= a <= f.max():
                marks[f"{h}f -> {a} (row {int(np.nonzero(f == a)[0][0])})"] = a
        for label, x in marks.items():
            ax.axvline(x, color="tab:red", ls=":", lw=1)
            ax.annotate(label, (x, 0.3), fontsize=7, rotation=90, ha="right", va="center")
        ax.axvspan(f.min(), f.max(), color="tab:green", alpha=0.06, label="the rows' band")
        ax.set_ylabel("amplitude")
        ax.set_ylim(0, 0.6)
        ax.set_title(f"gamma {args.gamma}, " + ("pre-compensated" if pre else "patterns shown as they are"), fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        peaks = {int(i): round(float(spec[i]), 4) for i in np.argsort(spec)[::-1][:4] if spec[i] > 1e-6}
        print(f"{'pre-compensated' if pre else 'as shown':>16}: largest peaks (frequency: amplitude) {peaks}")
    axes[-1].set_xlabel(f"frequency (cycles per N = {N} frames)")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
