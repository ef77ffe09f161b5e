"""One acquisition extracted on a Dask cluster (issue 31): a real ``dask scheduler`` and two ``dask worker``
processes on loopback, the matte against the local run's, array for array."""

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from envmatte.extract import cluster
from envmatte.extract.pipeline import extract
from tests.conftest import sim, tiny

pytestmark = pytest.mark.xdist_group("cluster")  # one cluster for the file's tests

DASK = Path(sys.executable).with_name("dask")


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """The address of a scheduler with two single-threaded worker processes (as ``docs`` tells a user to start
    them for the methods that hold the GIL)."""
    from dask.distributed import Client

    root = tmp_path_factory.mktemp("cluster")
    file = root / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", file], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if file.exists() and file.stat().st_size:
                break
            time.sleep(0.1)
        procs += [subprocess.Popen([DASK, "worker", "--scheduler-file", file, "--nthreads", "1", "--no-dashboard",
                                    "--name", f"w{i}", "--local-directory", root / f"w{i}"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(2)]
        with Client(scheduler_file=str(file), timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            yield client.scheduler.address
            client.shutdown()  # the scheduler and its workers at once (terminated one by one, 8 s)
    finally:
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture(scope="module")
def acquisition(tmp_path_factory):
    """The goblet at 64 x 64 (n = 32), camera noise 0.02, with its references: four chunks of 32 x 32 (with the
    noise ``qian-coherent``'s second pass solves some pixels again: 3 of 857, measured)."""
    return sim(tiny("goblet", res=64, n=32, noise=0.02), tmp_path_factory.mktemp("acq") / "goblet")


def _same(a, b):
    for f in dataclasses.fields(a):
        if isinstance(getattr(a, f.name), np.ndarray):
            np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)


@pytest.mark.parametrize("method", ["qian", "qian-coherent"])
def test_the_cluster_gives_the_local_matte(scheduler, acquisition, method, monkeypatch):
    """A task per 32 x 32 chunk (four blocks, so ``qian-coherent``'s second pass reads its neighbours' borders
    from other tasks): every array of the matte is the local run's, and both workers read the acquisition."""
    from dask.distributed import Client

    monkeypatch.setattr(cluster, "BLOCK", 1024)
    local = extract(acquisition, method=method, progress=False, workers=1)
    with Client(scheduler) as client:
        client.run(cluster._open_at.cache_clear)
        there = extract(acquisition, method=method, progress=False, scheduler=client)
        opened = client.run(lambda: cluster._open_at.cache_info().currsize)
    assert len(opened) == 2 and all(v >= 1 for v in opened.values()), opened
    assert there.meta["cluster"]["workers"] == 2 and there.pixels.size > 100
    if method == "qian-coherent":
        # the second pass did something to check: some pixels were solved again on their neighbours' supports
        assert local.meta["resolved_fraction"] > 0
        assert there.meta["resolved_fraction"] == local.meta["resolved_fraction"]
    _same(there, local)


def test_a_neighbour_pass_sees_only_its_border(rng):
    """A block's view of a neighbour's first pass: its pixels in the window (the block and one pixel around it),
    nothing further in."""
    w = 64
    px = np.arange(w * w, dtype=np.int64)
    first = {"px": px, "out": {"v": px.astype(float)}}
    got, out = cluster._border(first, w, cluster._halo((32, 64, 0, 32), (64, 64)))  # the block below-left
    y, x = got // w, got % w
    # of a first pass over the whole image: the block's 32 x 32 and the row and column around it
    assert set(y) == set(range(31, 64)) and set(x) == set(range(0, 33)) and len(got) == 33 * 33
    np.testing.assert_array_equal(out["v"], got)
    # the block above it gives its last row, no more; a block without foreground pixels, nothing
    sel = (px // w < 32) & (px % w < 32)
    above = {"px": px[sel], "out": {"v": px[sel].astype(float)}}
    got, _ = cluster._border(above, w, (31, 64, 0, 33))
    np.testing.assert_array_equal(got, 31 * w + np.arange(32))
    assert cluster._border({"px": px[:0], "out": None}, w, (31, 64, 0, 33))[1] is None


def test_the_command_line_extracts_on_a_cluster(scheduler, acquisition, tmp_path):
    from envmatte.cli import main
    from envmatte.extract.matte import load_matte

    assert main(["extract", str(acquisition), "-o", str(tmp_path / "m.zarr"), "--scheduler", scheduler, "-q"]) == 0
    _same(load_matte(tmp_path / "m.zarr"), extract(acquisition, progress=False, workers=1))
    with pytest.raises(ValueError, match="give one or the other"):
        extract(acquisition, progress=False, workers=2, scheduler=scheduler)


def test_a_blocks_window_gives_its_pixels_the_neighbours_the_whole_image_gives(rng):
    """``qian-coherent``'s neighbour test (:func:`marginals.neighbour_spread`) of a block's pixels from its window
    (its own first pass and the borders of the eight blocks around it) equals the whole image's, at every pixel
    of the block: edges and corners included, over random sparse marginals with holes in the foreground."""
    from envmatte.extract import marginals
    from envmatte.extract.stream import window

    h = w = 96
    fg = rng.random((h, w)) > 0.2
    px = np.flatnonzero(fg).astype(np.int64)
    out = {"index": rng.integers(0, 64, (len(px), 4)), "weight": rng.random((len(px), 4))}
    whole = window(px, out, w, (0, h, 0, w))
    bl = cluster.blocks((h, w), (32, 32), 1024)
    # each block's first pass, as its task holds it
    firsts = [{"px": px[sel], "out": {k: v[sel] for k, v in out.items()}}
              for sel in (np.isin(px, _flat(b, w)) for b in bl)]
    for b in bl:
        view = cluster._halo(b, (h, w))
        parts = [cluster._border(f, w, view) for f, o in zip(firsts, bl, strict=True) if cluster._meets(o, view)]
        local = window(np.concatenate([p for p, _ in parts]),
                       {k: np.concatenate([o[k] for _, o in parts]) for k in out}, w, view)
        mine = px[np.isin(px, _flat(b, w))]
        y, x = mine // w, mine % w
        lp = (y - view[0]) * (view[3] - view[2]) + (x - view[2])
        got = marginals.neighbour_spread(lp, local["lookup"].ravel()[lp], local["lookup"], local["index"],
                                         local["weight"], 64)
        want = marginals.neighbour_spread(mine, whole["lookup"].ravel()[mine], whole["lookup"], whole["index"],
                                          whole["weight"], 64)
        for g, t in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, t)


def _flat(b, w):
    y0, y1, x0, x1 = b
    return (np.arange(y0, y1)[:, None] * w + np.arange(x0, x1)).ravel()
