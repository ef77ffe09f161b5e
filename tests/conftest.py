"""Shared fixtures: tiny versions of the built-in scenes, so tests run in seconds."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from envmatte.simulate.scene import from_dict, load_scene

#: Where a failed statistical comparison writes its images for a person to look at.
OUT = Path(__file__).parent / "output"


#: The longest test files (seconds on 2 cores, 2026-12-21), handed out first after the named groups: the
#: files go to the workers in this order, so the last to finish is a short one, not test_sweep.py's 55 s.
LONGEST = ("test_sweep.py", "test_sweep_faults.py", "test_chuang.py", "test_capture.py", "test_scripts.py",
           "test_stiff.py", "test_register.py", "test_report_browser.py")


def pytest_configure(config):
    """An xdist worker (``run.sh test``: one per core) does its linear algebra in one BLAS thread: OpenBLAS's own
    threads, one per core in each worker, oversubscribe the cores and spin while they wait (measured on 2 cores:
    ``pytest -n 2 tests/test_rig.py`` 98 s, 67 s with ``OPENBLAS_NUM_THREADS=1``, at 0b0a8de). The extraction limits its
    batches to one BLAS thread itself (extract/stream.py); this covers the rest (capture's registration, the
    simulator's compositing, the metrics): the libraries loaded by now (numpy's OpenBLAS) through threadpoolctl,
    those loaded later (scipy's own OpenBLAS) and the processes a test starts through the variable OpenBLAS
    reads when it loads."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        config._envmatte_blas = threadpool_limits(1, user_api="blas")  # (kept: it holds the limit's record)


def pytest_collection_modifyitems(items):
    """Under ``--dist loadgroup`` (``run.sh test``): a test file's tests run on one worker, its module fixtures
    built once, as ``--dist loadfile`` would; a test that names its own ``xdist_group`` (the random rigs of
    test_rig.py) joins that group instead, so one file of long tests is shared out. The named groups go first,
    then the :data:`LONGEST` files, then the rest."""
    own = [item.get_closest_marker("xdist_group") is not None for item in items]
    for item, named in zip(items, own, strict=True):
        if not named:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))

    def rank(pair):
        item, named = pair
        name = item.nodeid.split("::")[0].rsplit("/", 1)[-1]
        return (0, 0) if named else (1, LONGEST.index(name)) if name in LONGEST else (2, 0)

    items[:] = [i for i, _ in sorted(zip(items, own, strict=True), key=rank)]  # (stable: a file's order kept)


def tiny(name: str = "sphere", res: int = 32, n: int = 32, spp: int = 16, **kw):
    """A built-in scene shrunk to ``res`` px and an ``n x n`` backdrop."""
    return load_scene(name).override(resolution=res, backdrop_res=n, spp=spp, **kw)


def plan_of(scene, method: str = "qian", **given):
    """``method``'s plan for ``scene``'s backdrop and seed, its capture parameters ``given`` over its defaults
    (the simulator takes a plan and knows no method)."""
    from envmatte.extract.methods import get_method

    return get_method(method).make_plan(scene.n, scene.render["seed"], **given)


def sim(scene, out, method: str = "qian", plan=None, **kw):
    """``simulate(scene, out)`` of ``method``'s default plan (or ``plan``), quietly; returns the directory."""
    from envmatte.simulate.pipeline import simulate

    return simulate(scene, out, plan=plan_of(scene, method) if plan is None else plan, method=method,
                    progress=False, **kw)


def custom(objects, camera=None, backdrop=None, **top):
    """A scene from tables, on the default camera and backdrop."""
    d = {"objects": objects, **top}
    if camera:
        d["camera"] = camera
    if backdrop:
        d["backdrop"] = backdrop
    return from_dict(d, name="test")


def save_failure(name: str, a: np.ndarray, b: np.ndarray) -> Path:
    """Two images and their scaled difference side by side in ``tests/output/NAME.png``."""
    from PIL import Image

    from envmatte.acquisition.preview import to_srgb8

    OUT.mkdir(exist_ok=True)
    err = np.abs(a - b)
    err = err / max(err.max(), 1e-12)
    Image.fromarray(to_srgb8(np.concatenate([a, b, err], axis=1))).save(OUT / f"{name}.png")
    return OUT / f"{name}.png"


def sphere_world(root: Path, res: int, params: dict) -> dict:
    """The sphere at ``res`` px (backdrop ``2 res``, mono) for the capture tests: the simulator's acquisition
    of ``qian``'s plan at ``params``, and its transports with and without the object."""
    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract.methods import get_method
    from envmatte.simulate import modes
    from envmatte.simulate.pipeline import simulate
    from envmatte.simulate.transport import transports

    scene = load_scene("sphere").override(resolution=res, backdrop_res=2 * res, spp=8, truth_spp=4, channels="mono")
    method = get_method("qian")
    plan = method.plan(scene.n, scene.render["seed"], **method.capture_args(params))
    acq = open_acquisition(simulate(scene, root / "sim", plan=plan, method="qian", progress=False))
    return {"root": root, "scene": scene, "acq": acq, "T": transports(acq),
            "T_ref": modes.trace_channels(scene, with_objects=False)}


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def planted_acquisition(path, n=32, k=2, sigma=0.5, h=6, w=5, blocks=None, seed=0, ambient=0.02, display=None,
                        rows=None, **plan_kw):
    """An acquisition of a separable planted transport, composed exactly by Eq. (1).

    Each pixel sees a rectangle of backdrop texels (rows r0..r1, cols c0..c1) with
    random row and column profiles, so ``W = W_row W_col`` holds exactly and the
    true line weights are known. ``display`` (a scene's ``[display]`` table) shapes
    every pattern; ``rows`` plants one row (and one column) per pixel instead.
    Returns ``(path, truth)`` with the planted
    ``rho``, ``W_row`` ``(P, n)`` and ``W_col`` ``(P, n)``.
    """
    import scipy.sparse as sp

    from envmatte.acquisition import compose, plan
    from envmatte.acquisition import store as acquisition

    rng = np.random.default_rng(seed)
    P = h * w
    p = plan.make_plan(n, k, sigma, seed=seed, **plan_kw)
    Wr, Wc = np.zeros((P, n)), np.zeros((P, n))
    for i in range(P):
        r0, c0 = rng.integers(0, n - 3, size=2)
        hr, hc = blocks if blocks is not None else rng.integers(1, 4, size=2)
        if rows is not None:
            r0, c0, hr, hc = rows[i % len(rows)], rows[i % len(rows)], 1, 1
        Wr[i, r0:r0 + hr] = rng.uniform(0.5, 1.0, hr)
        Wc[i, c0:c0 + hc] = rng.uniform(0.5, 1.0, hc)
    Wr /= Wr.sum(1, keepdims=True)
    Wc /= Wc.sum(1, keepdims=True)
    rho = rng.uniform(0.3, 0.9, P)
    T = sp.csr_matrix(np.einsum("p,pr,pc->prc", rho, Wr, Wc).reshape(P, n * n))
    F = np.full(P, ambient)
    ref_entries = [e for e in p.frames if e["family"] != "frequency"]
    frames = compose.compose(T, F, compose.group(p.frames, n, display)).reshape(h, w, 1, -1)
    # the reference sees the monitor straight on: a different transport, so every pixel is "object"
    ref = compose.compose(sp.identity(n * n, format="csr")[:P], np.zeros(P), compose.group(ref_entries, n, display))
    acquisition.write_acquisition(path, frames, p.frames, n, reference=ref.reshape(h, w, 1, -1),
                                  reference_entries=ref_entries)
    return path, {"rho": rho, "W_row": Wr, "W_col": Wc, "T": T, "F": F, "plan": p}


def planted_block_acquisition(path, n=32, coarse=4, fine=4, coarse_images=16, fine_images=64, P=30, seed=0,
                              ambient=0.02, noise=0.0):
    """An acquisition whose transport is exactly Duan et al.'s model: weights on whole fine blocks.

    Each pixel's light falls on a run of 1-3 adjacent fine blocks (uniform within
    each) inside one or two coarse blocks. Frames are composed exactly by Eq. (1)
    from :func:`acquisition.plan.make_block_plan`'s backdrops (plus Gaussian noise of
    std ``noise``). Returns ``(path, truth)`` with ``T`` (P, n^2), ``F``, ``rho`` and
    ``blocks``: each pixel's ``[(fine row, fine col, weight), ...]``.
    """
    import scipy.sparse as sp

    from envmatte.acquisition import plan

    rng = np.random.default_rng(seed)
    p = plan.make_block_plan(n, coarse, fine, coarse_images, fine_images, seed=seed)
    Gf, s = coarse * fine, n // (coarse * fine)
    T = np.zeros((P, n, n))
    blocks = []
    for i in range(P):
        r, c = rng.integers(0, Gf, 2)
        run = rng.integers(1, 4)
        c = min(c, Gf - run)
        wts = rng.uniform(0.5, 1.0, run)
        wts /= wts.sum()
        blocks.append([(int(r), int(c + j), float(w)) for j, w in enumerate(wts)])
        for j, w in enumerate(wts):
            T[i, r * s:(r + 1) * s, (c + j) * s:(c + j + 1) * s] = w / (s * s)
    rho = rng.uniform(0.4, 0.9, P)
    T = sp.csr_matrix(T.reshape(P, -1) * rho[:, None])
    F = np.full(P, ambient)
    composed_acquisition(path, p.frames, n, T, F, noise=noise, rng=rng)
    return path, {"T": T, "F": F, "rho": rho, "blocks": blocks, "plan": p}


def composed_acquisition(path, entries, n, T, F, noise=0.0, rng=None, width=6, **meta):
    """Frames ``F + T B`` of ``entries`` composed exactly (Eq. (1)), plus Gaussian noise of std ``noise``;
    the reference sees the monitor straight on, so every pixel is "object". Written as ``P / width x width``."""
    import scipy.sparse as sp

    from envmatte.acquisition import compose
    from envmatte.acquisition import store as acquisition

    P = T.shape[0]
    frames = compose.compose(T, F, compose.group(entries, n))
    if noise:
        frames = frames + noise * rng.standard_normal(frames.shape).astype(np.float32)
    ref_entries = [e for e in entries if e["family"] in acquisition.REFERENCE_FAMILIES]
    ref = compose.compose(sp.identity(n * n, format="csr")[:P], np.zeros(P), compose.group(ref_entries, n))
    h = P // width
    return acquisition.write_acquisition(path, frames.reshape(h, width, 1, -1), entries, n,
                                         reference=ref.reshape(h, width, 1, -1), reference_entries=ref_entries, **meta)


@pytest.fixture
def browser_page():
    """A page of the system Chromium driven by Playwright (no browser download), and the list its console
    errors and uncaught exceptions are collected in; skips without Debian's ``chromium`` or ``playwright``."""
    import shutil

    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed")
    sync = pytest.importorskip("playwright.sync_api")
    errors = []
    with sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        yield page, errors
        browser.close()
