#!/usr/bin/env bash
# The README's test command: set up a fresh machine (packages, build), then
# run the whole test suite (unit, golden-image, CLI and browser tests) via CTest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
cd "$ROOT/build"
ctest --output-on-failure -j "${OANBV_TEST_JOBS:-2}" "$@"
