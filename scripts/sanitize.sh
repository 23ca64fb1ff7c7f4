#!/usr/bin/env bash
# Builds the unit tests with clang's sanitizers and runs them via CTest.
#
#   scripts/sanitize.sh [asan|tsan] [ctest args...]
#
#   asan  ASan + UBSan (+ libFuzzer coverage, so the same build serves
#         scripts/fuzz.sh) in build-asan: the core, datasets and sessions
#         test executables and the fuzz targets. CI runs this one.
#   tsan  TSan in build-tsan: the sessions (store) and app (server) tests;
#         run by hand, not in CI (docs/TESTING.md).
#
#   OANBV_SANITIZE_TARGETS="a b"  build and run other test executables
#   OANBV_JOBS=N                  build parallelism (default nproc)
#   OANBV_SKIP_RUN=1              build only
#   OANBV_SANITIZE_EXCLUDE=REGEX  also skip these CTest names (CI skips the
#                                 slowest, docs/TESTING.md)
#
# Leaks and TSan reports inside system libraries (assimp, Mesa, OpenNI2) are
# suppressed by tests/fuzz/{lsan,tsan}.supp; everything in the project's own
# code is reported.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
KIND="${1:-asan}"
if [[ $# -gt 0 ]]; then shift; fi

case "$KIND" in
  asan)
    BUILD="$ROOT/build-asan"
    FLAGS=(-DOANBV_SANITIZE=address,undefined -DOANBV_FUZZ=ON)
    TARGETS="${OANBV_SANITIZE_TARGETS:-oanbv_core_tests oanbv_datasets_tests oanbv_sessions_tests oanbv_fuzzers}"
    ;;
  tsan)
    BUILD="$ROOT/build-tsan"
    FLAGS=(-DOANBV_SANITIZE=thread)
    TARGETS="${OANBV_SANITIZE_TARGETS:-oanbv_sessions_tests oanbv_app_tests}"
    ;;
  *)
    echo "usage: scripts/sanitize.sh [asan|tsan] [ctest args...]" >&2
    exit 2
    ;;
esac

export CCACHE_BASEDIR="$ROOT"
# Set before the build: CTest's test discovery runs each test executable.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$ROOT/tests/fuzz/lsan.supp:print_suppressions=0}"
export TSAN_OPTIONS="${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1:suppressions=$ROOT/tests/fuzz/tsan.supp}"
# -O1 keeps the sanitized tests fast enough; line tables give symbolized
# stack traces without the cost of full debug info. Asserts stay on.
cmake -S "$ROOT" -B "$BUILD" -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_BUILD_TYPE=Sanitize \
  -DCMAKE_C_FLAGS_SANITIZE="-O1 -gline-tables-only" \
  -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -gline-tables-only" \
  -DOANBV_BUILD_BENCHMARKS=OFF "${FLAGS[@]}" >/dev/null
JOBS="${OANBV_JOBS:-$(nproc)}"
# shellcheck disable=SC2086
cmake --build "$BUILD" -j "$JOBS" --target $TARGETS
if [[ "${OANBV_SKIP_RUN:-0}" == "1" ]]; then exit 0; fi

# Test executables that were not built register a failing *_NOT_BUILT test;
# the browser tests, format and Slurm checks are not sanitizer tests.
cd "$BUILD"
# package_deb packages the normal build's binary; the sanitizer build has none.
EXCLUDE='_NOT_BUILT$|^browser_|^clang_format$|^slurm_bench$|^package_deb$'
if [[ -n "${OANBV_SANITIZE_EXCLUDE:-}" ]]; then EXCLUDE+="|$OANBV_SANITIZE_EXCLUDE"; fi
ctest --output-on-failure -j "${OANBV_TEST_JOBS:-2}" -E "$EXCLUDE" "$@"
