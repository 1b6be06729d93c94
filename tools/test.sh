#!/usr/bin/env bash
# The test command (README.md, .ci/run): makes or reuses a Python virtual environment
# (target/pyenv, or $IMPS_PYENV) with the pinned clients of tools/requirements.txt
# (installed again only when that file changed), puts its bin first on PATH, exports
# IMPS_PYTHON (the interpreter tests/serve.rs runs the example controller with), then runs
# `cargo build --release -p imps-fmu` (the FMU library tests/fmu.rs packages) and
# `cargo test --release "$@"`.
# Usage: tools/test.sh [CARGO TEST ARGS...]   e.g. tools/test.sh --test serve
#        tools/test.sh --setup                only prepare the environment, print IMPS_PYTHON
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
venv=${IMPS_PYENV:-$root/target/pyenv}
requirements=$root/tools/requirements.txt
stamp=$venv/requirements.installed
if [ ! -x "$venv/bin/python" ]; then
  echo "tools/test.sh: creating the Python environment $venv" >&2
  mkdir -p "$(dirname "$venv")"
  if ! python3 -m venv "$venv"; then
    rm -rf "$venv"
    echo "tools/test.sh: 'python3 -m venv' failed; on Debian or Ubuntu install the venv module:" >&2
    echo "    apt-get install python3-venv" >&2
    exit 1
  fi
fi
if ! cmp -s "$requirements" "$stamp"; then
  echo "tools/test.sh: installing tools/requirements.txt into $venv" >&2
  rm -f "$stamp"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements"
  cp "$requirements" "$stamp"
fi
export PATH=$venv/bin:$PATH
export IMPS_PYTHON=$venv/bin/python
if [ "${1:-}" = "--setup" ]; then
  echo "$IMPS_PYTHON"
  exit 0
fi
# The FMU's shared library (tests/fmu.rs packages it): built on its own, so the library
# core goes into it without the command line's features.
cargo build --release -p imps-fmu
# The FMU library's own tests (its C functions called directly: fmu/tests/) with the full
# suite, not with a selection.
if [ $# -eq 0 ]; then
  cargo test --release -p imps-fmu
fi
exec cargo test --release "$@"
