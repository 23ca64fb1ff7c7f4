#!/usr/bin/env bash
# Runs one libFuzzer target of the readers for a while, from its seed corpus.
#
#   scripts/fuzz.sh TARGET SECONDS [libFuzzer args...]
#   scripts/fuzz.sh all SECONDS      # every target, SECONDS each
#   scripts/fuzz.sh list             # the target names
#
# TARGET is one of: capture cloud npz mesh plan_json operator_json. The
# fuzzers live in the ASan+UBSan build (build-asan, made by
# scripts/sanitize.sh; this script builds what is missing). The corpus
# starts from seeds generated from the test fixtures (build-asan/fuzz/seeds)
# and grows in build-asan/fuzz/corpus/TARGET; crashes are written to
# build-asan/fuzz/crashes/TARGET and make the script fail.
#
# -rss_limit_mb=2048 and -malloc_limit_mb=1024: an input whose size claim
# makes a reader allocate a gigabyte is a finding, not a slow run.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${OANBV_FUZZ_BUILD:-$ROOT/build-asan}"
TARGETS=(capture cloud npz mesh plan_json operator_json bag)

if [[ "${1:-}" == "list" ]]; then
  printf '%s\n' "${TARGETS[@]}"
  exit 0
fi
if [[ $# -lt 2 ]]; then
  echo "usage: scripts/fuzz.sh TARGET|all SECONDS [libFuzzer args...]  (targets: ${TARGETS[*]})" >&2
  exit 2
fi
TARGET=$1
SECONDS_EACH=$2
shift 2

if [[ ! -x "$BUILD/bin/oanbv_fuzz_seeds" ]] || [[ "${OANBV_FUZZ_REBUILD:-1}" == "1" ]]; then
  OANBV_SKIP_RUN=1 OANBV_SANITIZE_TARGETS=oanbv_fuzzers "$ROOT/scripts/sanitize.sh" asan
fi

SEEDS="$BUILD/fuzz/seeds"
if [[ ! -d "$SEEDS" ]] || [[ "$BUILD/bin/oanbv_fuzz_seeds" -nt "$SEEDS" ]]; then
  rm -rf "$SEEDS"
  ASAN_OPTIONS=detect_leaks=0 "$BUILD/bin/oanbv_fuzz_seeds" "$SEEDS" >/dev/null
fi

export ASAN_OPTIONS="${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$ROOT/tests/fuzz/lsan.supp:print_suppressions=0}"

run_one() {
  local t=$1
  shift
  local corpus="$BUILD/fuzz/corpus/$t" crashes="$BUILD/fuzz/crashes/$t"
  # The fixture's elevation.json seed is 70 KB; other inputs stay small.
  local max_len=65536
  if [[ "$t" == "capture" || "$t" == "bag" ]]; then max_len=131072; fi
  mkdir -p "$corpus" "$crashes"
  echo "fuzz: $t for ${SECONDS_EACH}s"
  local rc=0
  (cd "$crashes" && "$BUILD/bin/oanbv_fuzz_$t" -max_total_time="$SECONDS_EACH" \
    -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -max_len="$max_len" \
    -print_final_stats=1 -artifact_prefix="$crashes/" "$@" "$corpus" "$SEEDS/$t" \
    >"$BUILD/fuzz/$t.log" 2>&1) || rc=$?
  grep -E '^(stat::number_of_executed_units|stat::peak_rss_mb)|cov:' "$BUILD/fuzz/$t.log" | tail -3
  if [[ $rc -ne 0 ]]; then
    echo "fuzz: $t FAILED (rc $rc); log: $BUILD/fuzz/$t.log; artifacts: $crashes" >&2
    grep -E 'ERROR|SUMMARY|==[0-9]+==|runtime error' "$BUILD/fuzz/$t.log" | head -20 >&2
    return 1
  fi
}

fail=0
if [[ "$TARGET" == "all" ]]; then
  for t in "${TARGETS[@]}"; do run_one "$t" "$@" || fail=1; done
else
  run_one "$TARGET" "$@" || fail=1
fi
exit $fail
