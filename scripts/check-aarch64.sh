#!/usr/bin/env bash
# Cross-checks the evaluator on aarch64 (robot computers such as a Jetson,
# ARM laptops): builds core/planning/evaluator.cc — whose SSE2 intrinsics come from
# SIMDe there — with the sources its tests need and tests/core/evaluator_test.cc
# for aarch64, statically, and runs the tests under qemu-aarch64. They include
# the fast scorer against the reference scorer, which must agree bit for bit.
# Not part of CI (x86-64); takes ~2 min here (docs/EVALUATOR.md). Extra
# arguments go to the test binary (e.g. --gtest_filter=*Tiny*).
#
#   scripts/check-aarch64.sh            # install what is missing, build, run
#   OANBV_SKIP_INSTALL=1 ...            # skip the package step
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="$ROOT/build-aarch64"
PACKAGES=(g++-aarch64-linux-gnu qemu-user libsimde-dev libeigen3-dev googletest)

# shellcheck source=scripts/debian-packages.sh
source "$ROOT/scripts/debian-packages.sh"
if [[ "${OANBV_SKIP_INSTALL:-0}" != "1" ]]; then oanbv_install_missing check-aarch64 "${PACKAGES[@]}"; fi
CXX=aarch64-linux-gnu-g++
command -v "$CXX" >/dev/null || { echo "check-aarch64: $CXX not found" >&2; exit 2; }
command -v qemu-aarch64 >/dev/null || { echo "check-aarch64: qemu-aarch64 not found" >&2; exit 2; }
GTEST_SRC=/usr/src/googletest/googletest
[[ -f "$GTEST_SRC/src/gtest-all.cc" ]] || { echo "check-aarch64: $GTEST_SRC missing (googletest)" >&2; exit 2; }

# Only SIMDe's and GoogleTest's headers from the host: a plain -I/usr/include
# would put the host's C library headers before the cross compiler's.
mkdir -p "$OUT/include"
ln -sfn /usr/include/simde "$OUT/include/simde"
ln -sfn /usr/include/gtest "$OUT/include/gtest"
FLAGS=(-std=c++17 -O2 -DNDEBUG -I"$ROOT" -I/usr/include/eigen3 -I"$OUT/include")

# ccache (when present) keeps re-runs quick and knows about header changes.
CC_LAUNCH=()
if command -v ccache >/dev/null; then CC_LAUNCH=(ccache); fi
objects=()
pids=()
compile() {  # compile SOURCE OBJECT [EXTRA FLAGS...], in the background
  local src=$1 obj=$2
  shift 2
  echo "check-aarch64: compiling ${src#"$ROOT"/}"
  "${CC_LAUNCH[@]}" "$CXX" "${FLAGS[@]}" "$@" -c "$src" -o "$obj" &
  pids+=($!)
  objects+=("$obj")
}
compile "$GTEST_SRC/src/gtest-all.cc" "$OUT/gtest-all.o" -I"$GTEST_SRC"
compile "$GTEST_SRC/src/gtest_main.cc" "$OUT/gtest_main.o" -I"$GTEST_SRC"
# The same flag as core/CMakeLists.txt: no fused multiply-add in the evaluator.
compile "$ROOT/core/evaluator.cc" "$OUT/evaluator.o" -ffp-contract=off
for f in candidates traversability rigid camera; do compile "$ROOT/core/$f.cc" "$OUT/$f.o"; done
compile "$ROOT/tests/core/evaluator_test.cc" "$OUT/evaluator_test.o"
for p in "${pids[@]}"; do wait "$p"; done
# (static glibc warns that getaddrinfo needs the shared one: gtest's unused
# streaming listener; harmless here)
"$CXX" -static -o "$OUT/evaluator_test" "${objects[@]}" -lpthread 2> >(grep -v -e "getaddrinfo" -e "StreamingListener" >&2)

echo "check-aarch64: running the evaluator tests under qemu-aarch64"
qemu-aarch64 "$OUT/evaluator_test" --gtest_brief=1 "$@"
