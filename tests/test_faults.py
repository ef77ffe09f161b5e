"""A full disk (an injected ENOSPC) never leaves a half-written result that looks finished, and never loses
the finished one it was replacing: mattes, acquisitions, composites, sweep stages (issue 13)."""

import errno
import re

import numpy as np
import pytest
import zarr

from envmatte.acquisition import store as acq
from envmatte.acquisition.plan import make_plan
from envmatte.cli import main
from envmatte.evaluate.cache import stage
from envmatte.extract.matte import load_matte


@pytest.fixture(scope="module")
def planted_matte(tmp_path_factory):
    from envmatte.extract.pipeline import extract
    from tests.test_extract import planted_acquisition

    path, _ = planted_acquisition(tmp_path_factory.mktemp("p") / "a", n=32, k=2, sigma=0.5, h=3, w=3)
    return extract(path, mask="all", progress=False)


def _enospc(*a, **k):
    raise OSError(errno.ENOSPC, "No space left on device")


def full_disk_after(monkeypatch, target, name: str, calls: int):
    """Make ``target.name`` fail with ENOSPC from its ``calls``-th call on."""
    real = getattr(target, name)
    count = {"n": 0}

    def wrapped(*a, **k):
        count["n"] += 1
        if count["n"] >= calls:
            _enospc()
        return real(*a, **k)

    monkeypatch.setattr(target, name, wrapped)


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if "partial" in p.name or ".old" in p.name or ".tmp" in p.name)


def test_matte_save_on_a_full_disk(tmp_path, monkeypatch, planted_matte):
    path = tmp_path / "m.zarr"
    planted_matte.save(path)
    before = load_matte(path)
    full_disk_after(monkeypatch, zarr.Group, "create_array", 3)
    with pytest.raises(OSError, match="No space"):
        planted_matte.save(path, overwrite=True)
    with pytest.raises(OSError, match="No space"):
        planted_matte.save(tmp_path / "new.zarr")
    assert not (tmp_path / "new.zarr").exists() and leftovers(tmp_path) == []
    after = load_matte(path)  # the finished matte is still there, whole
    np.testing.assert_array_equal(after.F, before.F)


def test_acquisition_write_on_a_full_disk(tmp_path, monkeypatch):
    p = make_plan(16, 2, 0.5)
    frames = np.random.default_rng(0).random((4, 5, len(p.frames)))
    acq.write_acquisition(tmp_path / "a", frames, p.frames, n=16)
    full_disk_after(monkeypatch, acq, "write_manifest", 1)
    with pytest.raises(OSError, match="No space"):
        acq.write_acquisition(tmp_path / "a", frames * 0.5, p.frames, n=16, overwrite=True)
    with pytest.raises(OSError, match="No space"):
        acq.write_acquisition(tmp_path / "b", frames, p.frames, n=16)
    assert not (tmp_path / "b").exists() and leftovers(tmp_path) == []
    np.testing.assert_allclose(np.asarray(acq.open_acquisition(tmp_path / "a").frames)[:, :, 0], frames, rtol=1e-6)


def test_composite_on_a_full_disk(tmp_path, monkeypatch, planted_matte):
    planted_matte.save(tmp_path / "m.zarr")
    out = tmp_path / "c.png"
    assert main(["composite", str(tmp_path / "m.zarr"), "checker:4", "-o", str(out)]) == 0
    good = out.read_bytes()
    from PIL import Image
    full_disk_after(monkeypatch, Image.Image, "save", 1)
    with pytest.raises(OSError, match="No space"):
        main(["composite", str(tmp_path / "m.zarr"), "checker:8", "-o", str(out)])
    assert out.read_bytes() == good and leftovers(tmp_path) == []


def test_a_failed_stage_is_not_recorded_as_done(tmp_path):
    entry = tmp_path / "entry"

    def half_then_full(p):
        p.mkdir()
        (p / "part").write_text("half")
        _enospc()

    with pytest.raises(OSError):
        stage(entry, half_then_full, lambda p: (p / "whole").read_text())
    assert not entry.with_name("entry.json").exists()  # no timing record: not done
    seconds, computed = stage(entry, lambda p: (p.mkdir(), (p / "whole").write_text("ok")),
                              lambda p: (p / "whole").read_text())
    assert computed and (entry / "whole").read_text() == "ok" and not (entry / "part").exists()


@pytest.mark.parametrize("text,mesh,match", [
    ('[[objects]]\nmesh = { file = "nope.ply" }\nmaterial = { type = "dielectric", ior = 1.5 }\n', None,
     "mesh file not found: .*nope.ply"),
    ('[[objects]]\nmesh = { file = "bad.ply" }\nmaterial = { type = "dielectric", ior = 1.5 }\n', b"garbage",
     "cannot read mesh file .*bad.ply"),
    ("[camera]\nfov = 30\n[camera\n", None, r"bad.toml\) is not valid TOML: .*\(at line 3, column 8\)"),
    ('[render]\nsppp = 3\n', None, "unknown keys 'sppp' \\(did you mean 'spp'\\?\\) in \\[render\\]"),
])
def test_bad_scene_files_name_file_line_and_key(tmp_path, capsys, text, mesh, match):
    if mesh is not None:
        (tmp_path / "bad.ply").write_bytes(mesh)
    (tmp_path / "bad.toml").write_text(text)
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "bad.toml"), "-o", str(out), "-q", "--resolution", "8",
                 "--backdrop-res", "16", "--spp", "1", "--truth-spp", "2", "--sigma", "0.5"]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert "Traceback" not in err and not out.exists()
