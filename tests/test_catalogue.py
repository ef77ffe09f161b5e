"""Declared metrics and figures (``evaluate/catalogue.py``): a plug-in's metric reaches the results table and
the report without an edit to ``evaluate/report.py`` (issue 29)."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from envmatte.evaluate import catalogue, figures
from envmatte.evaluate import sweep as sw
from envmatte.evaluate.report import columns, render_index, write_report

#: A user's metric: the share of foreground pixels whose strongest row weight is above a half, and the
#: rho of each channel (a list, to check lists are kept).
SHARP = catalogue.Metric("sharp_share", "sharp share", "pixels whose strongest row holds over half their weight",
                         lower_is_better=False, table2="mean",
                         compute=lambda matte, acq: float(np.mean(matte.row_weight[:, 0].max(axis=-1) > 0.5)))
RHO = catalogue.Metric("rho_by_channel", "rho by channel", "mean rho over the mask, per channel", table=False,
                       compute=lambda matte, acq: [float(v) for v in matte.rho[matte.mask].mean(axis=0)])


@pytest.fixture
def plugins():
    for m in (SHARP, RHO):
        catalogue.METRICS.register(m.name, m)
    yield
    for m in (SHARP, RHO):
        catalogue.METRICS.unregister(m.name)


def test_a_plug_in_metric_reaches_the_table_and_the_report(tmp_path, plugins):
    p = tmp_path / "s.toml"
    p.write_text('[grid]\nmethod = ["qian"]\nsigma = [0.25]\n'
                 '[settings]\nresolution = 24\nbackdrop_res = 32\nspp = 4\ntruth_spp = 4\n')
    out = tmp_path / "out"
    rows = sw.read_results(sw.run_sweep(sw.load_sweep(p), out, progress=False))
    write_report(out, rows, {})  # what `envmatte sweep` and `envmatte report` do next
    assert 0 <= rows[0]["sharp_share"] <= 1
    assert rows[0]["channels"] == "scene"  # the run's variant, not the metrics' channel names
    assert isinstance(rows[0]["rho_by_channel"], list) and len(rows[0]["rho_by_channel"]) == 1
    table = pq.read_table(out / "results.parquet")
    assert pa.types.is_list(table.schema.field("rho_by_channel").type)
    assert table.schema.field("mse_per_checkerboard").type.value_type == pa.float64()  # the built-ins' lists too
    assert "sharp_share" in (out / "index.html").read_text()  # a run-table column
    assert "sharp share" in (out / "methods.html").read_text()  # a Table 2 column, by its heading
    assert "rho_by_channel" not in columns()  # table=False: in the results, not in the run tables
    # metrics cached before the plug-in existed (the entry without its value) are stale for it: computed
    # again, not left out
    entry = next((out / "cache" / "metrics").glob("*.metrics"))
    entry.write_text(json.dumps({k: v for k, v in json.loads(entry.read_text()).items() if k != "sharp_share"}))
    again = sw.read_results(sw.run_sweep(sw.load_sweep(p), out, progress=False))
    assert again[0]["sharp_share"] == rows[0]["sharp_share"]


def test_a_figure_is_one_entry(monkeypatch):
    """A registered figure is drawn for every scene it applies to, its caption beside it."""
    fig = catalogue.Figure("always", "a figure of the user", lambda rows, scene: figures.error_vs_time(rows, scene),
                           applies=lambda rows, scene: scene == "sphere")
    figures.FIGURES.register(fig.name, fig)
    try:
        rows = [{"scene": s, "method": "qian", "k": 2, "sigma": 0.1, "m": 10, "mse": 0.01, "extract_seconds": 1.0,
                 "noise_floor_mse": 0.001, "oracle_mse": 0.005,
                 "status": "ok"} for s in ("sphere", "goblet")]
        html, files = render_index(rows, {}, title="t")
    finally:
        figures.FIGURES.unregister(fig.name)
    assert "sphere-always.png" in files and "goblet-always.png" not in files and "a figure of the user" in html


def test_metric_declarations_are_checked():
    with pytest.raises(ValueError, match="table2 must be"):
        catalogue.Metric("x", "x", "x", table2="median")
