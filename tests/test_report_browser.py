"""The generated report in headless Chromium: every figure loads, the console has no errors.

Needs Debian's ``chromium`` (``./run.sh test`` installs it as root); skipped without it.
On every run a screenshot is saved to tests/output/report.png for a person to look at.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from envmatte.evaluate.report import write_report
from tests.test_report import _rows

CHROMIUM = shutil.which("chromium")
OUT = Path(__file__).parent / "output"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000"]


def open_page(page: Path, profile: Path, screenshot: Path | None = None):
    """Load a page; return (body attributes after load, console error lines)."""
    args = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}"]
    dom = subprocess.run([*args, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    if screenshot is not None:
        subprocess.run([*args, f"--screenshot={screenshot}", "--window-size=1200,1600", page.as_uri()],
                       capture_output=True, text=True, timeout=120)
    body = re.search(r"<body([^>]*)>", dom.stdout)
    attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1))) if body else {}
    errors = [line for line in dom.stderr.splitlines()
              if "CONSOLE" in line and re.search(r"error|uncaught|failed", line, re.I)]
    return attrs, errors


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_report_loads_in_a_browser(tmp_path):
    page = write_report(tmp_path, _rows(), {"git_commit": "abc"})
    OUT.mkdir(exist_ok=True)
    attrs, errors = open_page(page, tmp_path / "profile", OUT / "report.png")
    assert attrs.get("images-total") == "3" and attrs.get("images-loaded") == "3", attrs
    assert errors == []
    assert (OUT / "report.png").stat().st_size > 10_000


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_the_browser_check_catches_broken_pages(tmp_path):
    page = write_report(tmp_path, _rows(), {})
    (tmp_path / "sphere-mse.png").unlink()  # a missing figure
    html = page.read_text().replace("</body>", "<script>undefinedFunction();</script></body>")
    page.write_text(html)
    attrs, errors = open_page(page, tmp_path / "profile")
    assert attrs.get("images-loaded") == "2"
    assert errors, "a script error must show in the console log"


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_a_real_sweep_report_loads(tmp_path):
    from envmatte.evaluate.sweep import load_sweep, run_sweep

    quick = Path(__file__).parents[1] / "sweeps" / "quick.toml"
    run_sweep(load_sweep(quick, test=True), tmp_path, progress=False)
    from envmatte.evaluate.report import write_report
    from envmatte.evaluate.sweep import read_results

    rows = read_results(tmp_path / "results.csv")
    page = write_report(tmp_path, rows, {})
    attrs, errors = open_page(page, tmp_path / "profile", OUT / "sweep-report.png")
    ok = sum(r["status"] == "ok" for r in rows)
    # 3 figures, the ground truth, and a composite, an error map and two zooms per run
    assert attrs.get("images-total") == str(3 + 1 + 4 * ok) == attrs.get("images-loaded"), attrs
    assert errors == []
    attrs, errors = open_page(tmp_path / "scene-sphere.html", tmp_path / "profile")
    assert attrs.get("images-total") == str(8 * ok) == attrs.get("images-loaded"), attrs  # the scene page: 8 maps a run
    assert errors == []


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_the_dispersion_report_loads(tmp_path):
    from envmatte.evaluate.sweep import load_sweep, read_results, run_sweep

    sweep = Path(__file__).parents[1] / "sweeps" / "dispersion.toml"
    run_sweep(load_sweep(sweep, test=True), tmp_path, progress=False)
    page = write_report(tmp_path, read_results(tmp_path / "results.csv"), {})
    attrs, errors = open_page(page, tmp_path / "profile", OUT / "dispersion-report.png")
    # 3 figures, truth, 2 runs x 4 grid pictures, and the Fig. 6 row: truth, two composites, difference
    assert attrs.get("images-total") == str(3 + 1 + 2 * 4 + 4) == attrs.get("images-loaded"), attrs
    assert errors == []
