"""The house's shape: imports run one way, one installed name, no file that holds two ideas."""

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
#: Repository folder -> installed package (pyproject's package-dir).
PACKAGES = {"envmatte": "envmatte", "acquisition": "envmatte.acquisition", "simulate": "envmatte.simulate",
            "extract": "envmatte.extract", "evaluate": "envmatte.evaluate", "scenes": "envmatte.scenes",
            "capture": "envmatte.capture"}
#: Upstream to downstream: a module may import its own layer and those before it, never one after. The
#: acquisition contract is the ground floor the three producers and consumers of acquisitions stand on.
LAYERS = [("envmatte", "envmatte.errors", "envmatte.registry", "envmatte.scenes"), ("envmatte.acquisition",),
          ("envmatte.simulate", "envmatte.capture", "envmatte.extract"), ("envmatte.evaluate",),
          ("envmatte.cli", "envmatte.__main__")]
#: Packages of one layer that know nothing of each other: the renderer, the camera loop and the extraction
#: meet only in the acquisition contract (extraction sees what a photograph gives, never the simulator).
SIBLINGS = ("envmatte.simulate", "envmatte.capture", "envmatte.extract")
MAX_LINES = 350
#: Folder names that are not importable as such (only as envmatte.NAME).
FOLDERS = ("acquisition", "simulate", "capture", "extract", "evaluate", "scenes")


def layer(module: str) -> int:
    """Index in :data:`LAYERS` of the longest prefix that names ``module`` or a package above it."""
    best, depth = None, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                best, depth = i, name.count(".")
    assert best is not None, module
    return best


def sources():
    """``(path, module name)`` of every installed source file."""
    for folder, pkg in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            yield path, ".".join([pkg, *parts])


def _statements(path: Path, module: str):
    """Each import statement of ``path`` (at the top or inside a function) as ``(base, names)``: ``(name, [])``
    for ``import name``, ``(package, [package.attr, ...])`` for ``from package import attr, ...``, relative
    ones resolved."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from ((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            yield base, [f"{base}.{alias.name}" for alias in node.names]  # 'from pkg import submodule'
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant):
            yield node.args[0].value, []


def imports(path: Path, module: str):
    """Every module ``path`` imports (at the top or inside a function), relative ones resolved: a ``from``
    statement's package and each of its names (any may be a submodule)."""
    for base, names in _statements(path, module):
        yield base
        yield from names


def _known(name: str) -> bool:
    """Whether ``name`` is one of envmatte's modules or packages (not an attribute such as a function).

    The package that maps it is the longest prefix that names it: ``envmatte.extract.pipeline`` lives in
    ``extract/``, not in ``envmatte/extract/`` (the first prefix, ``envmatte``, once hid every subpackage's
    modules from the layer checks)."""
    owners = [(folder, pkg) for folder, pkg in PACKAGES.items() if name == pkg or name.startswith(pkg + ".")]
    if not owners:
        return False
    folder, pkg = max(owners, key=lambda o: len(o[1]))
    rest = name[len(pkg):].lstrip(".").split(".") if name != pkg else []
    base = ROOT / folder / Path(*rest) if rest else ROOT / folder
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def test_no_module_imports_one_downstream_of_it():
    bad = []
    for path, module in sources():
        for name in imports(path, module):
            if name.split(".")[0] in FOLDERS:
                bad.append(f"{module} imports {name} by its folder's name (use envmatte.{name})")
            elif name.startswith("envmatte") and _known(name) and layer(name) > layer(module):
                bad.append(f"{module} (layer {layer(module)}) imports {name} (layer {layer(name)})")
    assert not bad, "\n".join(bad)


def _package(module: str) -> str | None:
    return next((p for p in SIBLINGS if module == p or module.startswith(p + ".")), None)


def test_simulate_capture_and_extract_meet_only_in_the_contract():
    """``simulate``, ``capture`` and ``extract`` import only the contract and the floor below them: no
    module of extract reaches the renderer, none of capture the simulator (issue 29)."""
    bad = []
    for path, module in sources():
        own = _package(module)
        if own is None:
            continue
        for name in imports(path, module):
            other = _package(name)
            if other is not None and other != own and _known(name):
                bad.append(f"{module} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_walk_sees_a_violation(tmp_path):
    # the check itself: a module of simulate that imports extract (even lazily, or relatively) is caught
    f = tmp_path / "bad.py"
    f.write_text("def f():\n    from ..extract import pipeline\n    import envmatte.evaluate.sweep\n")
    names = set(imports(f, "envmatte.simulate.bad"))
    assert _known("envmatte.extract.pipeline") and _known("envmatte.acquisition.store")  # subpackages' modules
    assert {"envmatte.extract.pipeline", "envmatte.evaluate.sweep"} <= names
    assert layer("envmatte.evaluate.sweep") > layer("envmatte.simulate.bad")
    # a sibling on its own layer is caught by the siblings' rule
    assert _package("envmatte.extract.pipeline") not in (None, _package("envmatte.simulate.bad"))


def test_scripts_and_tests_import_by_the_installed_name():
    bad = []
    for folder in ("tests", "benchmarks", "experiments"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for name in imports(path, f"{folder}.{path.stem}"):
                if name.split(".")[0] in FOLDERS:
                    bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


def test_no_source_file_holds_two_ideas():
    files = [p for folder in (*PACKAGES, "tests", "benchmarks", "experiments") for p in (ROOT / folder).rglob("*.py")]
    long = {str(p.relative_to(ROOT)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines: {long}"


@pytest.mark.slow
def test_the_wheel_installs_one_top_level_package(tmp_path):
    pytest.importorskip("setuptools")
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns(".venv", ".git", "out", "build", "*.egg-info", "__pycache__", "tests")
    shutil.copytree(ROOT, src, ignore=ignore)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w",
                          str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    wheel = next((tmp_path / "dist").glob("envmatte-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"envmatte"}, top
    for want in ("envmatte/simulate/pipeline.py", "envmatte/extract/methods.py", "envmatte/evaluate/sweep.py",
                 "envmatte/scenes/sphere.toml", "envmatte/evaluate/templates/index.html", "envmatte/cli/__init__.py"):
        assert want in names, want
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "envmatte = envmatte.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def _method_names() -> set:
    from envmatte.extract.methods import METHODS

    return set(METHODS)


def test_only_the_registry_knows_the_methods_names():
    """No source file outside the method registry (``extract/methods.py``) compares with, defaults to or
    lists a built-in method's name as a string of its own: everything else asks the registry (what a
    method captures, takes, needs, gives as a base, feeds in the report). Names inside longer strings
    (messages, docstrings) are words, not branches."""
    names = _method_names()
    found = []
    for path, module in sources():
        if module == "envmatte.extract.methods":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and node.value in names:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert not found, "method names written outside the registry:\n" + "\n".join(found)


def _edges(path: Path, module: str):
    """The modules ``path`` imports: ``from pkg import sub`` is an edge to ``pkg.sub`` alone when ``sub`` is a
    module (the package's ``__init__`` has already run by then), to ``pkg`` otherwise."""
    for base, names in _statements(path, module):
        known = [n for n in names if _known(n)]
        yield from known if names and len(known) == len(names) else [base, *known]


def test_no_import_cycles():
    """No module reaches itself through the project's imports, lazy ones included: a cycle hidden by a
    function-level import is still a cycle (issue 29 found three)."""
    modules = {m for _, m in sources()}
    graph = {}
    for path, module in sources():
        graph[module] = {n for n in _edges(path, module) if n != module and n in modules}
    # a cycle is a strongly connected part of more than one module: Tarjan's, iteratively
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        work = [(v, iter(sorted(graph[v])))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        while work:
            u, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[u] = min(low[u], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[u])
                if low[u] == index[u]:
                    part = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        part.append(w)
                        if w == u:
                            break
                    if len(part) > 1:
                        cycles.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"
