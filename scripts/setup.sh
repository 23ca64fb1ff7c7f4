#!/usr/bin/env bash
# Idempotent setup for a fresh Debian 12 machine: installs the Debian and npm
# packages the build needs (only those missing), then configures and builds
# everything (libraries, CLI, tests, benchmarks) in ./build with one configure.
#
#   scripts/setup.sh            # install what is missing, configure, build
#   OANBV_SKIP_INSTALL=1 ...    # skip the package step (offline rebuilds)
#   OANBV_BUILD_TYPE=Debug ...  # other CMake build type (default Release)
#   OANBV_BUILD_TARGETS=oanbv   # build only these targets (scripts/package.sh)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

APT_PACKAGES=(
  build-essential cmake pkg-config ccache git clang-format
  libeigen3-dev libpcl-dev libopencv-dev libassimp-dev
  libosmesa6-dev libgl-dev libcgal-dev liboctomap-dev libsqlite3-dev
  libcpp-httplib-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev zlib1g-dev
  # ROS 2 bag readers (MCAP chunk compression, rosbag2 metadata.yaml)
  libzstd-dev liblz4-dev libyaml-dev
  # clang and its runtimes (ASan, UBSan, TSan, libFuzzer): scripts/sanitize.sh, scripts/fuzz.sh
  clang libclang-rt-14-dev
  chromium
  # a single-node Slurm cluster for the job-array test (scripts/slurm/local-cluster.sh); time: shard RSS
  slurmctld slurmd slurm-client munge time
  # the Debian package (scripts/package.sh) and its test: dpkg-shlibdeps; curl
  dpkg-dev curl
)
# Off x86-64 (e.g. aarch64), the evaluator's SSE2 intrinsics come from SIMDe.
if [[ "$(uname -m)" != "x86_64" ]]; then APT_PACKAGES+=(libsimde-dev); fi
# Node.js and npm (page assets, browser tests): Debian's packages only when no
# node/npm is on the PATH already (a machine may ship its own Node.js, and
# Debian's npm package conflicts with it).
if ! command -v node >/dev/null 2>&1; then APT_PACKAGES+=(nodejs); fi
if ! command -v npm >/dev/null 2>&1; then APT_PACKAGES+=(npm); fi

# shellcheck source=scripts/debian-packages.sh
source "$ROOT/scripts/debian-packages.sh"
if [[ "${OANBV_SKIP_INSTALL:-0}" != "1" ]]; then
  oanbv_install_missing setup "${APT_PACKAGES[@]}"
  # npm packages (page assets, browser tests) are installed when package.json exists.
  if [[ -f "$ROOT/package.json" ]]; then
    if [[ ! -d "$ROOT/node_modules" ]] || [[ "$ROOT/package.json" -nt "$ROOT/node_modules" ]]; then
      echo "setup: installing npm packages"
      (cd "$ROOT" && npm install --no-audit --no-fund --loglevel=error && touch node_modules)
    fi
  fi
fi

# Let ccache share objects between checkouts in different folders (CI clones elsewhere).
export CCACHE_BASEDIR="$ROOT"
BUILD_TYPE="${OANBV_BUILD_TYPE:-Release}"
EXTRA=()
if [[ "${CI:-}" == "true" ]]; then EXTRA+=(-DOANBV_WERROR=ON); fi
cmake -S "$ROOT" -B "$ROOT/build" -DCMAKE_BUILD_TYPE="$BUILD_TYPE" "${EXTRA[@]}" >/dev/null
JOBS="${OANBV_JOBS:-$(nproc)}"
TARGETS=()
for t in ${OANBV_BUILD_TARGETS:-}; do TARGETS+=(--target "$t"); done
cmake --build "$ROOT/build" -j "$JOBS" "${TARGETS[@]}"
echo "setup: build complete (build/bin/oanbv)"
