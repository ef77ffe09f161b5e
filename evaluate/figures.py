"""Figures of a results table (matplotlib, Agg): pure functions from rows to PNG bytes.

Rows are the typed table's (:func:`evaluate.results.read_results`): booleans
are booleans, and a missing value is None.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envmatte.registry import Registry  # noqa: E402

from .catalogue import Figure  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _ok(rows, scene=None):
    return [r for r in rows if r.get("status") == "ok" and (scene is None or r["scene"] == scene)]


def variant_label(r: dict) -> str:
    """The run's departures from its scene as stored (noise, display, dispersion, channels); '' for none."""
    parts = []
    if r.get("noise") not in (None, "", 0, 0.0):
        parts.append(f"noise {r['noise']:g}")
    if r.get("gamma") not in (None, "", "scene"):
        parts.append(f"gamma {r['gamma']}")
    if r.get("precompensate") is True:
        parts.append("pre-compensated")
    if r.get("dispersion") is False:
        parts.append("no dispersion")
    if r.get("channels") not in (None, "", "scene"):
        parts.append(str(r["channels"]))
    return ", ".join(parts)


def setting_label(r: dict, sigma_digits: int = 3) -> str:
    """A run's method and capture setting: ``qian k=2 sigma=0.1``, or its image count for methods without ``k``."""
    if r.get("k") is None:
        return f"{r['method']} {r.get('images', r.get('m'))} images"
    return f"{r['method']} k={r['k']} sigma={r['sigma']:.{sigma_digits}g}"


def run_label(r: dict) -> str:
    """:func:`setting_label` and the run's variant."""
    var = variant_label(r)
    return setting_label(r) + (f" ({var})" if var else "")


def varies(rows: list[dict], scene: str, key: str) -> bool:
    """Whether a scene's finished runs take more than one value of ``key``."""
    return len({str(r.get(key)) for r in _ok(rows, scene)}) > 1


def versus_noise(rows: list[dict], scene: str) -> bytes:
    """MSE against camera noise level, one line per method and setting (k and measurement cost)."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ok = _ok(rows, scene)
    key = lambda r: (setting_label(r), str(r.get("gamma")), str(r.get("precompensate")))  # noqa: E731
    for group in sorted({key(r) for r in ok}):
        pts = sorted((float(r["noise"]), r["mse"]) for r in ok if key(r) == group)
        ax.plot(*zip(*pts, strict=True), marker="o", label=group[0])
    ax.set_yscale("log")
    ax.set_xlabel("shot-noise std at full scale")
    ax.set_ylabel("MSE")
    ax.set_title(f"{scene}: MSE against camera noise")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return _png(fig)


def versus_gamma(rows: list[dict], scene: str) -> bytes:
    """MSE for each display gamma, patterns shown as they are and pre-compensated, one pair per method and k."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ok = [r for r in _ok(rows, scene) if r.get("noise") in (0, 0.0, None, "")]
    gammas = sorted({str(r.get("gamma")) for r in ok})
    label = lambda r: r["method"] + (f", k = {r['k']}" if r.get("k") is not None else "")  # noqa: E731
    ks = sorted({label(r) for r in ok})
    width = 0.8 / max(1, 2 * len(ks))
    for i, k in enumerate(ks):
        for j, pre in enumerate((False, True)):
            vals = []
            for g in gammas:
                m = [r["mse"] for r in ok if label(r) == k and str(r.get("gamma")) == g and r.get("precompensate") is pre]
                vals.append(np.mean(m) if m else np.nan)
            x = np.arange(len(gammas)) + (2 * i + j - len(ks) + 0.5) * width
            ax.bar(x, vals, width, label=f"{k}, " + ("pre-compensated" if pre else "as shown"),
                   color=f"C{i}", hatch="//" if pre else None, alpha=0.55 if pre else 0.9, edgecolor="black", lw=0.4)
    ax.set_xticks(np.arange(len(gammas)), [f"gamma {g}" for g in gammas])
    ax.set_ylim(0, None)
    ax.set_ylabel("MSE")
    ax.set_title(f"{scene}: display gamma")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _png(fig)


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both coordinates (lower is better)."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(i)
            best = points[i, 1]
    return np.array(front, dtype=int)


def over_seeds(rows: list[dict], metric: str):
    """``(sigma, mean, min, max)`` of ``metric`` over the seeds of each measured sigma, sorted by sigma."""
    by = {}
    for r in rows:
        by.setdefault(round(float(r["sigma"]), 6), []).append(float(r[metric]))
    x = np.array(sorted(by))
    vals = [np.array(by[v]) for v in x]
    return (x, np.array([v.mean() for v in vals]), np.array([v.min() for v in vals]),
            np.array([v.max() for v in vals]))


def versus_sigma(rows: list[dict], scene: str, metric: str, ylabel: str, logy: bool = True) -> bytes:
    """Fig. 2 of the paper: ``metric`` against measurement cost, one line per method and k.

    A method and setting measured at several costs is a line (the CS method's
    sigma), one measured at a single cost a marker (the DFT method, which
    captures every frame; Duan et al.'s fixed image counts). Several seeds of
    a setting are averaged, their range shaded or as error bars.
    """
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ok = _ok(rows, scene)
    key = lambda r: (r["method"], str(r["k"]), variant_label(r))  # noqa: E731
    for method, k, var in sorted({key(r) for r in ok}):
        mine = [r for r in ok if key(r) == (method, k, var)]
        tag = method + (f", k = {k}" if k != "None" else "") + (f", {var}" if var else "")
        x, mean, lo, hi = over_seeds(mine, metric)
        if len(x) > 1:
            line = ax.plot(x, mean, marker="o", label=tag)[0]
            if np.any(hi > lo):  # several seeds: their range
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        else:
            ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="x", ms=7, capsize=2, label=tag)
    if metric == "mse" and ok:
        ax.axhline(np.mean([r["noise_floor_mse"] for r in ok]), color="gray", ls=":", label="noise floor")
        if "oracle_mse" in ok[0]:
            ax.axhline(np.mean([r["oracle_mse"] for r in ok]), color="gray", ls="--", label="separable oracle")
    ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("measurement cost sigma = m / 2n")
    ax.set_ylabel(ylabel)
    ax.set_title(scene)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return _png(fig)


def error_vs_time(rows: list[dict], scene: str) -> bytes:
    """Every method and setting as (extraction time, MSE), the Pareto front marked."""
    ok = _ok(rows, scene)
    fig, ax = plt.subplots(figsize=(5, 3.6))
    if ok:
        pts = np.array([(r["extract_seconds"], r["mse"]) for r in ok])
        labels = [f"{setting_label(r, 2)} {variant_label(r)}".strip() for r in ok]
        ax.scatter(pts[:, 0], pts[:, 1], c="tab:blue", s=20)
        front = pareto_front(pts)
        ax.plot(pts[front, 0], pts[front, 1], "r-", lw=1, label="Pareto front")
        for i in front:
            ax.annotate(labels[i], pts[i], fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    ax.set_xlabel("extraction time (s)")
    ax.set_ylabel("MSE")
    ax.set_title(f"{scene}: error against run time")
    ax.grid(alpha=0.3, which="both")
    return _png(fig)


#: The per-scene figures of the index page (Fig. 2 first).
BUILTIN_FIGURES = (
    Figure("mse", "Fig. 2(a): MSE against measurement cost",
           lambda rows, scene: versus_sigma(rows, scene, "mse", "MSE")),
    Figure("time", "Fig. 2(b): extraction time against measurement cost",
           lambda rows, scene: versus_sigma(rows, scene, "extract_seconds", "extraction time (s)")),
    Figure("pareto", "error against run time, Pareto front in red", error_vs_time),
    Figure("noise", "MSE against camera noise, one line per k", versus_noise,
           lambda rows, scene: varies(rows, scene, "noise")),
    Figure("gamma", "display gamma: patterns as shown (harmonics alias onto other rows) and pre-compensated",
           versus_gamma,
           lambda rows, scene: varies(rows, scene, "gamma") or varies(rows, scene, "precompensate")),
)
FIGURES = Registry("figure", {f.name: f for f in BUILTIN_FIGURES}, group="envmatte.figures", kind=Figure)
