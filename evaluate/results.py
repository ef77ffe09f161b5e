"""The results table of a sweep: one row per run, as ``results.csv`` (to read) and ``results.parquet`` (typed).

The CSV is for people and spreadsheets; the Parquet file keeps each column's
type (booleans stay booleans, integers integers, missing values null), and is
what the report reads, so nothing downstream re-parses text.

Column types: the grid's keys have fixed types (:data:`GRID_TYPES`); a run's
``precompensate`` of ``'scene'`` (the scene's own choice) is null. Every other
column (metrics, timings, a plug-in method's parameters) takes the narrowest
type its values share: bool, int64, float64, a list of float64 or of strings
(a list-valued metric; JSON text in the CSV), else string.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

CSV, PARQUET = "results.csv", "results.parquet"
#: Types of the grid's columns. ``gamma`` is a number or 'srgb' (or 'scene'): text.
GRID_TYPES = {"scene": pa.string(), "method": pa.string(), "k": pa.int64(), "sigma_requested": pa.float64(),
              "solver": pa.string(), "threshold": pa.float64(), "seed": pa.int64(), "noise": pa.float64(),
              "gamma": pa.string(), "precompensate": pa.bool_(), "dispersion": pa.bool_(), "channels": pa.string(),
              "status": pa.string(), "reason": pa.string(), "acquisition": pa.string(), "matte": pa.string(),
              "pair": pa.string()}
#: Values that mean "the scene's own" and are stored as null in typed columns.
SCENE_OWN = {"precompensate": "scene"}


def columns(rows: list[dict]) -> list[str]:
    """Every column any row has, in order of first appearance."""
    out = []
    for r in rows:
        out += [c for c in r if c not in out]
    return out


def _infer(values: list) -> pa.DataType:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, list) for v in present):  # a list-valued metric (per checkerboard, say)
        items = [x for v in present for x in v]
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)
        return pa.list_(pa.float64() if numeric else pa.string())
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _column(name: str, values: list) -> pa.Array:
    own = SCENE_OWN.get(name)
    values = [None if (own is not None and v == own) or v == "" else v for v in values]
    kind = GRID_TYPES.get(name) or _infer(values)
    if pa.types.is_list(kind):
        cast = float if kind.value_type == pa.float64() else str
        return pa.array([None if v is None else [cast(x) for x in v] for v in values], kind)
    if kind == pa.string():
        return pa.array([None if v is None else str(v) for v in values], pa.string())
    try:
        return pa.array([None if v is None else (float(v) if kind == pa.float64() else v) for v in values], kind)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError):
        # a value of another type than the grid's (a run that failed on it): keep it as text
        return pa.array([None if v is None else str(v) for v in values], pa.string())


def table(rows: list[dict]) -> pa.Table:
    """The typed table of ``rows`` (one column per key any row has)."""
    names = columns(rows)
    return pa.table({c: _column(c, [r.get(c) for r in rows]) for c in names})


def write_results(rows: list[dict], out: str | os.PathLike) -> Path:
    """``OUT/results.csv`` and ``OUT/results.parquet`` (both atomic); returns the Parquet file's path."""
    out = Path(out)
    tmp = out / f"{CSV}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns(rows))
        w.writeheader()
        # a list-valued cell as JSON text (the Parquet file keeps it as a list)
        w.writerows({k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()} for r in rows)
    os.replace(tmp, out / CSV)
    tmp = out / f"{PARQUET}.tmp-{os.getpid()}"
    pq.write_table(table(rows), tmp)
    os.replace(tmp, out / PARQUET)
    return out / PARQUET


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results table with their types: a sweep directory or its ``results.parquet``.

    Raises
    ------
    FileNotFoundError
        If there is no ``results.parquet`` (a sweep written before typed
        tables: run ``envmatte sweep`` again, or read its CSV yourself).
    """
    path = Path(path)
    if path.is_dir() or path.name == CSV:
        path = (path if path.is_dir() else path.parent) / PARQUET
    if not path.is_file():
        msg = f"{path} not found (run envmatte sweep to write it)"
        raise FileNotFoundError(msg)
    return pq.read_table(path).to_pylist()
