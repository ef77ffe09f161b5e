"""Issue 14's tables from a ``sweeps/diagonal*.toml`` run: per scene, method (and diagonal families) and
requested sigma (the row and column families'), images, MSE against the separable oracle, the capture's own
composite, the test image, the ghost weight, the marginals' W1 and the extraction seconds.

    .venv/bin/envmatte sweep sweeps/diagonal.toml -o out/diagonal-cells
    .venv/bin/python experiments/diagonal_table.py out/diagonal-cells
    .venv/bin/python experiments/diagonal_table.py out/diagonal-families-cells
"""

from __future__ import annotations

import argparse
from pathlib import Path

from envmatte.evaluate.results import read_results


def label(r: dict) -> str:
    if r["method"] == "qian":
        return f"qian T = {r['threshold']:g}"
    if r["method"] == "qian-diagonal":
        return f"qian-diagonal, {r['diagonals']}"
    return r["method"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, help="the sweep's output directory")
    args = ap.parse_args()
    rows = [r for r in read_results(args.sweep) if r.get("status") == "ok"]
    print("| scene | run | sigma | images | MSE | / oracle | separable oracle | capture_mse | test-image MSE "
          "| ghost weight | W1 px | extraction s |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        sigma = r.get("sigma_requested", r["sigma"])
        print(f"| {r['scene']} | {label(r)} | {sigma:g} | {r['images']} | {r['mse']:.5f} | "
              f"{r['mse'] / r['oracle_mse']:.3f} | {r['oracle_mse']:.5f} | {r['capture_mse']:.5f} | "
              f"{r['image_mse']:.5f} | {r['ghost_weight']:.3f} | "
              f"{r['transport_w1_px']:.2f} | {r['extract_seconds']:.0f} |")


if __name__ == "__main__":
    main()
