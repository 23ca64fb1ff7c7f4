#!/usr/bin/env bash
# The README's test command: set up a fresh machine (packages, build), then
# run the whole test suite (unit, golden-image, CLI and browser tests) via
# CTest; then the ASan+UBSan subset and a short run of every fuzz target
# (docs/TESTING.md says what runs and what it costs).
#
#   OANBV_SKIP_SANITIZE=1   skip the sanitizer and fuzz steps
#   OANBV_FUZZ_SECONDS=N    seconds per fuzz target (default 10; 7 targets)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
cd "$ROOT/build"
ctest --output-on-failure -j "${OANBV_TEST_JOBS:-2}" "$@"

if [[ "${OANBV_SKIP_SANITIZE:-0}" != "1" ]]; then
  # The body-model and simulator tests take 25-150 s each under ASan (the
  # body template is rebuilt in every test process); CI skips them.
  OANBV_SANITIZE_EXCLUDE="${OANBV_SANITIZE_EXCLUDE-^(SimCapture|SimEstimator|InitialViewRule|BodyPresets|BodyTemplate|BodyKeypoints|BodyModel)\.}" \
    "$ROOT/scripts/sanitize.sh" asan
  OANBV_FUZZ_REBUILD=0 "$ROOT/scripts/fuzz.sh" all "${OANBV_FUZZ_SECONDS:-10}"
fi
