#!/usr/bin/env bash
# Checks that every C++ file of the tree is formatted by .clang-format
# (clang-format 14, Debian 12). Lists the files that are not and exits 1;
# `scripts/check-format.sh --fix` formats them in place instead.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
CF="$(command -v clang-format || command -v clang-format-14 || true)"
if [[ -z "$CF" ]]; then
  echo "check-format: clang-format not found (Debian package clang-format; scripts/setup.sh installs it)" >&2
  exit 1
fi
mapfile -t FILES < <(git ls-files '*.h' '*.cc' 2>/dev/null || find core render datasets sessions app tests -name '*.h' -o -name '*.cc')
if [[ "${1:-}" == "--fix" ]]; then
  "$CF" -i "${FILES[@]}"
  exit 0
fi
# One clang-format run over all files; it names each file that differs.
mapfile -t BAD < <("$CF" --dry-run --Werror "${FILES[@]}" 2>&1 | sed -n 's/^\([^: ]*\):[0-9]*:[0-9]*: error:.*/\1/p' | sort -u)
if ((${#BAD[@]})); then
  echo "check-format: ${#BAD[@]} of ${#FILES[@]} files differ from .clang-format (fix: scripts/check-format.sh --fix):" >&2
  printf '  %s\n' "${BAD[@]}" >&2
  exit 1
fi
echo "check-format: ${#FILES[@]} files formatted"
