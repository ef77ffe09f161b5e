"""Finding a libLLVM that drjit accepts (>= 16)."""

import pytest

from envmatte.simulate import llvm


@pytest.mark.parametrize("name,major", [("libLLVM-19.so", 19), ("libLLVM.so.19.1", 19), ("libLLVM-15.so.1", 15),
                                        ("libLLVM-14.0.6.so.1", 14), ("libLLVM.19.dylib", 19), ("libLLVM.so", None)])
def test_version_from_file_name(name, major):
    assert llvm.llvm_major(name) == major


def test_old_llvm_is_skipped(tmp_path, monkeypatch):
    for n in ("libLLVM-14.so", "libLLVM-15.so.1", "libLLVM-17.so"):
        (tmp_path / n).write_bytes(b"")
    monkeypatch.setattr(llvm, "_SEARCH_DIRS", (str(tmp_path),))
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    assert llvm.find_libllvm().name == "libLLVM-17.so"
    (tmp_path / "libLLVM-17.so").unlink()
    assert llvm.find_libllvm() is None


def test_env_var_wins_unless_too_old(tmp_path, monkeypatch):
    mine = tmp_path / "libLLVM-18.so"
    old = tmp_path / "libLLVM-15.so"
    mine.write_bytes(b"")
    old.write_bytes(b"")
    monkeypatch.setattr(llvm, "_SEARCH_DIRS", ())
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(mine))
    assert llvm.find_libllvm() == mine
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(old))
    assert llvm.find_libllvm() is None


def test_instructions_name_the_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(llvm, "_SEARCH_DIRS", ())
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(llvm.shutil, "which", lambda name: None)  # no apt-get, no GPU
    assert llvm.main(["--install"]) == 1
    err = capsys.readouterr().err
    assert "apt-get install libllvm19" in err and "DRJIT_LIBLLVM_PATH" in err
