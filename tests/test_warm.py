"""The kernels' warm-up (``extract/warm.py``, run by ``run.sh`` after installing): every method extracts its tiny
acquisition, in colour where it reads colour, and a method that refuses every variant is reported, not hidden."""

from __future__ import annotations

import numpy as np

from envmatte.extract import warm

PLUGIN = """
import dataclasses
from envmatte.errors import AcquisitionError
from tests.plugins.lstsq_method import METHOD as LSTSQ


def colour_only(acq):
    if len(acq.manifest["channels"]) != 3:
        raise AcquisitionError("this method reads one camera channel per display primary")
    LSTSQ.needs(acq)


def never(acq):
    raise AcquisitionError("this method reads nothing")


METHOD = LSTSQ
COLOUR = dataclasses.replace(LSTSQ, name="colour-lstsq", needs=colour_only)
NEVER = dataclasses.replace(LSTSQ, name="never", needs=never)
"""


def test_the_tiny_transport_is_what_it_says():
    T = warm.transport(mixtures=True).toarray().reshape(warm.H * warm.W, warm.N, warm.N)
    plain = warm.transport(mixtures=False).toarray().reshape(warm.H * warm.W, warm.N, warm.N)
    # one rectangle per pixel, and a second, apart from it, on every third pixel
    rows = [(np.flatnonzero(t.any(axis=1)), np.flatnonzero(p.any(axis=1))) for t, p in zip(T, plain, strict=True)]
    gaps = [np.any(np.diff(r) > 1) for r, _ in rows]
    assert gaps == [i % 3 == 0 for i in range(len(rows))]
    assert not any(np.any(np.diff(p) > 1) for _, p in rows)
    # most neighbours' rectangles overlap (the neighbour passes have supports to compare): 95 of the 112
    # pairs of this seed
    lit = plain > 0
    pairs = [(i, i + 1) for i in range(warm.H * warm.W) if i % warm.W < warm.W - 1] + [
        (i, i + warm.W) for i in range(warm.H * warm.W - warm.W)]
    assert np.mean([np.any(lit[a] & lit[b]) for a, b in pairs]) > 0.8
    assert np.all(plain.sum(axis=(1, 2)) > 0.29) and np.all(plain.sum(axis=(1, 2)) < 0.91)


def test_each_method_runs_on_what_it_can_read(tmp_path, monkeypatch):
    (tmp_path / "mine.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    what = warm.warm_method(f"{tmp_path / 'mine.py'}:METHOD")[2]
    assert what == "compiled (1 channel(s))", what
    assert warm.warm_method(f"{tmp_path / 'mine.py'}:COLOUR")[2] == "compiled (3 channel(s))"
    said = []
    got = warm.warm([f"{tmp_path / 'mine.py'}:NEVER", "dft"], processes=1, log=said.append)
    assert [w[2] for w in got] == ["refused both: this method reads nothing", "compiled (1 channel(s))"]
    assert said[-1].startswith("the extraction's kernels in numba's cache:") and "refused both" in said[0]


def test_a_method_warms_after_its_base_in_one_process():
    """``qian-diagonal``'s ``base`` defaults to ``qian-coherent``: one group, the base first (two processes
    compiled the base's kernels twice at once); a chain of bases and a cycle of them stay in one group each."""
    from types import SimpleNamespace

    from envmatte.extract.methods import METHODS, get_method
    from envmatte.registry import Parameter

    got = warm.groups({name: get_method(name) for name in METHODS})
    assert sorted(n for g in got for n in g) == sorted(METHODS)
    assert ["qian-coherent", "qian-diagonal"] in got and len(got[0]) == 2

    def entry(default):
        return SimpleNamespace(parameters=(Parameter("base", default, ""), Parameter("k", 2, "")))

    made = {"c": entry("b"), "a": entry(None), "b": entry("a"), "x": entry("y"), "y": entry("x"), "z": entry("zz")}
    assert warm.groups(made) == [["a", "b", "c"], ["x", "y"], ["z"]]


KERNEL = """
import dataclasses
from numba import njit
from tests.plugins.lstsq_method import METHOD as LSTSQ


@njit(cache=True)
def doubled(x):
    return 2.0 * x


def extract(acq, fg, **kw):
    assert doubled(1.5) == 3.0
    return LSTSQ.extract(acq, fg, **kw)


METHOD = dataclasses.replace(LSTSQ, name="kernel-lstsq", extract=extract)
"""


def test_the_warm_up_leaves_its_kernels_in_numbas_cache(tmp_path):
    """A method with a kernel of its own: after ``python -m envmatte.extract.warm``, numba's cache (here its
    own folder, ``NUMBA_CACHE_DIR``) holds the kernel, which a later process loads instead of compiling."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "kernel_method.py").write_text(KERNEL)
    cache = tmp_path / "cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH", "")])}
    ran = subprocess.run([sys.executable, "-m", "envmatte.extract.warm", f"{tmp_path / 'kernel_method.py'}:METHOD"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    assert "kernel_method.py:METHOD: " in ran.stdout and "compiled (1 channel(s))" in ran.stdout
    assert "kernel_method.doubled" in [p.name.split("-")[0] for p in cache.rglob("*.nbi")]
