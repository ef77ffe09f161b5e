"""Every script of ``benchmarks/`` and ``experiments/`` runs, at a tiny size, and prints what it says it prints.

The scripts are collected by glob, so a new one without an entry in :data:`TINY` fails here. Each runs in this
process (``main(argv)``: no interpreter, Mitsuba or numba start-up per script) with options that shrink it (a
16-32 px camera, n = 32-128, 2-4 spp, one seed); the scripts that read a finished sweep share one tiny sweep
(the :func:`sweep` fixture). Where a script starts processes, the smoke run asks it not to (``--in-process``,
``--workers 1``; ``extract_throughput.py`` without ``--memory``), but ``cluster_scale.py``'s one-worker cluster.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import re
import sys
from pathlib import Path

import pytest

from envmatte.evaluate import sweep as sw

ROOT = Path(__file__).parents[1]
SCRIPTS = sorted(p.relative_to(ROOT).as_posix() for f in ("benchmarks", "experiments") for p in (ROOT / f).glob("*.py"))
#: Sizes shared by the simulating scripts: a 16 px camera, a 32 x 32 backdrop, 2 spp.
SMALL = ["--resolution", 16, "--n", 32, "--spp", 2]
#: The rig's world (experiments/rig_battery.py, shared by blur_sweep.py): big enough for its import checks.
RIG = ["--resolution", 32, "--n", 64, "--spp", 4]

# tiny images leave the noise estimate too few background pixels (the extraction says so and goes on)
pytestmark = pytest.mark.filterwarnings("ignore:no camera noise estimate:UserWarning")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A finished tiny sweep: the sphere under ``qian``, ``qian-coherent`` and ``dft``, seeds 0 and 1 (the
    identifiability script compares two traces), with the seed-0 ``qian`` run's acquisition and matte."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "s.toml").write_text('[grid]\nscene = ["sphere"]\nmethod = ["qian", "qian-coherent", "dft"]\nk = [2]\n'
                                 "sigma = [0.25]\nthreshold = [0.5]\nseed = [0, 1]\n[settings]\nresolution = 16\n"
                                 "backdrop_res = 32\nspp = 2\ntruth_spp = 2\n")
    out = root / "out"
    rows = sw.read_results(sw.run_sweep(sw.load_sweep(root / "s.toml"), out, progress=False, workers=1))
    assert [r["status"] for r in rows] == ["ok"] * 6
    first = next(r for r in rows if r["method"] == "qian" and r["seed"] == 0)
    return {"out": out, "rows": rows, "acq": out / "cache" / "acquisitions" / first["acquisition"],
            "matte": out / "cache" / "mattes" / f"{first['matte']}.zarr"}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """One folder for the rig's world: whichever of rig_battery.py and blur_sweep.py runs first makes it."""
    return tmp_path_factory.mktemp("rig")


def table(text: str, head: str) -> list[list[str]]:
    """The cells of each data row of the Markdown table in ``text`` whose heading row starts with ``head``: its
    ``|`` lines up to the next empty line (lines between them are others' output, such as a subprocess's)."""
    lines = text.splitlines()
    i = next((i for i, line in enumerate(lines) if line.startswith(head)), None)
    assert i is not None, f"no table headed {head!r} in:\n{text}"
    assert set(lines[i + 1]) == {"|", "-"}, lines[i + 1]
    end = next((j for j in range(i, len(lines)) if not lines[j]), len(lines))
    rows = [[c.strip() for c in line[1:-1].split("|")] for line in lines[i + 2:end] if line.startswith("|")]
    assert all(len(r) == lines[i].count("|") - 1 for r in rows), rows
    return rows


def finite(*cells: str) -> list[float]:
    """The numbers in ``cells`` (``12.5%``, ``0.41 (1.02x)``, ``59/60`` included), each asserted finite."""
    values = []
    for token in (t for c in cells for t in re.split(r"[\s/(),:;=]+", c)):
        try:
            values.append(float(token.rstrip("%x")))
        except ValueError:
            continue
    assert values and all(math.isfinite(v) for v in values), cells
    return values


class Tiny:
    """What a script's check gets: ``run(*argv)`` (its stdout and ``main``'s result), a folder, the fixtures."""

    def __init__(self, script: str, request, tmp: Path, capsys, monkeypatch):
        self.script, self.tmp, self.capsys, self.monkeypatch = script, tmp, capsys, monkeypatch
        self.fixture = request.getfixturevalue  # the sweep only for the scripts that ask for it

    def run(self, *argv) -> tuple[str, object]:
        path = ROOT / self.script
        self.monkeypatch.syspath_prepend(str(path.parent))  # blur_sweep.py imports rig_battery.py beside it
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        # under its own name: numba's cache (dgs_kernel.py) finds a module's compiled functions by it
        self.monkeypatch.setitem(sys.modules, path.stem, module)
        spec.loader.exec_module(module)
        self.capsys.readouterr()
        result = module.main([str(a) for a in argv])
        return self.capsys.readouterr().out, result


#: Each script's tiny run and what its output must show.
TINY: dict = {}


def tiny(script: str):
    """Registers a script's tiny run and check."""
    return lambda check: TINY.setdefault(script, check)


@tiny("benchmarks/cached_runs.py")
def _cached_runs(t: Tiny):
    out, _ = t.run(t.fixture("sweep")["out"], "--columns", "mse", "transport_w1_px")
    rows = table(out, "| scene | method | T | sigma | noise | runs | MSE | transport W1 px | MSE range / mean |")
    assert sorted(r[1] for r in rows) == ["dft", "qian", "qian-coherent"] and {r[5] for r in rows} == {"2"}
    assert finite(*(c for r in rows for c in r[6:]))


@tiny("benchmarks/camera_noise.py")
def _camera_noise(t: Tiny):
    out, _ = t.run("--noise", 0.04, *SMALL, "--truth-spp", 2)
    assert out.startswith("shot noise 0.04:")
    lines = [line for line in out.splitlines() if "MSE" in line]
    assert len(lines) == 4 + 3 and "std at 0.5" in lines[-2] and finite(*lines)


@tiny("benchmarks/cluster_scale.py")
def _cluster_scale(t: Tiny):
    out, _ = t.run("--resolution", 64, "--n", 64, "--radius", 0.3, "--workers", 1, "--keep", t.tmp)
    rows = table(out, "| workers | wall (s) |")
    assert [r[0] for r in rows] == ["1", "8 (projected)"] and rows[0][2] == "1.00x" and finite(*rows[1][1:])


@tiny("benchmarks/compare_results.py")
def _compare_results(t: Tiny):
    csv_path = t.fixture("sweep")["out"] / "results.csv"
    out, code = t.run(csv_path, csv_path)
    assert code == 0 and out.strip().endswith(": 0 differ")
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    rows[2][rows[0].index("mse")] += "1"  # run 1's MSE, one digit longer
    with open(t.tmp / "after.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    out, code = t.run(csv_path, t.tmp / "after.csv")
    assert code == 1 and "row 1 " in out and out.strip().endswith(": 1 differ")


@tiny("benchmarks/diagonal_overhead.py")
def _diagonal_overhead(t: Tiny):
    out, ratios = t.run("--resolution", 16, "--n", 32, "--spp", 2, "--repeats", 1)
    assert len(ratios) == 1 and ratios[0] > 0 and out.splitlines()[-1].startswith("median ratio")

@tiny("benchmarks/dgs_kernel.py")
def _dgs_kernel(t: Tiny):
    out, _ = t.run("--repeats", 4)
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert out.count("us per") == 3 and len(rows) == 6 + 6 + 4 and finite(*(c for r in rows for c in r))


@tiny("benchmarks/dgs_replay.py")
def _dgs_replay(t: Tiny):
    problems = t.tmp / "cap.pkl"
    out, _ = t.run("--capture", t.fixture("sweep")["acq"], "--problems", problems, "--every", 1, "--save", "base")
    assert problems.exists() and problems.with_name("cap.base.out.pkl").exists() and "iterations" in out
    out, _ = t.run("--problems", problems, "--against", "base", "--floor")
    assert "same support on 100.000% of problems" in out and finite(out.split("floor:")[1])  # deterministic


@tiny("benchmarks/draw_spread.py")
def _draw_spread(t: Tiny):
    out, _ = t.run(*SMALL, "--seeds", 0)
    lines = out.splitlines()
    assert [line.split()[:4] for line in lines] == [["candidates", c, "seed", "0"] for c in ("1", "64")] and finite(
        *(line.split("]]:")[1] for line in lines))


@tiny("benchmarks/end_to_end.py")
def _end_to_end(t: Tiny):
    out, _ = t.run("sphere", *SMALL)
    lines = out.splitlines()
    assert lines[1].split()[:4] == ["MSE", "over", "the", "mask"] and len(lines) == 6
    assert [line[:18].strip() for line in lines[2:]] == ["method", "oracle T=0.5", "oracle T=0", "noise floor"]
    assert len(finite(*(line[18:] for line in lines[2:]))) == 4 * 3


@tiny("benchmarks/extract_throughput.py")
def _extract_throughput(t: Tiny):
    out, _ = t.run("--pixels", 20, "--n", 32, "--resolution", 16, "--spp", 2, "--ks", 2, "--per-pixel", 2)
    rows = [line.split() for line in out.splitlines() if line.startswith(" 2 ")]
    assert [r[1] for r in rows] == ["dft", "qian/dgs", "per-pixel"] and finite(*(c for r in rows for c in r[2:6]))


@tiny("benchmarks/fft_operator.py")
def _fft_operator(t: Tiny):
    out, _ = t.run("--pixels", 4)
    rows = [line.split() for line in out.splitlines()[1:]]
    assert len(rows) == 4 * 6 and {r[-1] for r in rows} <= {"fft", "dense"} and finite(*(c for r in rows for c in r[:-1]))


@tiny("benchmarks/methods_speed.py")
def _methods_speed(t: Tiny):
    out, _ = t.run("qian", "duan", "--scene", "sphere", "--resolution", 16, "--n", 128, "--spp", 2, "--repeats", 1)
    assert "qian: simulated 40 images" in out and "duan: simulated 340 images" in out
    assert re.search(r"round 1 ratios to qian: duan \d+\.\d\dx", out)


@tiny("benchmarks/methods_table.py")
def _methods_table(t: Tiny):
    out, used = t.run(t.fixture("sweep")["out"])
    rows = table(out, "| run | images |")
    assert [r[0].split()[0] for r in rows] == ["dft", "qian", "qian-coherent"] and finite(*(c for r in rows for c in r[1:-1]))
    assert "| the papers say |" in out.splitlines()[2] and [r[0] for r in table(out, "| scene | dft k=2")] == ["sphere"]
    again, twice = t.run(t.fixture("sweep")["out"], t.fixture("sweep")["out"])  # (replacing, not adding to)
    assert again == out and len(twice) == len(used) == len(t.fixture("sweep")["rows"])


@tiny("benchmarks/paper_scale.py")
def _paper_scale(t: Tiny):
    out, _ = t.run("--scene", "sphere", *SMALL, "--truth-spp", 2, "--in-process")
    rows = [line.split() for line in out.splitlines() if line.startswith("    1 ")]
    assert [r[1] for r in rows] == ["qian", "dft", "qian-coherent"] and rows[1][-1] == "1.00x" and finite(*(
        c for r in rows for c in r[2:]))


@tiny("benchmarks/profile_tile.py")
def _profile_tile(t: Tiny):
    out, rows = t.run(t.fixture("sweep")["acq"], "--method", "qian", "--tile", 0, 8, 0, 16, "--top", 5)
    assert out.startswith("qian: ") and len(rows) == len(table(out, "| function")) == 5 and 0 < sum(dict(rows).values()) <= 1


@tiny("benchmarks/registration.py")
def _registration(t: Tiny):
    out, rows = t.run("--rigs", 1, "--resolution", 32)  # (at 32 px the solid photos show too little: NaN)
    assert [r[0] for r in table(out, "| rig | shake |")] == ["0", "mean"] and rows[0]["pattern_measured"] > 0
    assert finite(str(rows[0]["seconds"]), str(rows[0]["pattern_rms"]))


@tiny("benchmarks/simulate_modes.py")
def _simulate_modes(t: Tiny):
    out, _ = t.run("--frames", 30, "--resolution", 16, "--backdrop-res", 32, "--spp", 2)
    assert "frames=30" in out and "frames identical: True" in out and finite(out.splitlines()[-1])


@tiny("benchmarks/transport_maps.py")
def _transport_maps(t: Tiny):
    png = t.tmp / "w1.png"
    out, _ = t.run(t.fixture("sweep")["out"], "--scene", "sphere", "--seed", 0, "-o", png)
    assert out.strip() == f"wrote {png}" and png.read_bytes()[:4] == b"\x89PNG"


@tiny("benchmarks/variant_switch.py")
def _variant_switch(t: Tiny):
    out, _ = t.run("--rounds", 1)
    assert "s per switch" in out and len(finite(out.split(":", 1)[1])) == 2


@tiny("experiments/blur_sweep.py")
def _blur_sweep(t: Tiny):
    out, _ = t.run("-o", t.tmp, "--world", t.fixture("rig"), "--sigmas", 0.7, "--methods", "qian", *RIG)
    rows = table(out, "| lens blur (px) | `qian` MSE sharp truth |")
    assert [r[0] for r in rows] == ["0.7"] and (t.tmp / "table.md").read_text().strip() in out and finite(*rows[0])


@tiny("experiments/diagonal_cells.py")
def _diagonal_cells(t: Tiny):
    out, _ = t.run(t.tmp, "--scenes", "sphere", *SMALL, "--truth-spp", 2, "--in-process")
    rows = table(out, "| scene | spp | refit | MSE | / oracle |")  # (the envmatte commands' lines come between)
    assert [r[2] for r in rows] == ["product", "texels", "texels + cells", "cells", "cell oracle"]
    assert finite(*(c for r in rows for c in r[3:])) and (t.tmp / "sphere-2" / "coherent.zarr").exists()


@tiny("experiments/diagonal_table.py")
def _diagonal_table(t: Tiny):
    out, _ = t.run(t.fixture("sweep")["out"])
    rows = table(out, "| scene | run | sigma | images | MSE |")
    assert sorted(r[1] for r in rows) == ["dft"] * 2 + ["qian T = 0.5"] * 2 + ["qian-coherent"] * 2 and finite(
        *(c for r in rows for c in r[3:]))


@tiny("experiments/fig2_tables.py")
def _fig2_tables(t: Tiny):
    out, _ = t.run(t.fixture("sweep")["out"])
    rows = table(out, "| k | sigma 0.25 | `dft` |")
    assert [r[0] for r in rows] == ["2"] and "6 runs; stage seconds" in out and finite(*rows[0])


@tiny("experiments/frame_ambiguity.py")
def _frame_ambiguity(t: Tiny):
    out, _ = t.run((s := t.fixture("sweep"))["acq"], "--matte", s["matte"], "--pixels", 5, "--workers", 1)
    rows = table(out, "| acquisition | pixels | determined |")
    assert len(rows) == 1 and rows[0][1] == "5" and finite(*rows[0][1:])


@tiny("experiments/gamma_harmonics.py")
def _gamma_harmonics(t: Tiny):
    out, _ = t.run("-o", t.tmp / "g.png")
    assert (t.tmp / "g.png").exists() and out.count("weight on the true row") == 3
    # pre-compensated patterns put every peak on the row's own frequency: all its weight on the true row
    assert "pre-compensated: weight on the true row 1.000" in out


@tiny("experiments/rig_battery.py")
def _rig_battery(t: Tiny):
    out, _ = t.run("-o", t.fixture("rig"), "--cases", "ideal", "--methods", "qian", *RIG)
    rows = table(out, "| case | imported | order |")
    assert [r[:3] for r in rows] == [["simulator's own acquisition", "", ""], ["ideal", "yes", "confirmed"]]
    assert rows[1][5].endswith("(1.00x)") and (t.fixture("rig") / "results.json").exists() and finite(rows[1][5], rows[1][7])


@tiny("experiments/separability_flag.py")
def _separability_flag(t: Tiny):
    out, _ = t.run(t.fixture("sweep")["out"], "--seed", 0)
    rows = table(out, "| scene | run | non-separable (truth) | flagged |")
    assert [r[1] for r in rows] == ["dft", "qian T = 0.5", "qian-coherent"]
    finite(*(c for r in rows for c in r[2:5] + r[6:]))  # (recall is NaN without a non-separable pixel)


@tiny("experiments/support_limit.py")
def _support_limit(t: Tiny):
    s = t.fixture("sweep")
    out, _ = t.run("--n", 64, "--sizes", 1, 4, "--trials", 2, "--width", 4, "--workers", 1,
                   "--acquisition", s["acq"], "--matte", s["matte"])
    planted = table(out, "| K rows | scattered: exact |")
    assert [r[0] for r in planted] == ["1", "4"] and planted[0][1] == "100%"  # one row is always recovered
    real = table(out, "| true support | pixels |")
    assert real and math.isclose(sum(finite(*(r[1] for r in real))), 100, abs_tol=0.5)


@tiny("experiments/transport_identifiability.py")
def _transport_identifiability(t: Tiny):
    out, _ = t.run(t.fixture("sweep")["out"])
    rows = table(out, "| scene | traces 0 vs 1: W1 px |")
    assert [r[0] for r in rows] == ["sphere"] and finite(*rows[0][1:])


@tiny("experiments/two_region_pixel.py")
def _two_region_pixel(t: Tiny):
    png = t.tmp / "panel.png"
    out, _ = t.run("--resolution", 32, "--n", 128, "--spp", 4, "-o", png)
    assert out.startswith(f"wrote {png}: pixel (") and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("script", SCRIPTS)
def test_script_runs_at_a_tiny_size(script, request, tmp_path, capsys, monkeypatch):
    if script not in TINY:
        pytest.fail(f"{script} has no tiny run: add one to tests/test_scripts.py's TINY (and options to shrink it)")
    TINY[script](Tiny(script, request, tmp_path, capsys, monkeypatch))


def test_every_tiny_run_is_of_a_script():
    assert sorted(TINY) == SCRIPTS
