"""Report pages: pure render functions from a results table to HTML and figures.

``render_index(rows, provenance)`` returns ``(html, {filename: png bytes})``;
:func:`write_report` is the only function that touches the disk.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jinja2

from . import figures

COLUMNS = ["method", "k", "sigma", "m", "solver", "threshold", "mse", "psnr", "noise_floor_mse", "oracle_mse",
           "oracle_threshold_mse", "mask_iou", "source_error_median_px", "support_coverage", "low_confidence",
           "acquisition_minutes", "extract_seconds"]


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.PackageLoader("evaluate", "templates"),
                              undefined=jinja2.StrictUndefined, autoescape=True)


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else v


def render_index(rows: list[dict], provenance: dict | None = None, title: str = "sweep"):
    """The index page and its figures."""
    ok = [r for r in rows if r.get("status") == "ok"]
    files, scenes = {}, []
    for name in sorted({r["scene"] for r in ok}):
        figs = []
        for key, metric, label, caption in (
                ("mse", "mse", "MSE", "Fig. 2(a): MSE against measurement cost"),
                ("time", "extract_seconds", "extraction time (s)", "Fig. 2(b): extraction time against measurement cost")):
            f = f"{name}-{key}.png"
            files[f] = figures.versus_sigma(rows, name, metric, label)
            figs.append({"file": f, "caption": caption})
        f = f"{name}-pareto.png"
        files[f] = figures.error_vs_time(rows, name)
        figs.append({"file": f, "caption": "error against run time, Pareto front in red"})
        scene_rows = sorted((r for r in ok if r["scene"] == name), key=lambda r: (r["method"], r["k"], r["sigma"]))
        grid = [{"label": f"{r['method']} k={r['k']} sigma={r['sigma']:.3g}",
                 "detail": f"{r['m']} images ({r['acquisition_minutes']:.1f} min), extraction {r['extract_seconds']:.2f} s, "
                           f"MSE {r['mse']:.4f}",
                 "composite": f"cache/images/{r['matte']}/composite.png", "error": f"cache/images/{r['matte']}/error.png",
                 "zooms": [f"cache/images/{r['matte']}/zoom{i}.png" for i in range(2)]}
                for r in scene_rows if r.get("matte")]
        truth = f"cache/images/{scene_rows[0]['matte']}/truth.png" if grid else None
        scenes.append({"name": name, "figures": figs, "grid": grid, "truth": truth,
                       "rows": [{c: _fmt(r.get(c, "")) for c in COLUMNS} for r in scene_rows]})
    html = _env().get_template("index.html").render(
        title=title, scenes=scenes, columns=COLUMNS,
        runs_ok=len(ok), runs_skipped=sum(r.get("status") == "skipped" for r in rows),
        runs_failed=sum(r.get("status") == "error" for r in rows),
        skipped=[r for r in rows if r.get("status") != "ok"],
        provenance=json.dumps(provenance or {}, indent=1, default=str))
    return html, files


MAPS = ["composite", "error", "mask", "rho", "F", "source"]


def render_scene(rows: list[dict], scene: str) -> str:
    """A scene's page: the maps of every run (from the sweep's cached images)."""
    ok = sorted((r for r in rows if r.get("status") == "ok" and r["scene"] == scene and r.get("matte")),
                key=lambda r: (r["method"], r["k"], r["sigma"]))
    runs = [{"label": f"{r['method']} k={r['k']} sigma={r['sigma']:.3g}", "mse": _fmt(r["mse"]),
             "dir": f"cache/images/{r['matte']}"} for r in ok]
    return _env().get_template("scene.html").render(scene=scene, runs=runs, maps=MAPS)


def write_report(out: str | os.PathLike, rows: list[dict], provenance: dict | None = None) -> Path:
    """Render and write ``OUT/index.html``, one page per scene, and the figures."""
    out = Path(out)
    html, files = render_index(rows, provenance, title=out.name)
    for name in sorted({r["scene"] for r in rows if r.get("status") == "ok"}):
        files[f"scene-{name}.html"] = render_scene(rows, name).encode()
    for name, data in files.items():
        (out / name).write_bytes(data)
    tmp = out / f"index.html.tmp-{os.getpid()}"
    tmp.write_text(html)
    os.replace(tmp, out / "index.html")
    return out / "index.html"
