"""End to end: scene -> acquisition directory, the format, its errors, and the CLI."""

import json
import shutil

import numpy as np
import pytest

from envmatte import cli
from envmatte.acquisition import plan
from envmatte.acquisition import store as acq
from envmatte.simulate.pipeline import simulate
from envmatte.simulate.stats import mean_test
from tests.conftest import plan_of, save_failure, tiny

#: The module acquisition's capture: qian's plan at k = 2, sigma = 0.5.
PLAN = {"k": 2, "sigma": 0.5}


@pytest.fixture(scope="module")
def acquired(tmp_path_factory):
    out = tmp_path_factory.mktemp("acq") / "sphere"
    scene = tiny("sphere", res=24, n=32, spp=8, truth_spp=16)
    simulate(scene, out, plan=plan_of(scene, **PLAN), progress=False)
    return out, scene


def test_acquisition_layout_and_manifest(acquired):
    out, scene = acquired
    a = acq.open_acquisition(out)
    m = a.manifest
    assert m["format"] == acq.FORMAT and m["version"] == acq.VERSION
    assert a.shape == (24, 24, 1)
    assert a.frames.chunks[3] == len(a.entries)  # all frames of a pixel in one chunk
    p = m["plan"]
    assert p["k"] == 2 and p["m"] == len(a.select(family="frequency")) == 2 * p["M"]
    assert p["sigma"] == pytest.approx(p["m"] / (2 * 32))
    assert len(a.select(family="stripes")) == 10
    assert (out / "preview.png").stat().st_size > 1000
    prov = m["provenance"]
    assert prov["scene"] == "sphere" and "mitsuba" in prov["versions"] and prov["scene_file"]
    assert list(prov["seconds"]) == ["trace", "frames", "reference", "truth"]
    assert all(v >= 0 for v in prov["seconds"].values())
    frames = a.frames[:]
    assert np.all(np.isfinite(frames)) and frames.min() >= 0


def test_frames_follow_eq1_from_the_true_transport(acquired):
    out, _ = acquired
    a = acq.open_acquisition(out)
    T = a.transport(0)
    F = a.truth["F"][:][..., 0].ravel()
    frames = a.frames[:].reshape(24 * 24, -1)
    for i in [0, 1, 5, len(a.entries) - 1]:
        B = plan.image(a.entries[i], 32).ravel()
        np.testing.assert_allclose(frames[:, i], F + T @ B, atol=1e-5)
    # black frame = F, solid frame = F + rho
    rho = a.truth["rho"][:][..., 0].ravel()
    np.testing.assert_allclose(frames[:, a.select(family="black")[0]], F, atol=1e-6)
    np.testing.assert_allclose(frames[:, a.select(family="solid")[0]], F + rho, atol=1e-5)


def test_reference_frames_show_the_backdrop_alone(acquired):
    out, _ = acquired
    a = acq.open_acquisition(out)
    ref = a.reference[:]
    assert ref.shape[3] == len(a.manifest["reference"]) == 2 + 10
    # without the object every pixel sees the monitor directly: a solid frame gives exactly 1
    solid = [i for i, e in enumerate(a.manifest["reference"]) if e["family"] == "solid"][0]
    np.testing.assert_allclose(ref[..., solid], 1.0, atol=1e-6)


def test_ground_truth(acquired):
    out, scene = acquired
    a = acq.open_acquisition(out)
    t = a.truth
    mask = t["mask"][:]
    rho = t["rho"][:][..., 0]
    assert 0 < mask.sum() < mask.size
    assert rho.max() <= 1 + 1e-5
    np.testing.assert_allclose(rho[~mask & (t["coverage"][:] == 0)], 1.0, atol=1e-5)
    info = a.manifest["truth"]
    c, (a, b) = t["checker"][:], t["checker_halves"][:]
    assert c.shape == a.shape == (24, 24, 1, len(info["checkerboards"]))
    assert not np.array_equal(a, b)  # independent halves
    np.testing.assert_allclose(c, (a + b) / 2, atol=1e-6)  # truth_spp even: equal halves
    # two full renders differ by 2 v / S in mean square, the halves by 4 v / S: half their MSE
    floor = ((a - b) ** 2)[mask].mean(axis=(0, 1)) / 2
    np.testing.assert_allclose(info["noise_floor_mse"], floor, rtol=1e-5)
    # Popoviciu: a box-filtered pixel averaging S samples in [0, 1] has variance at most 1 / (4 S), so two
    # independent renders differ by at most 1 / (2 S) in mean square (measured: 0.007-0.014 at S = 16,
    # seeds 0-2, every checkerboard)
    assert all(0 < f < 1 / (2 * scene.render["truth_spp"]) for f in info["noise_floor_mse"])


def test_ground_truth_halves_are_one_render_and_its_floor():
    # per-sample values of known variance v: the samples-weighted mean of two independent halves of S1 = 3 and
    # S2 = 2 samples is the mean of all S = 5, and the floor is unbiased for 2 v / S, the mean square between two
    # independent S-sample means (pipeline._combine's docstring)
    from envmatte.simulate.pipeline import _combine, _halves

    assert _halves(5) == (3, 2) and _halves(64) == (32, 32)
    rng = np.random.default_rng(0)
    v, S1, S2 = 0.04, 3, 2
    x = rng.normal(0.5, np.sqrt(v), (400, 500, 1, 1, S1 + S2))
    a, b = x[..., :S1].mean(-1), x[..., S1:].mean(-1)
    total, floor = _combine([a, b], (S1, S2), np.ones((400, 500), bool))
    np.testing.assert_allclose(total, x.mean(-1), atol=1e-6)
    # 200 000 pixels: the estimate's relative standard error is sqrt(2 / 200 000) = 0.3%; 2% is ~6 of them
    assert floor[0] == pytest.approx(2 * v / (S1 + S2), rel=0.02)


def test_simulation_is_deterministic(acquired, tmp_path):
    out, scene = acquired
    again = simulate(scene, tmp_path / "again", plan=plan_of(scene, **PLAN), progress=False)
    a, b = acq.open_acquisition(out), acq.open_acquisition(again)
    np.testing.assert_array_equal(a.frames[:], b.frames[:])
    np.testing.assert_array_equal(a.truth["checker"][:], b.truth["checker"][:])


def test_existing_output_is_never_clobbered(acquired, tmp_path):
    out, scene = acquired
    before = (out / "manifest.json").read_text()
    with pytest.raises(FileExistsError, match="--overwrite"):
        simulate(scene, out, plan=plan_of(scene, **PLAN), progress=False)
    assert (out / "manifest.json").read_text() == before


def test_failed_simulation_leaves_nothing_behind(tmp_path, monkeypatch):
    from envmatte.simulate import pipeline

    def boom(*a, **k):
        raise RuntimeError("renderer died")

    monkeypatch.setattr(pipeline, "_write_truth", boom)
    with pytest.raises(RuntimeError, match="renderer died"):
        scene = tiny("sphere", res=8, n=16, spp=1, truth_spp=2)
        simulate(scene, tmp_path / "x", plan=plan_of(scene), progress=False)
    assert list(tmp_path.iterdir()) == []


def test_corrupt_or_mismatched_acquisitions_are_named(acquired, tmp_path):
    out, _ = acquired
    with pytest.raises(acq.AcquisitionError, match="no manifest"):
        acq.open_acquisition(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "manifest.json").write_text("{ not json")
    with pytest.raises(acq.AcquisitionError, match="corrupt"):
        acq.open_acquisition(bad)
    m = json.loads((out / "manifest.json").read_text())
    for change, match in [({"version": 99}, "version 99"), ({"format": "x"}, "not an envmatte"),
                          ({"frames": m["frames"][:-1]}, "manifest describes"),
                          ({"frames": m["frames"][:-1] + [{"family": "plaid"}]}, "unknown family"),
                          ({"frames": m["frames"][:-1] + [{"family": "frequency", "axis": "row"}]}, "lacks")]:
        (bad / "manifest.json").write_text(json.dumps({**m, **change}))
        with pytest.raises(acq.AcquisitionError, match=match):
            acq.open_acquisition(bad)
    (bad / "manifest.json").write_text(json.dumps(m))
    shutil.rmtree(bad / "frames.zarr")
    with pytest.raises(acq.AcquisitionError, match="frames.zarr"):
        acq.open_acquisition(bad)


def test_direct_mode_acquisition_matches_transport_mode(tmp_path):
    # K acquisitions per mode with different render seeds and one plan: every pixel of every frame must
    # agree in expectation (Welch's t per pixel and frame, Sidak-corrected: simulate/stats.py)
    K = 6
    scene = tiny("sphere", res=12, n=16, spp=16, truth_spp=2)
    p = plan.make_plan(16, 2, 0.5, seed=0)
    runs = {mode: [acq.open_acquisition(simulate(scene.override(seed=s), tmp_path / f"{mode}{s}", mode=mode,
                                                 progress=False, plan=p)) for s in range(K)]
            for mode in ("direct", "transport")}
    d, t = runs["direct"][0], runs["transport"][0]
    assert d.entries == t.entries and d.manifest["provenance"]["mode"] == "direct"
    fd = np.stack([a.frames[:] for a in runs["direct"]])
    ft = np.stack([a.frames[:] for a in runs["transport"]])
    assert fd.shape == ft.shape == (K, 12, 12, 1, len(p.frames))
    ok, pval, thr = mean_test(fd, ft, alpha=0.01)
    if not ok:
        j = int(np.unravel_index(np.argmin(pval), pval.shape)[-1])
        path = save_failure("acquisition-direct-vs-transport", fd.mean(0)[..., 0, j], ft.mean(0)[..., 0, j])
        pytest.fail(f"frame {j} differs between the modes (p = {pval.min():.2g} < {thr:.2g}); see {path}")


def test_cli_lists_scenes(capsys):
    assert cli.main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name in ("sphere", "goblet", "knot", "pie-pan", "goblet-on-pan", "trophy"):
        assert name in out


def test_cli_simulate_and_errors(tmp_path, capsys):
    out = tmp_path / "a"
    args = ["simulate", "sphere", "-o", str(out), "--resolution", "12", "--backdrop-res", "16",
            "--spp", "2", "--truth-spp", "2", "--k", "2", "--sigma", "0.5", "-q"]
    assert cli.main(args) == 0
    assert "wrote" in capsys.readouterr().out
    assert cli.main(args) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert cli.main([*args, "--overwrite", "--k", "3"]) == 2
    assert "1 or even" in capsys.readouterr().err
    assert cli.main(["simulate", "teapot", "-o", str(tmp_path / "b")]) == 2
    assert "built-in scenes" in capsys.readouterr().err
    assert acq.open_acquisition(out).manifest["plan"]["k"] == 2  # the failed runs left it intact


def test_write_acquisition_from_photographs(tmp_path, rng):
    p = plan.make_plan(32, 2, 0.5, seed=0)
    photos = rng.random((6, 5, len(p.frames))).astype(np.float32)
    ref_entries = [e for e in p.frames if e["family"] != "frequency"]
    ref = rng.random((6, 5, len(ref_entries)))
    out = acq.write_acquisition(tmp_path / "real", photos, p.frames, n=32, reference=ref,
                                reference_entries=ref_entries, provenance={"source": "photographs"})
    a = acq.open_acquisition(out)
    assert a.shape == (6, 5, 1) and a.truth is None
    np.testing.assert_array_equal(a.frames[:][:, :, 0], photos)
    np.testing.assert_allclose(a.reference[:][:, :, 0], ref, rtol=1e-6)
    with pytest.raises(acq.AcquisitionError, match="no ground truth"):
        a.transport()


@pytest.mark.parametrize("change,match", [
    ("nan", "NaN or Inf values \\(first at pixel \\(1, 2\\)"),
    ("count", "entries describe"),
    ("shape", "must have shape"),
])
def test_write_acquisition_rejects_bad_frames(tmp_path, change, match):
    p = plan.make_plan(16, 1, 0.5)
    frames = np.zeros((4, 4, len(p.frames)))
    entries = p.frames
    if change == "nan":
        frames[1, 2, 3] = np.nan
    elif change == "count":
        entries = entries[:-1]
    else:
        frames = frames[0]
    with pytest.raises(acq.AcquisitionError, match=match):
        acq.write_acquisition(tmp_path / "x", frames, entries, n=16)
    assert not (tmp_path / "x").exists()


def test_scene_with_a_broken_mesh_fails_clearly(tmp_path, capsys):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2)
    m.update_faces(np.arange(len(m.faces)) > 0)  # a one-triangle hole: repairable
    m.export(tmp_path / "holey.ply")
    m.update_faces(np.arange(len(m.faces)) > 6)  # a ragged hole trimesh cannot fill
    m.export(tmp_path / "torn.ply")
    scene = tmp_path / "holey.toml"
    scene.write_text('[[objects]]\nmesh = { file = "holey.ply" }\nmaterial = { type = "dielectric", ior = 1.5 }\n')
    assert cli.main(["simulate", str(scene), "-o", str(tmp_path / "out"), "-q", "--resolution", "8"]) == 2
    err = capsys.readouterr().err
    assert "holes" in err and "repair = true" in err
    assert not (tmp_path / "out").exists()
    scene.write_text('[[objects]]\nmesh = { file = "holey.ply", repair = true }\n'
                     'material = { type = "dielectric", ior = 1.5 }\n')
    args = ["simulate", str(scene), "-o", str(tmp_path / "out"), "-q", "--resolution", "8",
            "--backdrop-res", "16", "--spp", "1", "--truth-spp", "2", "--sigma", "0.5"]
    assert cli.main(args) == 0
    assert (tmp_path / "out" / "manifest.json").is_file()  # the repaired mesh renders
    scene.write_text(scene.read_text().replace("holey", "torn"))
    assert cli.main([*args[:3], str(tmp_path / "torn-out"), *args[4:]]) == 2
    assert "repair (filled holes) left holes" in capsys.readouterr().err
    assert not (tmp_path / "torn-out").exists()  # nothing half-written


def test_reusing_the_truth_gives_the_same_acquisition(acquired, tmp_path):
    # the transport, reference frames and ground truth do not depend on the plan (here k and sigma)
    out, scene = acquired
    other = plan_of(scene, k=4, sigma=0.8)
    fresh = acq.open_acquisition(simulate(scene, tmp_path / "fresh", plan=other, progress=False))
    reused = acq.open_acquisition(simulate(scene, tmp_path / "reused", plan=other, progress=False, reuse=out))
    np.testing.assert_allclose(reused.frames[:], fresh.frames[:], atol=1e-6)
    np.testing.assert_array_equal(reused.truth["checker"][:], fresh.truth["checker"][:])
    assert reused.entries == fresh.entries
    with pytest.raises(ValueError, match="differs in"):
        simulate(scene.override(spp=3), tmp_path / "bad", plan=other, progress=False, reuse=out)


def _frequency_change(m, i, **change):
    frames = [dict(e) for e in m["frames"]]
    frames[i].update(change)
    return {**m, "frames": frames}


def test_frequency_frames_are_checked_on_open(acquired, tmp_path):
    """Each rule of Eq. (5) and of a family's phases, named with the frame (issue 13)."""
    out, _ = acquired
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    m = json.loads((out / "manifest.json").read_text())
    idx = [i for i, e in enumerate(m["frames"]) if e["family"] == "frequency"]
    i, j = idx[0], idx[3]
    e = m["frames"][i]
    top = e["f_offset"] + m["n"] // e["k"]  # n = 32, k = 2: 26
    for change, match in [
        (_frequency_change(m, j, k=3), f"frame {j} \\(frequency\\): k must be 1 or even"),
        (_frequency_change(m, j, k=64), f"frame {j} \\(frequency\\): k=64 must divide"),
        (_frequency_change(m, j, N=2 * top), f"frame {j} \\(frequency\\): period N={2 * top} aliases"),
        (_frequency_change(m, j, t=e["N"]), f"frame {j} \\(frequency\\): frame id t={e['N']} outside the period"),
        (_frequency_change(m, j, phases_deg=[0.0]), f"frame {j} \\(frequency\\): 1 phases for k=2"),
        # a family's phases from its first frame only would silently use 0/90 for a frame that showed 0/45
        (_frequency_change(m, j, phases_deg=[0.0, 45.0]),
         f"frame {j} \\(row family, phase setting 0\\) has phases_deg=\\[0.0, 45.0\\] but the family's first frame {i}"),
    ]:
        (bad / "manifest.json").write_text(json.dumps(change))
        with pytest.raises(acq.AcquisitionError, match=match):
            acq.open_acquisition(bad)


def test_truncated_chunks_are_named_not_raw_codec_errors(acquired, tmp_path):
    out, _ = acquired
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    chunk = sorted(p for p in (bad / "frames.zarr").rglob("*") if p.is_file() and p.name != "zarr.json")[0]
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    a = acq.open_acquisition(bad)  # opening reads no chunk
    with pytest.raises(acq.AcquisitionError, match=r"frames\.zarr: cannot read .*truncated or corrupt"):
        np.asarray(a.frames)
    from envmatte.extract.pipeline import extract
    with pytest.raises(acq.AcquisitionError, match=r"frames\.zarr: cannot read"):
        extract(a, progress=False)

