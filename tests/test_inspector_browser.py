"""The report's pixel inspector, clicked in the system Chromium driven by Playwright (no browser download).

Skipped without Debian's ``chromium`` or the ``playwright`` package. The page is opened from ``file://``,
as a researcher opens a report.
"""

from __future__ import annotations

from pathlib import Path

import pytest

OUT = Path(__file__).parent / "output"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from envmatte.evaluate.report import write_report
    from envmatte.evaluate.sweep import load_sweep, read_results, run_sweep

    out = tmp_path_factory.mktemp("sweep")
    run_sweep(load_sweep(Path(__file__).parents[1] / "sweeps" / "quick.toml", test=True), out, progress=False)
    write_report(out, read_results(out / "results.csv"), {})
    return out


def test_clicking_a_pixel_shows_its_marginals(report, browser_page):
    page, errors = browser_page
    page.goto((report / "scene-sphere.html").as_uri())
    img = page.locator("img[data-inspect]").first
    box = img.bounding_box()
    assert page.locator("#inspector").is_hidden()
    img.click(position={"x": box["width"] / 2, "y": box["height"] / 2})  # the sphere's centre
    page.wait_for_selector("#inspector", state="visible", timeout=10_000)
    page.wait_for_function("document.getElementById('inspector-info').textContent.includes('W1')")
    info = page.locator("#inspector-info").text_content()
    title = page.locator("#inspector-title").text_content()
    # something is drawn on both marginal plots
    drawn = page.evaluate("""['inspector-rows', 'inspector-cols'].map(id => {
        const c = document.getElementById(id), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let k = 0; for (let i = 3; i < d.length; i += 4) k += d[i] > 0; return k; })""")
    OUT.mkdir(exist_ok=True)
    page.screenshot(path=str(OUT / "inspector.png"))  # for a person to look at
    # a pixel in the image's corner is outside the mask: the panel says so
    img.click(position={"x": 2, "y": 2})
    page.wait_for_function("document.getElementById('inspector-title').textContent.includes('not in')")
    assert "pixel (" in title and "W1 to the truth" in info and "residual" in info
    assert min(drawn) > 20, drawn
    assert errors == []
