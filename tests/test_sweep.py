"""Sweeps: grids as data, skip reasons, content-addressed caching, resumption, corrupt entries."""

import json
import re
from pathlib import Path

import pytest

from envmatte import cli
from envmatte.evaluate import sweep as sw
from envmatte.extract.families import families

QUICK = Path(__file__).parents[1] / "sweeps" / "quick.toml"


def _tiny(tmp_path, **grid):
    g = {"scene": ["sphere"], "method": ["qian", "dft"], "k": [2], "sigma": [0.25, 0.5], **grid}
    text = "[grid]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in g.items())
    text += "[settings]\nresolution = 24\nbackdrop_res = 32\nspp = 4\ntruth_spp = 4\n"
    p = tmp_path / "s.toml"
    p.write_text(text)
    return sw.load_sweep(p)


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in (out / "cache").rglob("*.json")}


def test_grid_skips_and_results(tmp_path):
    s = _tiny(tmp_path, k=[2, 3])
    rows = sw.read_results(sw.run_sweep(s, tmp_path / "out", progress=False))
    assert len(rows) == 8
    status = {(r["method"], r["k"], r["sigma_requested"]): (r["status"], r["reason"]) for r in rows}
    assert status[("qian", 2, 0.25)][0] == "ok"
    assert "1 or even" in status[("qian", 3, 0.5)][1]
    # dft takes no sigma: its rows say so (None), and the second is the first again
    dft = [r for r in rows if r["method"] == "dft" and r["k"] == 2]
    assert [r["status"] for r in dft] == ["ok", "skipped"] and "takes no sigma" in dft[1]["reason"]
    assert all(r["sigma_requested"] is None or r["sigma_requested"] != r["sigma_requested"] for r in dft)
    ok = [r for r in rows if r["status"] == "ok"]
    for r in ok:
        assert r["mse"] > 0 and r["m"] > 0 and r["extract_seconds"] > 0 and r["simulate_seconds"] > 0
    dft = next(r for r in ok if r["method"] == "dft")
    assert dft["sigma"] > 1  # every frame captured, whatever sigma the grid asked
    prov = json.loads((tmp_path / "out" / "provenance.json").read_text())
    assert prov["sweep_file"] and "mitsuba" in prov["versions"]


def test_rerun_does_no_work_and_corrupt_entries_are_redone(tmp_path):
    s = _tiny(tmp_path, method=["qian"])
    out = tmp_path / "out"
    first = sw.read_results(sw.run_sweep(s, out, progress=False))
    before = _mtimes(out)
    again = sw.read_results(sw.run_sweep(s, out, progress=False))
    assert _mtimes(out) == before
    assert [r["mse"] for r in again] == [r["mse"] for r in first]
    # corrupt one metrics entry and one matte: both are detected and recomputed
    metrics = sorted((out / "cache" / "metrics").glob("*.metrics"))[0]
    metrics.write_text("{ garbage")
    matte = sorted((out / "cache" / "mattes").glob("*.zarr"))[0]
    (matte / "zarr.json").write_text("nope")
    third = sw.read_results(sw.run_sweep(s, out, progress=False))
    assert [r["mse"] for r in third] == pytest.approx([r["mse"] for r in first])
    assert json.loads(metrics.read_text())["mse"] > 0


def test_scoring_in_processes_matches_one_process(tmp_path):
    # the runs are scored after every extraction, in spawned processes that share the truth's oracle on disk:
    # the rows must be those of scoring in this process, value for value
    s = _tiny(tmp_path, method=["qian"])
    one = sw.read_results(sw.run_sweep(s, tmp_path / "one", progress=False, workers=1))
    two = sw.read_results(sw.run_sweep(s, tmp_path / "two", progress=False, workers=2))
    keys = ["mse", "oracle_mse", "separability_mse", "capture_mse", "transport_w1_px", "non_separable"]
    assert len(one) == len(two) >= 2 and all(r["status"] == "ok" for r in one + two)
    assert [[r[k] for k in keys] for r in one] == [[r[k] for k in keys] for r in two]
    # one ground truth: each of its per-truth values made once (the oracle without and with the threshold,
    # separability, capture, ghosts, and the cells the truth lights for the mattes' one pixel set), whatever
    # the number of runs and processes
    assert len(list((tmp_path / "two" / "cache" / "truth").glob("*.npy"))) == 6


def test_interrupted_sweep_resumes(tmp_path, monkeypatch):
    s = _tiny(tmp_path, method=["qian"])
    out = tmp_path / "out"
    import envmatte.extract.pipeline as ep

    real = ep.extract
    calls = []

    def flaky(acq, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")  # the machine went away mid-sweep
        return real(acq, **kw)

    monkeypatch.setattr(ep, "extract", flaky)
    with pytest.raises(KeyboardInterrupt):
        sw.run_sweep(s, out, progress=False)
    done = _mtimes(out)
    monkeypatch.setattr(ep, "extract", real)
    rows = sw.read_results(sw.run_sweep(s, out, progress=False))
    assert all(r["status"] == "ok" for r in rows)
    # what was finished before the interruption was not redone
    assert all(_mtimes(out)[p] == t for p, t in done.items())


def test_errors_are_recorded_not_raised(tmp_path, monkeypatch):
    s = _tiny(tmp_path, method=["qian"], sigma=[0.5])
    import envmatte.extract.pipeline as ep

    def broken(acq, **kw):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(ep, "extract", broken)
    rows = sw.read_results(sw.run_sweep(s, tmp_path / "out", progress=False))
    assert rows[0]["status"] == "error" and "solver exploded" in rows[0]["reason"]


@pytest.mark.parametrize("text,match", [("[grd]\n", "unknown tables 'grd' \\(did you mean 'grid'"),
                                        ("[grid]\nkk = [1]\n", "unknown grid keys"),
                                        ("[grid]\nk = 2\n", "non-empty list"),
                                        ("[settings]\nspp_ = 3\n", "unknown settings 'spp_' \\(did you mean 'spp'"),
                                        ("[grid\n", "not valid TOML: .*line 1, column")])
def test_malformed_sweeps(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(sw.SweepError, match=match):
        sw.load_sweep(p)


def test_shipped_quick_sweep_test_grid(tmp_path, capsys):
    s = sw.load_sweep(QUICK, test=True)
    assert s.settings["resolution"] == 32 and s.grid["sigma"] == [0.1, 0.3]
    assert cli.main(["sweep", str(QUICK), "-o", str(tmp_path / "q"), "--test", "-q"]) == 0
    assert "runs done" in capsys.readouterr().out


#: The grid keys each shipped method takes, as the methods' papers have them (not read from the code under test).
TAKES = {"qian": {"k", "sigma", "solver", "threshold"}, "qian-coherent": {"k", "sigma"}, "dft": {"k", "threshold"},
         "duan": {"threshold"},
         "zongker": set(), "graycode": set(), "chuang": set(), "chuang-single": set(), "peers": set(),
         "qian-diagonal": {"k", "sigma", "solver", "threshold"}, "wexler": set()}


def _expected_skip(run: dict, seen: set) -> str | None:
    """What each shipped run should come to, by the rules the sweeps were written with (not by the code under test):
    a method that ignores the only keys two runs differ in runs once; pre-compensation at gamma 1 changes nothing."""
    key = tuple(sorted((k, str(v)) for k, v in run.items()
                       if k not in ("k", "sigma", "solver", "threshold") or k in TAKES[run["method"]]))
    if key in seen:
        return "repeats an earlier run"
    seen.add(key)
    if run["precompensate"] is True and run["gamma"] == 1:
        return "gamma 1"  # nothing to pre-compensate
    return None


# every sweep the repository ships (a new one is checked without being listed)
@pytest.mark.parametrize("name", sorted(p.stem for p in QUICK.parent.glob("*.toml")))
def test_shipped_sweeps_are_valid(name):
    from math import prod

    path = QUICK.parent / f"{name}.toml"
    for test in (False, True):
        s = sw.load_sweep(path, test=test)
        settings = {k: v for k, v in s.settings.items() if k != "mode"}
        runs = sw.expand(s)
        crossed = [k for k in s.grid if k not in s.zipped]
        assert len(runs) == prod(len(s.grid[k]) for k in crossed) * (len(s.grid[s.zipped[0]]) if s.zipped else 1)
        rows, todo = sw.plan_runs(s, settings)
        assert todo, "nothing to do"
        seen = set()
        for i, run in enumerate(runs):
            want = _expected_skip(run, seen)
            if want is None:
                assert rows[i] is None, (run, rows[i])
            else:
                assert rows[i]["status"] == "skipped" and want in rows[i]["reason"], (run, rows[i])
        for _, run, scene in todo:
            # what each run will capture, from the registry: the paper's plan, or every frame for dft
            plan = sw.run_plan(run, scene)
            if run["method"] not in ("qian", "qian-coherent", "dft"):  # their own backdrops and pattern counts
                assert plan.m > 0 and len(plan.frames) > plan.m
                continue
            fams = families([dict(e, index=j) for j, e in enumerate(plan.frames)])
            full = all(f.complete for fl in fams.values() for f in fl)
            assert fams["row"][0].k == run["k"] and full == (run["method"] == "dft" or plan.M == plan.N)


def test_one_ground_truth_serves_every_k_and_sigma_here_and_on_a_local_dask_cluster(tmp_path, monkeypatch):
    from dask.distributed import LocalCluster

    import envmatte.simulate.pipeline as sp

    calls = []
    real = sp._write_truth
    monkeypatch.setattr(sp, "_write_truth", lambda *a, **k: calls.append(1) or real(*a, **k))
    s = _tiny(tmp_path, method=["qian"], k=[1, 2])
    local = sw.read_results(sw.run_sweep(s, tmp_path / "local", progress=False))
    assert [r["status"] for r in local] == ["ok"] * 4
    assert len(calls) == 1  # four acquisitions, one transport trace and one set of truth renders
    assert len({r["acquisition"] for r in local}) == 4
    # two worker processes, as on a real cluster (each process renders from one thread at a time)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = sw.read_results(sw.run_sweep(s, tmp_path / "dask", progress=False, scheduler=cluster.scheduler_address))
    assert [r["status"] for r in rows] == ["ok"] * 4
    # same grid, same order, same numbers as the local run
    assert [(r["k"], r["sigma_requested"]) for r in rows] == [(r["k"], r["sigma_requested"]) for r in local]
    assert [r["mse"] for r in rows] == pytest.approx([r["mse"] for r in local])


def test_camera_variants_share_one_ground_truth(tmp_path, monkeypatch):
    import envmatte.simulate.pipeline as sp

    calls = []
    real = sp._write_truth
    monkeypatch.setattr(sp, "_write_truth", lambda *a, **k: calls.append(1) or real(*a, **k))
    s = sw.load_sweep(QUICK.parent / "noise.toml", test=True)
    rows = sw.read_results(sw.run_sweep(s, tmp_path / "out", progress=False))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert [r["noise"] for r in rows] == [0.0, 0.02]
    assert len(calls) == 1 and rows[0]["acquisition"] != rows[1]["acquisition"]
    # the noise reaches the frames and the extraction (at this grid's 32 px and n = 32 the estimated noise stop
    # regularises, so the noisy run need not score worse: measured 0.2215 against 0.2268 noise-free)
    assert rows[1]["mse"] != rows[0]["mse"]
    from envmatte.evaluate.report import write_report

    assert "sphere-noise.png" in write_report(tmp_path / "out", rows).read_text()


def test_dispersion_sweep_shows_fig6(tmp_path):
    out = tmp_path / "d"
    assert cli.main(["sweep", str(QUICK.parent / "dispersion.toml"), "-o", str(out), "--test", "-q"]) == 0
    rows = sw.read_results(out / "results.csv")
    assert [str(r["dispersion"]) for r in rows] == ["True", "False"]
    for r in rows:
        assert {"mse_red", "mse_green", "mse_blue", "colour_mse_red", "colour_mse"} <= set(r)
        assert r["captures"] == 3 and r["images"] == 3 * r["m"]  # each primary shown in turn
    assert rows[1]["colour_mse_vs_dispersive"] > 0 and rows[0]["pair"] == rows[1]["pair"]
    html = (out / "index.html").read_text()
    assert "Dispersion (Fig. 6 style)" in html
    assert "against the dispersive truth" in html and "cache/pairs/" in html
    for src in re.findall(r'src="([^"]+(?:colour_[a-z]+|pairs/[a-z0-9]+)\.png)"', html):
        assert (out / src).is_file()


def test_diagonal_sweep_shows_the_two_region_pixel_and_ghost_maps(tmp_path):
    """sweeps/diagonal.toml's test grid (goblet-on-pan, 32 px, n = 128): the index shows the two-region panel of
    qian-coherent against qian-diagonal, whose pixel has two regions in the truth; the separable matte puts
    weight on ghosts there and the refit less; every run's page has its ghost map; and the report command
    redraws a deleted panel from the cache (a sweep written before the panel existed)."""
    import shutil

    from envmatte.evaluate.two_region import panel_key, panel_pairs

    out = tmp_path / "g"
    assert cli.main(["sweep", str(QUICK.parent / "diagonal.toml"), "-o", str(out), "--test", "-q"]) == 0
    rows = sw.read_results(out / "results.csv")
    (base, diag), = panel_pairs(rows)
    assert base["method"] == "qian-coherent" and diag["method"] == "qian-diagonal"
    info = json.loads((out / "cache" / "pairs" / f"{panel_key(base, diag)}.panel").read_text())
    assert info["ghost_base"] > 0.1 and info["ghost_diagonal"] < info["ghost_base"]
    html = (out / "index.html").read_text()
    assert "A two-region pixel" in html and f"cache/pairs/{panel_key(base, diag)}.png" in html
    assert diag["ghost_weight"] < base["ghost_weight"]
    page = (out / "scene-goblet-on-pan.html").read_text()
    for r in rows:
        assert f"cache/images/{r['matte']}/ghosts.png" in page and (out / "cache/images" / r["matte"] / "ghosts.png").is_file()
    shutil.rmtree(out / "cache" / "pairs")
    (out / "index.html").unlink()
    assert cli.main(["report", str(out)]) == 0
    assert (out / "cache" / "pairs" / f"{panel_key(base, diag)}.png").is_file()
    assert "A two-region pixel" in (out / "index.html").read_text()


def test_precompensation_without_gamma_is_skipped(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[grid]\nscene = ["sphere"]\ngamma = [1.0]\nprecompensate = [true]\n'
                 '[settings]\nresolution = 16\nbackdrop_res = 16\nspp = 2\ntruth_spp = 2\n')
    rows = sw.read_results(sw.run_sweep(sw.load_sweep(p), tmp_path / "o", progress=False))
    assert rows[0]["status"] == "skipped" and "gamma 1" in rows[0]["reason"]


def test_zipped_keys_vary_together(tmp_path):
    p = tmp_path / "z.toml"
    p.write_text('zip = ["k", "sigma"]\n[grid]\nscene = ["sphere", "goblet"]\nk = [2, 4]\nsigma = [0.2, 0.3]\n')
    runs = sw.expand(sw.load_sweep(p))
    assert [(r["scene"], r["k"], r["sigma"]) for r in runs] == [
        ("sphere", 2, 0.2), ("sphere", 4, 0.3), ("goblet", 2, 0.2), ("goblet", 4, 0.3)]
    p.write_text('zip = ["k", "sigma"]\n[grid]\nk = [2, 4]\nsigma = [0.2]\n')
    with pytest.raises(sw.SweepError, match="equal length"):
        sw.load_sweep(p)
    p.write_text('zip = ["kk"]\n[grid]\nk = [2]\n')
    with pytest.raises(sw.SweepError, match="zip must list grid keys"):
        sw.load_sweep(p)


def test_any_declared_method_parameter_is_a_grid_key(tmp_path):
    # max_lines is not one of the default grid keys, but qian and dft declare it: it may vary in a grid
    p = tmp_path / "m.toml"
    p.write_text('[grid]\nscene = ["sphere"]\nmethod = ["qian", "dft"]\nmax_lines = [8, 16]\n'
                 '[settings]\nresolution = 16\nbackdrop_res = 16\n')
    s = sw.load_sweep(p)
    runs = sw.expand(s)
    assert [(r["method"], r["max_lines"]) for r in runs] == [("qian", 8), ("qian", 16), ("dft", 8), ("dft", 16)]
    rows, todo = sw.plan_runs(s, s.settings)
    assert len(todo) == 4 and all(r is None for r in rows)
    assert sw.method_args(runs[1], sw.get_method("qian"))[1]["max_lines"] == 16
    p.write_text('[grid]\nmethod = ["dft"]\nmax_linez = [8]\n')
    with pytest.raises(sw.SweepError, match="unknown grid keys 'max_linez' \\(did you mean 'max_lines'\\?\\)"):
        sw.load_sweep(p)
