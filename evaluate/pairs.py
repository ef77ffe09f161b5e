"""Fig. 6 scoring: each dispersion-free run against its dispersive twin's ground truth.

For two runs of a sweep that differ only in ``dispersion``, the
dispersion-free matte's composites are scored against the dispersive
acquisition's truth: how much of the error a method would make by ignoring
dispersion. This is evaluation (metrics of one matte against another
acquisition's truth), run after a sweep's runs are done.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .cache import acquisition_path, digest, matte_path, stage, write_json


def score_dispersion_pairs(rows: list[dict], cache: Path, keys: list[str]) -> None:
    """Add ``mse_vs_dispersive`` (and ``colour_mse_vs_dispersive``) and ``pair`` to paired rows, in place.

    ``keys``: the rows' run columns; twins agree on all of them but ``dispersion``.

    Cached under ``cache/pairs``; also writes the picture of where the two
    composites differ (``cache/pairs/KEY.png``).
    """
    def _twin_key(r: dict) -> tuple:
        return tuple(str(r.get(k)) for k in keys if k != "dispersion")

    ok = [r for r in rows if r and r.get("status") == "ok"]
    on = {_twin_key(r): r for r in ok if r.get("dispersion") is True}
    for flat in (r for r in ok if r.get("dispersion") is False):
        disp = on.get(_twin_key(flat))
        if disp is None:
            continue
        key = digest({"flat": flat["matte"], "dispersive": disp["matte"], "acq": disp["acquisition"]})
        entry = cache / "pairs" / f"{key}.pair"
        entry.parent.mkdir(parents=True, exist_ok=True)
        stage(entry, lambda p, f=flat, d=disp: _write_pair(p, cache, f, d), lambda p: _read(p)["mse"])
        info = _read(entry)
        flat.update({"mse_vs_dispersive": info["mse"], "pair": key,
                     **({"colour_mse_vs_dispersive": info["colour_mse"]} if "colour_mse" in info else {})})
        disp["pair"] = key


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


def _write_pair(path: Path, cache: Path, flat: dict, disp: dict) -> None:
    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract.matte import load_matte

    from .images import composite_difference
    from .metrics import colour_errors, composite_errors

    acq = open_acquisition(acquisition_path(cache, disp["acquisition"]))
    mask = acq.truth["mask"][:]
    m_flat = load_matte(matte_path(cache, flat['matte']))
    m_disp = load_matte(matte_path(cache, disp['matte']))
    info = {"mse": float(np.mean(composite_errors(m_flat, acq, mask))), **colour_errors(m_flat, acq, mask)}
    png = composite_difference(m_disp, m_flat, acq)
    if png is not None:
        (path.parent / f"{path.stem}.png").write_bytes(png)
    write_json(path, info)
