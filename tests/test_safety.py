"""Safety: no code-executing loader on any file a user may receive, escaped report pages, outputs inside OUT."""

import re
from pathlib import Path

import pytest

from envmatte.errors import EnvmatteError
from envmatte.evaluate.report import render_index, render_scene, write_report
from tests.test_report import _rows

ROOT = Path(__file__).parents[1]
FOLDERS = ("envmatte", "simulate", "extract", "evaluate", "capture", "scenes")
#: Loaders that run code from the file they read (pickle and its kin, YAML's full loader, eval/exec).
UNSAFE = re.compile(r"\bimport (c?pickle|marshal|shelve|dill|joblib)\b|\bfrom (c?pickle|marshal|shelve|dill|joblib) import"
                    r"|\bpickle\.loads?\(|allow_pickle\s*=\s*True|yaml\.(unsafe_)?load\(|\btorch\.load\("
                    r"|(?<![\w.])eval\(|(?<![\w.])exec\(")


def test_no_code_executing_loaders():
    hits = []
    for folder in FOLDERS:
        for path in (ROOT / folder).rglob("*.py"):
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if UNSAFE.search(line.split("#")[0]):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert hits == []


def test_the_check_finds_them():
    for bad in ("import pickle", "x = pickle.load(f)", "np.load(p, allow_pickle=True)", "yaml.load(s)", "eval(s)"):
        assert UNSAFE.search(bad), bad
    for fine in ("np.load(p)", "spec.loader.exec_module(m)", "self.evaluate(x)", "literal_eval"):
        assert not UNSAFE.search(fine), fine


EVIL = '<img src=x onerror="alert(1)">'


def test_report_pages_escape_user_strings():
    rows = [dict(r, scene=EVIL, reason=EVIL if r.get("reason") else "") for r in _rows()]
    html, _ = render_index(rows, {"git_commit": EVIL}, title=EVIL)
    assert EVIL not in html and "&lt;img src=x onerror=" in html
    page = render_scene(rows, EVIL)
    assert EVIL not in page


@pytest.mark.parametrize("name", ["../outside", "a/b", ".hidden"])
def test_report_writes_nothing_outside_its_folder(tmp_path, name):
    out = tmp_path / "out"
    out.mkdir()
    rows = [dict(r, scene=name) for r in _rows()]
    with pytest.raises(EnvmatteError, match="would not be a file inside"):
        write_report(out, rows, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and not list(out.iterdir())
