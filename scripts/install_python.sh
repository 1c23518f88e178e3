#!/usr/bin/env bash
# Installs the Python package dedode_cpp for Debian's python3 (docs/PYTHON.md): the Debian
# packages it needs, then `pip install --no-build-isolation .` (builds with CMake in ./build,
# fetches nothing). Debian marks its Python "externally managed", hence
# --break-system-packages: the package goes to /usr/local (root) or ~/.local (a user).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
USER_FLAG=()
if [ "$(id -u)" -ne 0 ]; then USER_FLAG=(--user); fi
"$PY" -m pip install --no-build-isolation --no-deps --break-system-packages "${USER_FLAG[@]}" .
(cd / && "$PY" -c "import dedode_cpp; print('dedode_cpp', dedode_cpp.__version__, 'from', dedode_cpp.__file__)")
