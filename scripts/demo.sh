#!/usr/bin/env bash
# The README's main command: set up a fresh machine (packages, build), then
# run the main job on the built-in demo scene. Extra arguments go to
# `oanbv demo` (e.g. --headless, --out DIR).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
exec "$ROOT/build/bin/oanbv" demo "$@"
