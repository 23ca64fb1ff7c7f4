#!/usr/bin/env bash
# The README's optional third command: build the `oanbv` binary (installing
# the Debian packages the build needs when missing, as scripts/setup.sh
# does) and the Debian package build/oanbv_VERSION_ARCH.deb
# (cmake/Packaging.cmake), then print how to install it.
#
#   scripts/package.sh
#   sudo apt install ./build/oanbv_0.1.0_amd64.deb
#
# The package holds the binary, three.js for the operator page's 3D view,
# the man page and the docs; its dependencies are Debian's runtime library
# packages (dpkg-shlibdeps). scripts/test-package.sh tests it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OANBV_BUILD_TARGETS=oanbv "$ROOT/scripts/setup.sh"
cd "$ROOT/build"
rm -f oanbv_*.deb
cpack -G DEB
debs=(oanbv_*.deb)
[[ -f "${debs[0]}" ]] || { echo "package: cpack made no oanbv_*.deb" >&2; exit 1; }
echo "package: build/${debs[0]} ($(du -h "${debs[0]}" | cut -f1)), Depends: $(dpkg-deb -f "${debs[0]}" Depends)"
echo "package: install it with"
echo "  sudo apt install ./build/${debs[0]}"
