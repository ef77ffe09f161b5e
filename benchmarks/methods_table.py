"""The methods comparison of a sweep as Markdown: Table 2 (means over scenes) and Table 1 (scene x run).

The same numbers as the report's methods page (``OUT/methods.html``), for docs and notes:

    .venv/bin/envmatte sweep sweeps/methods.toml -o out/methods
    .venv/bin/python benchmarks/methods_table.py out/methods
"""

from __future__ import annotations

import argparse

from envmatte.evaluate import figures
from envmatte.evaluate.report import TABLE2, cell, summarise
from envmatte.evaluate.results import read_results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", help="a sweep's output directory (results.parquet)")
    args = parser.parse_args()
    ok = [r for r in read_results(args.sweep) if r.get("status") == "ok"]
    runs = sorted({figures.setting_label(r) for r in ok}, key=lambda s: (s.split()[0], s))
    scenes = sorted({r["scene"] for r in ok})
    heads = [h for h, _, _ in TABLE2]
    print(f"Table 2: means over {len(scenes)} scenes ({', '.join(scenes)})\n")
    print("| run | " + " | ".join(heads) + " |")
    print("|---" * (len(heads) + 1) + "|")
    for run in runs:
        mine = [r for r in ok if figures.setting_label(r) == run]
        print(f"| {run} | " + " | ".join(str(summarise([r.get(k) for r in mine], how)) for _, k, how in TABLE2) + " |")
    print("\nTable 1: MSE / image MSE / extraction seconds\n")
    print("| scene | " + " | ".join(runs) + " |")
    print("|---" * (len(runs) + 1) + "|")
    for scene in scenes:
        cells = []
        for run in runs:
            r = next((r for r in ok if r["scene"] == scene and figures.setting_label(r) == run), None)
            cells.append("" if r is None else f"{cell(r['mse'])} / {cell(r.get('image_mse'))} / "
                                              f"{cell(r['extract_seconds'])}")
        print(f"| {scene} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
