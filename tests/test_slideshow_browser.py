"""The capture slideshow in the system Chromium driven by Playwright: photo mode steps through the slides,
video mode plays marker, slides, marker at the chosen rate. Skipped without ``chromium`` or ``playwright``."""

from __future__ import annotations


def test_slideshow_plays_both_modes(tmp_path, browser_page):
    from envmatte.capture.slides import read_capture_manifest, write_backdrops
    from envmatte.extract.methods import get_method

    bd = write_backdrops(tmp_path / "bd", get_method("qian"), n=32, k=2, sigma=0.25)
    slides = read_capture_manifest(bd / "manifest.json")["passes"]["object"]
    page, errors = browser_page
    page.goto((bd / "slideshow.html").as_uri())
    src = "document.getElementById('slide').getAttribute('src')"
    page.click("#photo")
    page.wait_for_function(f"{src} === {slides[0]['file']!r}", timeout=20_000)
    for s in slides[1:4]:  # one slide per key press
        page.keyboard.press("Space")
        page.wait_for_function(f"{src} === {s['file']!r}", timeout=20_000)  # (at once when it holds)
    page.keyboard.press("ArrowLeft")
    page.wait_for_function(f"{src} === {slides[2]['file']!r}", timeout=20_000)
    page.keyboard.press("Escape")
    # video mode, fast: the marker first, then the slides in order
    page.fill("#rate", "20")
    page.fill("#lead", "0")
    seen = page.evaluate("""() => new Promise(done => {
        const img = document.getElementById('slide'), seen = [];
        new MutationObserver(() => { const s = img.getAttribute('src'); if (s && seen[seen.length - 1] !== s) seen.push(s); })
          .observe(img, {attributes: true, attributeFilter: ['src']});
        document.getElementById('video').click();
        setTimeout(() => done(seen), 1500);
    })""")
    assert errors == []
    assert seen[0] == "marker.png"
    # at 20 slides/s, 1.5 s covers the marker and about 29 slides: each in order, none skipped
    files = [s["file"] for s in slides]
    shown = [f for f in seen[1:] if f != "marker.png"]
    assert len(shown) >= 10 and shown == files[:len(shown)]
