"""Sweeps that lose nothing: killed with SIGKILL mid-run and resumed, or two sharing one cache at once.

Real subprocesses (``envmatte sweep sweeps/quick.toml --test``), as a user runs them. Issue 13 reported
the second failure: two sweeps started a second apart recorded 4 of 6 runs as failed (``FileExistsError``
on an acquisition and a matte, ``Directory not empty`` renaming an image folder).
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

QUICK = Path(__file__).parents[1] / "sweeps" / "quick.toml"
#: The columns that must agree between two runs of one sweep (timings and hosts differ).
SKIP = ("seconds", "created", "time")


def sweep(out: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "envmatte", "sweep", str(QUICK), "-o", str(out), "--test"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def results(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if not any(s in k for s in SKIP)} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "quick"
    p = sweep(out)
    _, err = p.communicate(timeout=900)
    assert p.returncode == 0, err
    return results(out)


def test_two_sweeps_sharing_a_cache_both_finish(reference, tmp_path):
    out = tmp_path / "shared"
    first = sweep(out)
    time.sleep(1.0)
    second = sweep(out)
    for p in (first, second):
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err
    rows = results(out)
    assert [r["reason"] for r in rows if r["status"] == "error"] == []
    assert rows == reference
    assert not list((out / "cache").rglob("*.partial-*")) and not list((out / "cache").rglob("*.tmp-*"))


def test_a_sweep_killed_mid_run_resumes_to_the_same_results(reference, tmp_path):
    out = tmp_path / "killed"
    p = sweep(out, start_new_session=True)
    # kill it once some but not all stages are done
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and not list((out / "cache" / "mattes").glob("*.zarr.json")):
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert not (out / "results.csv").exists()
    resumed = sweep(out)
    _, err = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, err
    assert results(out) == reference


def _score_or_die(row: dict, pause: float) -> dict:
    """A scoring that kills its own process for the row that asks (as the system does when memory runs out)."""
    time.sleep(pause)  # so the other rows are still pending when the pool breaks
    if row["die"]:
        os.kill(os.getpid(), signal.SIGKILL)
    if row["raise"]:
        raise ValueError("a metric failed")
    return {**row, "scored": True}


def test_a_scoring_process_killed_fails_its_own_run_only():
    # sweeps/methods.toml once lost 10 of 48 runs to one OOM-killed scoring process: the broken pool failed
    # every run still pending with BrokenProcessPool
    from envmatte.evaluate.local import score_processes

    rows = [{"status": "ok", "i": i, "die": i == 2, "raise": i == 4} for i in range(6)]
    ticks = []
    out = score_processes(rows, _score_or_die, (0.3,), 2, lambda: ticks.append(1))
    assert [r["i"] for r in out] == list(range(6))
    assert out[2]["status"] == "error" and "process died" in out[2]["reason"]
    assert out[4]["status"] == "error" and out[4]["reason"] == "ValueError: a metric failed"
    assert all(out[i].get("scored") for i in (0, 1, 3, 5))
    assert len(ticks) == 6
