"""``envmatte evaluate``, ``envmatte sweep`` and ``envmatte report``: scoring mattes, one at a time or a whole grid."""

from __future__ import annotations

import json
import math
import sys


def _evaluate(args) -> int:
    from envmatte.evaluate.metrics import evaluate
    from envmatte.extract.matte import load_matte

    metrics = evaluate(load_matte(args.matte), args.acquisition, oracle=not args.no_oracle, lens=args.lens_blur)
    if args.json:
        print(json.dumps(metrics))
        return 0
    width = max(map(len, metrics))
    for key, value in metrics.items():
        text = ", ".join(map(_cell, value)) if isinstance(value, list) else _cell(value)
        print(f"{key:<{width}}  {text}")
    return 0


def _cell(value) -> str:
    """A metric as text: finite floats to six digits, anything else (channel names, NaN) as it is."""
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:.6g}"
    return str(value)


def _sweep(args) -> int:
    from envmatte.evaluate.report import write_report
    from envmatte.evaluate.results import read_results
    from envmatte.evaluate.sweep import load_sweep, run_sweep

    results = run_sweep(load_sweep(args.sweep, test=args.test), args.output, progress=not args.quiet,
                        scheduler=args.scheduler, workers=args.workers)
    rows = read_results(results)
    page = write_report(args.output, rows, json.loads((results.parent / "provenance.json").read_text()))
    ok = sum(r["status"] == "ok" for r in rows)
    skipped = [r for r in rows if r["status"] == "skipped"]
    errors = [r for r in rows if r["status"] == "error"]
    print(f"wrote {results.with_suffix('.csv')} and {results.name}: {ok} runs done, {len(skipped)} skipped, {len(errors)} failed")
    print(f"report: {page}")
    for r in errors:
        print(f"  failed: {r['scene']} {r['method']} k={r['k']} sigma={r['sigma_requested']}: {r['reason']}")
    return 1 if errors else 0


def _report(args) -> int:
    from pathlib import Path

    from envmatte.evaluate.report import write_report
    from envmatte.evaluate.results import PARQUET, read_results

    out = Path(args.output)
    if not (out / PARQUET).is_file():
        print(f"envmatte report: error: {out / PARQUET} not found (run envmatte sweep first; a sweep "
              "written before typed tables needs a rerun)", file=sys.stderr)
        return 2
    prov = out / "provenance.json"
    rows = read_results(out)
    if (out / "cache" / "mattes").is_dir():
        # cross-run pictures a sweep written by an older envmatte lacks, from its cached mattes
        from envmatte.evaluate.two_region import two_region_panels

        two_region_panels(rows, out / "cache")
    page = write_report(out, rows, json.loads(prov.read_text()) if prov.exists() else {})
    print(f"report: {page}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="score a matte against its simulated acquisition's ground truth, or a real "
                                         "capture's photographed checkerboards")
    p.add_argument("matte")
    p.add_argument("acquisition")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.add_argument("--no-oracle", action="store_true", help="skip the separable-oracle floors")
    p.add_argument("--lens-blur", type=float, metavar="SIGMA",
                   help="also score against the truth as a lens of this Gaussian blur (camera pixels) photographs "
                        "it (lens_mse): a blurred capture cannot composite sharper than its camera")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("sweep", help="run a sweep file's grid (cached, resumable) into a results table")
    p.add_argument("sweep", help="sweep .toml file (see sweeps/)")
    p.add_argument("-o", "--output", required=True, help="output directory (results.csv, cache/)")
    p.add_argument("--test", action="store_true", help="use the sweep file's small [test] grid")
    p.add_argument("--scheduler", help="Dask distributed scheduler address (workers must share OUT)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes that score the runs after extraction (default: one per core)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("report", help="regenerate a sweep's report pages from its results table")
    p.add_argument("output", help="a sweep's output directory")
    p.set_defaults(func=_report)
