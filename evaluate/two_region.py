"""The paper's Fig. 6 red box, measured: one two-region pixel's sources from a separable matte and from
``qian-diagonal``'s, against the traced truth.

For each scene of a sweep with a ``qian-diagonal`` run and a run of its base method (``qian`` or
``qian-coherent``: rows times columns, Eq. (4)) on the same transport, :func:`two_region_panels` picks,
among the pixels the base matte flags ambiguous (:func:`extract.separability.ambiguous`) whose truth holds
exactly two regions (the second at least a fifth of the first, :func:`evaluate.separability.regions`), the
one whose base matte puts most of its weight on ghosts (:mod:`evaluate.ghosts`), and draws the three
transports over the backdrop. Chosen from the base matte and the truth only, so the picture does not pick
the pixel ``qian-diagonal`` happens to get right. Run after a sweep's runs (like :mod:`evaluate.pairs`).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from envmatte.errors import EnvmatteError
from envmatte.extract.methods import get_method

from .cache import acquisition_path, digest, matte_path, stage, write_json
from .ghosts import ghost_weights
from .separability import regions

#: Keys two runs must share to be compared: one transport (scene, seed, variants) and the same row and
#: column frames (k, sigma).
#: The report panel this module draws (a method feeds it by naming it in ``Method.panels``).
PANEL = "two-region"
SAME = ("scene", "seed", "noise", "gamma", "precompensate", "dispersion", "channels", "k", "sigma_requested")


def pick_pixel(T, matte, n: int, second: float = 0.2) -> int | None:
    """Index into ``matte.pixels`` of the clean two-region pixel its product misplaces most (module
    docstring), or None when there is none."""
    from envmatte.extract.separability import ambiguous

    T = T.tocsr()
    amb = np.flatnonzero(ambiguous(matte)[:, 0])
    two = []
    for i in amb:
        p = int(matte.pixels[i])
        s = regions(T.data[T.indptr[p]:T.indptr[p + 1]], T.indices[T.indptr[p]:T.indptr[p + 1]], n)
        if len(s) == 2 and s[1] >= second * s[0]:
            two.append(i)
    if not two:
        return None
    g = ghost_weights(matte, T, which=np.array(two))
    if not np.isfinite(g).any():
        return None
    return int(two[int(np.nanargmax(g))])


def panel_png(maps: dict[str, np.ndarray], title: str) -> bytes:
    """The transports ``maps`` (title -> ``(n, n)``) side by side as PNG: each lit texel a dot coloured by its
    weight (a texel is too small to see as a pixel at n = 1024), cropped to where any map is lit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = max(float(m.max()) for m in maps.values())
    # the crop holds every texel of at least 1% of the largest weight (a faint far texel would shrink the rest)
    lit = np.argwhere(sum(np.abs(m) for m in maps.values()) >= 0.01 * top)
    n = next(iter(maps.values())).shape[0]
    pad = max(3, int(0.05 * np.ptp(lit, axis=0).max()))
    (r0, c0), (r1, c1) = np.maximum(lit.min(0) - pad, 0), np.minimum(lit.max(0) + pad + 1, n)
    fig, axes = plt.subplots(1, len(maps), figsize=(4.3 * len(maps), 4.6), layout="constrained")
    for ax, (label, m) in zip(np.atleast_1d(axes), maps.items(), strict=True):
        r, c = np.nonzero(m)
        order = np.argsort(m[r, c])  # the strongest on top
        dots = ax.scatter(c[order], r[order], c=m[r, c][order], s=18, cmap="magma", vmin=0, vmax=top,
                          marker="s", edgecolors="none")
        ax.set_facecolor("black")
        ax.set_xlim(c0 - 0.5, c1 - 0.5)
        ax.set_ylim(r1 - 0.5, r0 - 0.5)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("backdrop column")
    np.atleast_1d(axes)[0].set_ylabel("backdrop row")
    fig.colorbar(dots, ax=list(np.atleast_1d(axes)), shrink=0.7, label="weight (rho W)")
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def pixel_panel(base, diagonal, T, n: int, width: int, label: str) -> tuple[bytes, dict] | None:
    """The panel of :func:`pick_pixel`'s pixel and what it shows (pixel, ghost weights), or None."""
    i = pick_pixel(T, base, n)
    if i is None:
        return None
    p = int(base.pixels[i])
    hit = np.flatnonzero(np.asarray(diagonal.pixels) == p)
    if not len(hit):  # the masks differ there
        return None
    j = int(hit[0])
    g_base = float(ghost_weights(base, T, which=[i])[0])
    g_diag = float(ghost_weights(diagonal, T, which=[j])[0])
    y, x = divmod(p, width)
    maps = {"truth (traced)\n": T.tocsr()[p].toarray().reshape(n, n),
            f"{base.meta.get('method', 'base')}: rows x columns\n{g_base:.0%} of the weight on ghosts": dense(base, i, n),
            f"qian-diagonal: refitted with the diagonal frames\n{g_diag:.0%} of the weight on ghosts":
                dense(diagonal, j, n)}
    info = {"pixel": [y, x], "ghost_base": g_base, "ghost_diagonal": g_diag}
    return panel_png(maps, f"{label}: pixel ({y}, {x})"), info


def dense(matte, i: int, n: int, channel: int = 0) -> np.ndarray:
    """Matte pixel ``i``'s transport ``(n, n)``: its rows times its columns (cells applied) plus its boxes,
    times ``rho``."""
    out = np.zeros((n, n))
    ri, ci = matte.row_index[i, channel], matte.col_index[i, channel]
    r, c = ri >= 0, ci >= 0
    np.add.at(out, (ri[r][:, None], ci[c][None, :]), matte.pair_weights(slice(i, i + 1), channel)[0][np.ix_(r, c)])
    for (r0, r1, c0, c1), wt in zip(matte.box_index[i, channel], matte.box_weight[i, channel], strict=True):
        if r0 >= 0 and wt > 0:
            out[r0:r1, c0:c1] += wt / ((r1 - r0) * (c1 - c0))
    return out * float(matte.rho.reshape(-1, matte.shape[2])[int(matte.pixels[i]), channel])


def panel_key(base: dict, diagonal: dict) -> str:
    return digest({"two_region": [base["matte"], diagonal["matte"], diagonal["acquisition"]]})


def _feeds(name: str) -> bool:
    """Whether a run's method declares the two-region panel (``Method.panels``)."""
    try:
        return PANEL in get_method(name).panels
    except EnvmatteError:
        return False


def _base(run: dict) -> str:
    """The method a panel run refined: its row's ``base``, else its method's default ``base``."""
    return run.get("base") or next(p.default for p in get_method(run["method"]).parameters if p.name == "base")


def panel_pairs(rows: list[dict]) -> list[tuple[dict, dict]]:
    """``(base run, run)`` for every run of a method that declares the two-region panel (``qian-diagonal``)
    whose base method ran on the same scene, variant, ``k`` and ``sigma`` (the row and column frames the
    refining method shows too)."""
    ok = [r for r in rows if r and r.get("status") == "ok" and r.get("matte")]
    out = []
    for d in (r for r in ok if _feeds(r["method"])):
        base = _base(d)
        same = [r for r in ok if r["method"] == base and all(str(r.get(k)) == str(d.get(k)) for k in SAME)]
        if same:
            out.append((same[0], d))
    return out


def two_region_panels(rows: list[dict], cache: Path) -> None:
    """Draw the panel of every :func:`panel_pairs` pair into ``cache/pairs/KEY.png`` (with ``KEY.panel``:
    the pixel and both ghost weights, JSON), cached; the report finds them by :func:`panel_key`."""
    for base, diag in panel_pairs(rows):
        entry = cache / "pairs" / f"{panel_key(base, diag)}.panel"
        entry.parent.mkdir(parents=True, exist_ok=True)
        stage(entry, lambda p, b=base, d=diag: _write(p, cache, b, d), lambda p: json.loads(p.read_text()))


def _write(path: Path, cache: Path, base: dict, diag: dict) -> None:
    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract.matte import load_matte

    acq = open_acquisition(acquisition_path(cache, diag["acquisition"]))
    n, (_, w, _) = int(acq.manifest["n"]), acq.shape
    made = pixel_panel(load_matte(matte_path(cache, base['matte'])),
                       load_matte(matte_path(cache, diag['matte'])), acq.transport(0), n, w,
                       f"{diag['scene']}, n = {n}, {diag.get('images', '?')} images")
    info = {"pixel": None}
    if made is not None:
        png, info = made
        (path.parent / f"{path.stem}.png").write_bytes(png)
    write_json(path, info)
