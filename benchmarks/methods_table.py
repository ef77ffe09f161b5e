"""The methods comparison of a sweep as Markdown: Table 2 (means over scenes) and Table 1 (scene x run).

The same numbers as the report's methods page (``OUT/methods.html``), for docs and notes:

    .venv/bin/envmatte sweep sweeps/methods.toml -o out/methods
    .venv/bin/python benchmarks/methods_table.py out/methods

Several sweeps' rows together (``methods_table.py out/methods out/methods-rerun``): a later sweep's
successful run replaces an earlier sweep's run of the same scene, setting and seed (a row rerun after a
fix).
"""

from __future__ import annotations

import argparse

from envmatte.evaluate import figures
from envmatte.evaluate.catalogue import table2
from envmatte.evaluate.report import method_tables
from envmatte.evaluate.results import read_results
from envmatte.evaluate.tables import markdown


def main(argv: list[str] | None = None) -> list[dict]:
    """Print the tables; returns the rows they are made of (each scene, setting and seed once)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", nargs="+", help="sweep output directories (results.parquet); later ones' runs "
                        "replace earlier ones' of the same scene, setting and seed")
    args = parser.parse_args(argv)
    rows: dict = {}
    for out in args.sweep:
        for r in read_results(out):
            key = (r["scene"], figures.setting_label(r), r.get("seed"))
            if r["status"] == "ok" or key not in rows:
                rows[key] = r
    t = method_tables(list(rows.values()))
    heads = [h for h, _, _ in table2()]
    print(f"Table 2: means over {len(t['scenes'])} scenes ({', '.join(t['scenes'])})\n")
    # what the seed paper's Table 2 (or the method's own paper) states for the same configuration, beside ours
    print(markdown([[r["run"], *(r[h] for h in heads), r["the papers say"]] for r in t["table2"]],
                   ["run", *heads, "the papers say"]))
    print("\nTable 1: MSE / image MSE / extraction seconds\n")
    print(markdown([[r["scene"], *r["cells"]] for r in t["table1"]], ["scene", *t["runs"]]))
    return list(rows.values())


if __name__ == "__main__":
    main()
