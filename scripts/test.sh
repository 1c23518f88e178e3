#!/usr/bin/env bash
# The test command: installs dependencies (Debian packages), builds, runs the CTest suite.
# Fixtures are read from ../shared (next to the checkout) or $DEDODE_SHARED_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh -DDEDODE_BUILD_PYTHON=ON
cd "${BUILD_DIR:-build}"
ctest --output-on-failure --no-tests=error -j "${CTEST_JOBS:-2}" --timeout 900
