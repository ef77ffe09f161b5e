#!/usr/bin/env bash
# envmatte: set up (idempotent) and run the main job or the tests.
#   ./run.sh demo   set up, simulate the default scene, write a preview
#   ./run.sh test   set up, run the test suite
#   ./run.sh setup  set up only
set -euo pipefail
cd "$(dirname "$0")"

PY=${PYTHON:-python3}
VENV=.venv

check_python() {
  if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
    echo "envmatte needs Python >= 3.11 (found: $("$PY" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2
    exit 1
  fi
}

setup_python() {
  check_python
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  # reinstall only when the project's requirements change
  stamp="$VENV/.envmatte-installed"
  if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "installing envmatte and its dependencies into $VENV (log: $VENV/pip.log) ..."
    install_packages || pip_failed
    touch "$stamp"
  fi
  # numba compiles the extraction's kernels into its cache once, here, rather than in every process of the
  # tests (or of a sweep) at once (extract/warm.py): about 45 s on 2 cores the first time, a second or two
  # once the cache is full; a failed warm-up costs only time (each kernel is then compiled where it is first
  # called), and is tried again at the next setup
  if "$VENV/bin/python" -m envmatte.extract.warm > "$VENV/warm.log" 2>&1; then tail -n 1 "$VENV/warm.log"
  else echo "(the kernels' warm-up did not finish for every method: $VENV/warm.log)" >&2; fi
}

install_packages() {
  # uv resolves the same versions as pip (compared package by package on 2026-12-22) and installs them in
  # parallel, the bytecode compiled over every core: 19 s with nothing cached, against pip's 48 s with its
  # cache full. pip if uv cannot be had, or with ENVMATTE_PIP=1 (uv reads its own settings, UV_INDEX_URL and
  # the like, not pip's: behind a mirror that only pip is told of, use pip)
  if [ -z "${ENVMATTE_PIP:-}" ] && "$VENV/bin/python" -m pip install 'uv>=0.9' > "$VENV/pip.log" 2>&1 \
     && "$VENV/bin/uv" pip install --python "$VENV/bin/python" --compile-bytecode -e '.[test]' >> "$VENV/pip.log" 2>&1; then
    return 0
  fi
  echo "(installing with pip: uv not wanted or it failed)" >> "$VENV/pip.log"
  "$VENV/bin/python" -m pip install --upgrade pip >> "$VENV/pip.log" 2>&1 \
    && "$VENV/bin/python" -m pip install -e '.[test]' >> "$VENV/pip.log" 2>&1
}

pip_failed() {
  tail -n 30 "$VENV/pip.log" >&2
  echo "installing the packages failed; the full log is $VENV/pip.log" >&2
  exit 1
}

setup_llvm() {
  # Mitsuba's LLVM variants need libLLVM >= 16: find it, or install Debian's libllvm19
  "$VENV/bin/python" -m envmatte.simulate.llvm --install >/dev/null
}

setup() { setup_python; setup_llvm; }

case "${1:-demo}" in
  setup) setup ;;
  demo)
    setup
    "$VENV/bin/envmatte" simulate sphere -o out/sphere --overwrite
    "$VENV/bin/envmatte" extract out/sphere -o out/sphere-matte.zarr --overwrite
    "$VENV/bin/envmatte" composite out/sphere-matte.zarr checker:20 -o out/sphere-composite.png
    "$VENV/bin/envmatte" sweep sweeps/quick.toml -o out/quick
    ;;
  test)
    check_python
    # the report test opens pages in headless Chromium (Debian's package), when it can be had: apt installs
    # it while the Python packages install and the kernels compile, and is done before the LLVM check, which
    # may call apt itself
    apt_job=""
    if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      mkdir -p "$VENV"
      echo "installing Debian's chromium for the report test (log: $VENV/apt.log) ..."
      { { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } > "$VENV/apt.log" 2>&1 \
        || echo "could not install chromium; the browser test will be skipped" >&2; } &
      apt_job=$!
      # (if setup stops with an error, the job still finishes first: a rerun must not find apt's lock held)
      trap 'wait "$apt_job" 2>/dev/null || true' EXIT
    fi
    setup_python
    if [ -n "$apt_job" ]; then wait "$apt_job" || true; fi
    setup_llvm
    shift || true
    # lint first: ruff's findings fail the run before any test (pyproject.toml's [tool.ruff])
    "$VENV/bin/ruff" check .
    set +e
    # over every core (pytest-xdist), a test file to a worker (its module fixtures built once), save the
    # groups a test names for itself (tests/conftest.py)
    "$VENV/bin/python" -m pytest -q -n auto --dist loadgroup "$@"
    rc=$?
    set -e
    # pytest exits 5 when it collected no tests: that is a failure of the suite, say so
    if [ "$rc" -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi
    exit "$rc"
    ;;
  *) echo "usage: ./run.sh [demo|test|setup]" >&2; exit 2 ;;
esac
