"""Report pages: pure render functions from a results table to HTML and figures.

``render_index(rows, provenance)`` returns ``(html, {filename: png bytes})``;
:func:`write_report` is the only function that touches the disk.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jinja2

from envmatte.errors import EnvmatteError

from . import figures

COLUMNS = ["method", "k", "sigma", "m", "images", "solver", "threshold", "variant", "mse", "image_mse", "colour_mse", "psnr",
           "noise_floor_mse", "oracle_mse", "oracle_threshold_mse", "separability_mse", "capture_mse", "mask_iou",
           "source_error_median_px", "support_coverage", "transport_w1_px",
           "transport_far", "misplaced_weight", "ghost_weight", "non_separable", "low_confidence", "ambiguous",
           "acquisition_minutes", "extract_seconds"]


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.PackageLoader("envmatte.evaluate", "templates"),
                              undefined=jinja2.StrictUndefined, autoescape=True)


def cell(v):
    """A table cell: floats to four digits, a missing value blank."""
    if v is None:
        return ""
    return f"{v:.4g}" if isinstance(v, float) else v


def dispersion_panels(scene_rows: list[dict], out_dir: Path | None) -> list[dict]:
    """Fig. 6: for runs the sweep paired by dispersion (their ``pair`` column), the ground truth and both composites.

    Needs the runs' colour pictures (colour acquisitions); ``out_dir`` (the
    sweep directory) is where to look for them, None to skip the check.
    """
    by_pair = {}
    for r in scene_rows:
        if r.get("pair") and r.get("matte"):
            by_pair.setdefault(str(r["pair"]), {})["off" if r.get("dispersion") is False else "on"] = r
    pairs = []
    for key, both in by_pair.items():
        r, o = both.get("on"), both.get("off")
        if r is None or o is None:
            continue
        d = f"cache/images/{r['matte']}"
        if out_dir is not None and not (out_dir / d / "colour_truth.png").exists():
            continue
        diff = f"cache/pairs/{key}.png"
        if out_dir is not None and not (out_dir / diff).exists():
            diff = None
        pairs.append({"label": figures.run_label(r), "truth": f"{d}/colour_truth.png", "composite": f"{d}/colour_composite.png",
                      "flat": f"cache/images/{o['matte']}/colour_composite.png", "difference": diff,
                      "detail": f"colour MSE {cell(r.get('colour_mse', ''))}, checkerboard MSE {cell(r['mse'])}",
                      "flat_detail": f"against the dispersive truth: colour MSE {cell(o.get('colour_mse_vs_dispersive', ''))}, "
                                     f"checkerboard MSE {cell(o.get('mse_vs_dispersive', ''))}"})
    return pairs


def two_region_figures(scene_rows: list[dict], out_dir: Path | None) -> list[dict]:
    """The Fig. 6-style two-region pixel panels (:mod:`evaluate.two_region`) the sweep drew for a scene."""
    from .two_region import panel_key, panel_pairs

    if out_dir is None:
        return []
    found = []
    for base, diag in panel_pairs(scene_rows):
        key = panel_key(base, diag)
        png, info = f"cache/pairs/{key}.png", out_dir / "cache" / "pairs" / f"{key}.panel"
        if not (out_dir / png).is_file() or not info.is_file():
            continue
        meta = json.loads(info.read_text())
        found.append({"file": png, "caption": (
            f"{figures.run_label(base)} against {figures.run_label(diag)}: pixel {tuple(meta['pixel'])}, the "
            f"ambiguous pixel with two regions in the truth whose product puts most weight on ghosts; on ghosts "
            f"{meta['ghost_base']:.0%} against {meta['ghost_diagonal']:.0%}")})
    return found


def render_index(rows: list[dict], provenance: dict | None = None, title: str = "sweep", out_dir: Path | None = None):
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
        if figures.varies(rows, name, "noise"):
            files[f"{name}-noise.png"] = figures.versus_noise(rows, name)
            figs.append({"file": f"{name}-noise.png", "caption": "MSE against camera noise, one line per k"})
        if figures.varies(rows, name, "gamma") or figures.varies(rows, name, "precompensate"):
            files[f"{name}-gamma.png"] = figures.versus_gamma(rows, name)
            figs.append({"file": f"{name}-gamma.png",
                         "caption": "display gamma: patterns as shown (harmonics alias onto other rows) and pre-compensated"})
        scene_rows = sorted((r for r in ok if r["scene"] == name),
                            key=lambda r: (r["method"], str(r["k"]), r["sigma"], figures.variant_label(r)))
        grid = [{"label": figures.run_label(r),
                 "detail": f"{r.get('images', r['m'])} images ({r['acquisition_minutes']:.1f} min), "
                           f"extraction {r['extract_seconds']:.2f} s, "
                           f"MSE {r['mse']:.4f}",
                 "composite": f"cache/images/{r['matte']}/composite.png", "error": f"cache/images/{r['matte']}/error.png",
                 "zooms": [f"cache/images/{r['matte']}/zoom{i}.png" for i in range(2)]}
                for r in scene_rows if r.get("matte")]
        truth = f"cache/images/{scene_rows[0]['matte']}/truth.png" if grid else None
        scenes.append({"name": name, "figures": figs, "grid": grid, "truth": truth,
                       "dispersion": dispersion_panels(scene_rows, out_dir),
                       "two_region": two_region_figures(scene_rows, out_dir),
                       "rows": [{c: cell(r.get(c)) for c in COLUMNS} | {"variant": figures.variant_label(r)}
                                for r in scene_rows]})
    html = _env().get_template("index.html").render(
        title=title, scenes=scenes, columns=COLUMNS,
        runs_ok=len(ok), runs_skipped=sum(r.get("status") == "skipped" for r in rows),
        runs_failed=sum(r.get("status") == "error" for r in rows),
        runs_refused=sum(r.get("status") == "refused" for r in rows),
        skipped=[r for r in rows if r.get("status") != "ok"],
        provenance=json.dumps(provenance or {}, indent=1, default=str))
    return html, files


#: Table 2's columns: (heading, row key, how it is summarised over scenes).
TABLE2 = [("images", "images", "first"), ("acquisition minutes", "acquisition_minutes", "first"),
          ("extraction s", "extract_seconds", "mean"), ("MSE", "mse", "mean"), ("image MSE", "image_mse", "mean"),
          ("PSNR", "psnr", "mean"), ("source error median px", "source_error_median_px", "mean"),
          ("support coverage", "support_coverage", "mean"), ("transport W1 px", "transport_w1_px", "mean"),
          ("misplaced weight", "misplaced_weight", "mean"), ("mask IoU", "mask_iou", "mean")]


def _method_info(name: str) -> tuple[str, str]:
    """The paper and the assumption a run's method declares (blank for a method no longer loadable)."""
    from envmatte.errors import EnvmatteError
    from envmatte.extract.methods import get_method

    try:
        m = get_method(name)
    except EnvmatteError:
        return "", ""
    return m.paper, m.assumes


def summarise(values: list, how: str):
    vals = [v for v in values if isinstance(v, (int, float)) and v == v]
    if not vals:
        return ""
    return cell(float(vals[0]) if how == "first" else float(sum(vals) / len(vals)))


def method_tables(rows: list[dict]) -> dict:
    """Table 2 (one row per method and setting, means over scenes) and Table 1 (scene x run) as plain data:
    ``runs``, ``scenes``, ``table2`` (dicts keyed by :data:`TABLE2`'s headings, ``run``, ``assumes``,
    ``paper``) and ``table1`` (``scene``, ``cells``: "MSE / image MSE / extraction s")."""
    ok = [r for r in rows if r.get("status") == "ok"]
    runs = sorted({figures.setting_label(r) for r in ok}, key=lambda s: (s.split()[0], s))
    scenes = sorted({r["scene"] for r in ok})
    table2 = []
    for run in runs:
        mine = [r for r in ok if figures.setting_label(r) == run]
        paper, assumes = _method_info(mine[0]["method"])
        table2.append({"run": run, **{h: summarise([r.get(key) for r in mine], how) for h, key, how in TABLE2},
                       "assumes": assumes, "paper": paper})
    table1 = []
    for scene in scenes:
        cells = []
        for run in runs:
            r = next((r for r in ok if r["scene"] == scene and figures.setting_label(r) == run), None)
            cells.append("" if r is None else f"{cell(r['mse'])} / {cell(r.get('image_mse'))} / "
                                              f"{cell(r['extract_seconds'])}")
        table1.append({"scene": scene, "cells": cells})
    return {"runs": runs, "scenes": scenes, "table2": table2, "table1": table1}


def render_methods(rows: list[dict], provenance: dict | None = None, title: str = "sweep") -> str:
    """The methods page: Table 2 (one row per method and setting), Table 1 (scene x run), Fig. 3 (composites)."""
    t = method_tables(rows)
    ok = [r for r in rows if r.get("status") == "ok"]
    scenes = t["scenes"]
    figure3 = []
    for scene in scenes:
        mine = sorted((r for r in ok if r["scene"] == scene and r.get("matte")), key=figures.run_label)
        if not mine:
            continue
        d = lambda r: f"cache/images/{r['matte']}"  # noqa: E731
        figure3.append({"scene": scene, "truth": f"{d(mine[0])}/colour_truth.png",
                        "runs": [{"label": figures.run_label(r), "composite": f"{d(r)}/colour_composite.png",
                                  "zooms": [f"{d(r)}/image_zoom{i}.png" for i in range(2)],
                                  "detail": f"image MSE {cell(r.get('image_mse'))}, {cell(r['extract_seconds'])} s"}
                                 for r in mine]})
    return _env().get_template("methods.html").render(
        title=title, machine=(provenance or {}).get("machine", "unknown"), n_scenes=len(scenes),
        table2_columns=["run", *(h for h, _, _ in TABLE2), "assumes", "paper"], table2=t["table2"],
        table1_runs=t["runs"], table1=t["table1"], figure3=figure3)


MAPS = ["composite", "error", "mask", "rho", "F", "source", "transport", "ghosts"]


def render_scene(rows: list[dict], scene: str) -> str:
    """A scene's page: the maps of every run (from the sweep's cached images)."""
    ok = sorted((r for r in rows if r.get("status") == "ok" and r["scene"] == scene and r.get("matte")),
                key=lambda r: (r["method"], str(r["k"]), r["sigma"]))
    runs = [{"label": figures.run_label(r), "mse": cell(r["mse"]),
             "dir": f"cache/images/{r['matte']}"} for r in ok]
    return _env().get_template("scene.html").render(scene=scene, runs=runs, maps=MAPS,
                                                    inspectable=("composite", "error"))


def write_report(out: str | os.PathLike, rows: list[dict], provenance: dict | None = None) -> Path:
    """Render and write ``OUT/index.html``, one page per scene, and the figures."""
    out = Path(out)
    html, files = render_index(rows, provenance, title=out.name, out_dir=out)
    for name in sorted({r["scene"] for r in rows if r.get("status") == "ok"}):
        files[f"scene-{name}.html"] = render_scene(rows, name).encode()
    files["methods.html"] = render_methods(rows, provenance, title=out.name).encode()
    for name in files:
        # file names come from scene names in a results table, which may come from anyone: never outside OUT
        if Path(name).name != name or name.startswith(".") or "\\" in name:
            msg = f"report file name {name!r} (from a scene name in the results) would not be a file inside {out}"
            raise EnvmatteError(msg)
    for name, data in files.items():
        (out / name).write_bytes(data)
    tmp = out / f"index.html.tmp-{os.getpid()}"
    tmp.write_text(html)
    os.replace(tmp, out / "index.html")
    return out / "index.html"
