"""Figures of a results table (matplotlib, Agg): pure functions from rows to PNG bytes."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _ok(rows, scene=None):
    return [r for r in rows if r.get("status") == "ok" and (scene is None or r["scene"] == scene)]


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both coordinates (lower is better)."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(i)
            best = points[i, 1]
    return np.array(front, dtype=int)


def versus_sigma(rows: list[dict], scene: str, metric: str, ylabel: str, logy: bool = True) -> bytes:
    """Fig. 2 of the paper: ``metric`` against measurement cost, one line per k; DFT as markers."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ok = _ok(rows, scene)
    for k in sorted({r["k"] for r in ok}):
        cs = sorted((r["sigma"], r[metric]) for r in ok if r["k"] == k and r["method"] == "qian")
        if cs:
            ax.plot(*zip(*cs, strict=True), marker="o", label=f"CS, k = {k}")
        dft = [(r["sigma"], r[metric]) for r in ok if r["k"] == k and r["method"] == "dft"]
        if dft:
            ax.scatter(*zip(*dft, strict=True), marker="x", s=50, label=f"DFT, k = {k}")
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
        labels = [f"{r['method']} k={r['k']} s={r['sigma']:.2g}" for r in ok]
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
