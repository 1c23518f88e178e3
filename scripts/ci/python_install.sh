#!/usr/bin/env bash
# CI: the Python package as a user gets it. Installs it (scripts/install_python.sh: pip install
# --no-build-isolation . into Debian's python3), then, from outside the checkout so the
# installed copy is the one imported, runs the example and the pytest suite against it.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$(pwd)
bash scripts/install_python.sh
PY=/usr/bin/python3
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
H="$ROOT/../shared/fixtures/homography"
cd /
unset PYTHONPATH
where=$("$PY" -c "import dedode_cpp, os; print(os.path.dirname(dedode_cpp.__file__))")
case "$where" in "$ROOT"*) echo "python_install: imported the checkout ($where), not the installed package"; exit 1;; esac
"$PY" "$ROOT/python/examples/match_two_images.py" "$H/graf1.png" "$H/graf3.png" -o "$OUT/matches.png" \
  --matcher dual-softmax -n 4000
test -s "$OUT/matches.png"
DEDODE_SOURCE_DIR="$ROOT" DEDODE_CLI="$ROOT/build/src/dedode/dedode" \
  "$PY" -m pytest -q -p no:cacheprovider -rs "$ROOT/python/tests"
echo "python_install: the installed dedode_cpp ($where) passes"
