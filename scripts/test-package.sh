#!/usr/bin/env bash
# The Debian package, end to end (the `package_deb` CTest test):
#
#   1. `cpack -G DEB` on the build directory makes oanbv_VERSION_ARCH.deb;
#      its Depends line must name installed Debian packages, cover every
#      shared library the binary needs, and resolve (`apt-get install -s`);
#   2. `dpkg-deb -x` unpacks it into an empty temporary prefix: the binary,
#      three.js with its licence, the man page (every subcommand has a
#      section, every option it names exists) and the docs must be there;
#   3. from that prefix, in an empty working directory with a bare
#      environment: `oanbv --help`, `simulate` (the demo scene), `plan`
#      (plan.json with a recommendation), `serve` on a free port: the page
#      (200, 3D view available), three.js from the prefix's share directory,
#      /api/health; then the page in headless Chromium draws its 3D view
#      (tests/browser/package_page.mjs);
#   4. the same installed binary without its three.js must say "3D view
#      off", not fall back to the source tree's node_modules.
#
# Step 3 runs with the source and build trees hidden behind an empty tmpfs
# in a private mount namespace when `unshare` allows it (root): nothing
# there can be read. Otherwise it runs with the trees in place, and the
# checks that the server reports its three.js under the prefix and step 4
# show that the binary does not use them.
#
#   scripts/test-package.sh [BUILD_DIR [LOG_DIR]]
#
# Without cpack, dpkg-deb, dpkg-shlibdeps or curl, or without three.js in
# the package, it fails under CI (CI=true) and prints SKIPPED elsewhere.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="$(cd "${1:-$ROOT/build}" && pwd)"
LOGS="${2:-$BUILD/test-output/package}"
CPACK="${CPACK:-cpack}"
t0=$(date +%s)
say() { echo "package: [$(($(date +%s) - t0)) s] $*"; }
die() {
  echo "package: FAILED: $*" >&2
  exit 1
}
cannot_run() {
  if [[ "${CI:-}" == "true" ]]; then die "under CI the package test must run: $*"; fi
  echo "SKIPPED: $*"
  exit 0
}

missing=""
for t in "$CPACK" dpkg-deb dpkg-shlibdeps dpkg-query curl zcat readelf ldd; do
  command -v "$t" >/dev/null || missing+=" $t"
done
[[ -z "$missing" ]] || cannot_run "missing$missing (Debian packages cmake, dpkg-dev, curl, gzip, binutils)"
[[ -f "$BUILD/CPackConfig.cmake" ]] || die "$BUILD has no CPackConfig.cmake (configure first)"
[[ -x "$BUILD/bin/oanbv" ]] || die "$BUILD/bin/oanbv is not built"

rm -rf "$LOGS"
mkdir -p "$LOGS"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/oanbv-package.XXXXXX")"
SERVER_PID=""
cleanup() {
  if [[ -n "$SERVER_PID" ]] && kill -0 "$SERVER_PID" 2>/dev/null; then kill "$SERVER_PID" 2>/dev/null || true; fi
  rm -rf "$WORK"
}
trap cleanup EXIT
case "$WORK/" in "$ROOT"/* | "$BUILD"/*) die "the temporary prefix $WORK lies inside the source or build tree" ;; esac

# -- 1. the package ----------------------------------------------------------
"$CPACK" -G DEB --config "$BUILD/CPackConfig.cmake" -B "$WORK/cpack" >"$LOGS/cpack.log" 2>&1 ||
  die "cpack failed ($LOGS/cpack.log): $(tail -3 "$LOGS/cpack.log")"
debs=("$WORK"/cpack/oanbv_*.deb)
[[ -f "${debs[0]}" && ${#debs[@]} == 1 ]] || die "cpack made no single oanbv_*.deb: ${debs[*]}"
DEB="${debs[0]}"
cp "$DEB" "$LOGS/"
t_pack=$(date +%s)
say "$(basename "$DEB"): $(stat -c %s "$DEB") bytes, installed size $(dpkg-deb -f "$DEB" Installed-Size) KiB ($((t_pack - t0)) s)"
# Unpacked now: the checks of step 1 look at the binary that was packaged.
PREFIX="$WORK/prefix"
mkdir -p "$PREFIX" "$WORK/run" "$WORK/home"
dpkg-deb -x "$DEB" "$PREFIX"
dpkg-deb -c "$DEB" >"$LOGS/contents.txt"
BIN="$PREFIX/usr/bin/oanbv"
[[ -x "$BIN" ]] || die "the package has no executable /usr/bin/oanbv"
DEPENDS="$(dpkg-deb -f "$DEB" Depends)"
[[ -n "$DEPENDS" ]] || die "the package has no Depends line"
say "Depends: $DEPENDS"
declare -A depends=()
IFS=',' read -ra entries <<<"$DEPENDS"
for e in "${entries[@]}"; do
  name="$(sed -E 's/^ *([^ (]+).*/\1/' <<<"$e")"
  [[ "$name" =~ ^[a-z0-9][a-z0-9.+-]+$ ]] || die "Depends entry '$e' is not a Debian package name"
  [[ "$(dpkg-query -W -f='${Status}' "$name" 2>/dev/null || true)" == "install ok installed" ]] ||
    die "Depends names $name, which is not an installed Debian package"
  depends[$name]=1
done
# Every shared library the binary needs comes from a package it depends on
# (one dpkg -S for all of them: the paths as ldd gives them, resolved, and
# with or without /usr, as dpkg knows them on a merged-/usr system).
LDD="$(ldd "$BIN")"
mapfile -t needed < <(readelf -d "$BIN" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p')
declare -A lib_path=()
paths=()
for lib in "${needed[@]}"; do
  path="$(awk -v l="$lib" '{ n = $1; sub(".*/", "", n) } n == l { print ($2 == "=>") ? $3 : $1 }' <<<"$LDD")"
  [[ "$path" == /* ]] || die "ldd does not find $lib"
  lib_path[$lib]="$path"
  paths+=("$path" "$(readlink -f "$path")" "${path#/usr}" "/usr${path}")
done
declare -A owner_of=()
while IFS= read -r line; do
  [[ "$line" == *": /"* ]] || continue
  owner_of["${line#*: }"]="${line%%:*}"
done < <(dpkg -S "${paths[@]}" 2>/dev/null || true)
for lib in "${needed[@]}"; do
  path="${lib_path[$lib]}"
  owner=""
  for p in "$path" "$(readlink -f "$path")" "${path#/usr}" "/usr${path}"; do
    owner="${owner_of[$p]:-}"
    [[ -z "$owner" ]] || break
  done
  [[ -n "$owner" ]] || die "$lib ($path) belongs to no Debian package"
  [[ -n "${depends[$owner]:-}" ]] || die "$lib comes from $owner, which Depends does not name"
done
say "the ${#needed[@]} libraries the binary needs all come from packages Depends names"
if command -v apt-get >/dev/null; then
  apt-get install -s "$DEB" >"$LOGS/apt-simulate.log" 2>&1 ||
    die "apt-get install -s cannot install the package ($LOGS/apt-simulate.log)"
  grep -q "^Inst oanbv " "$LOGS/apt-simulate.log" || die "apt-get install -s would not install oanbv"
fi

# -- 2. what the prefix holds ---------------------------------------------------
THREE="$PREFIX/usr/share/oanbv/node_modules/three"
for f in usr/bin/oanbv usr/share/man/man1/oanbv.1.gz usr/share/doc/oanbv/README.md \
  usr/share/doc/oanbv/docs/API.md usr/share/doc/oanbv/docs/TESTING.md; do
  [[ -f "$PREFIX/$f" ]] || die "the package has no /$f"
done
if [[ ! -f "$THREE/build/three.module.js" ]]; then
  cannot_run "the package has no three.js (npm install in $ROOT, then re-run cmake)"
fi
for f in examples/jsm/controls/OrbitControls.js LICENSE; do
  [[ -f "$THREE/$f" ]] || die "the package has three.js without $f"
done
grep -q "MIT License" "$THREE/LICENSE" || die "three.js's LICENSE is not its MIT licence"
if ldd "$BIN" | grep -E "not found|$ROOT|$BUILD" >"$LOGS/ldd-bad.txt"; then
  die "the installed binary's libraries: $(cat "$LOGS/ldd-bad.txt")"
fi

# The man page: a page of section 1 with a section per subcommand, naming
# only options that exist.
MAN="$WORK/oanbv.1"
zcat "$PREFIX/usr/share/man/man1/oanbv.1.gz" >"$MAN"
grep -q '^\.TH OANBV 1 ' "$MAN" || die "the man page has no .TH OANBV 1 header"
# Every command's --help, two at a time (each start of the binary takes ~0.3 s).
H="$WORK/help"
mkdir -p "$H"
subcommands_in() { sed -n '/^Subcommands:/,$p' "$1" | sed -n 's/^  \([a-z][a-z-]*\)  .*/\1/p'; }
# shellcheck disable=SC2016  # expanded by sh -c
helps() { xargs -P 2 -I{} sh -c '"$1" $2 --help >"$3/$2"' sh "$BIN" {} "$H" || die "oanbv ... --help failed"; }
"$BIN" --help >"$H/oanbv"
subcommands_in "$H/oanbv" | helps
commands=()
nested=()
for sub in $(subcommands_in "$H/oanbv"); do
  inner="$(subcommands_in "$H/$sub")"
  if [[ -z "$inner" ]] || [[ "$sub" == bench ]]; then commands+=("$sub"); fi
  for n in $inner; do nested+=("$sub $n"); done
done
printf '%s\n' "${nested[@]}" | helps
commands+=("${nested[@]}")
for c in "${commands[@]}"; do
  grep -q "^\.SS \"oanbv $c\b" "$MAN" || die "the man page has no section for 'oanbv $c'"
done
HELP="$WORK/help.txt"
cat "$H"/* >"$HELP"
grep -o -- '--[a-z0-9-]*' "$HELP" | LC_ALL=C sort -u >"$WORK/help-options.txt"
grep -o '\\-\\-[a-z0-9\\-]*' "$MAN" | sed 's/\\//g' | LC_ALL=C sort -u >"$WORK/man-options.txt"
unknown="$(LC_ALL=C comm -23 "$WORK/man-options.txt" "$WORK/help-options.txt" | tr '\n' ' ')"
[[ -z "$unknown" ]] || die "the man page names options that no --help lists: $unknown"
say "man page: a section for each of ${#commands[@]} subcommands; its $(wc -l <"$WORK/man-options.txt") options exist"
if command -v man >/dev/null; then
  man --warnings -l "$MAN" >"$LOGS/man.txt" 2>"$LOGS/man-warnings.txt" || die "man cannot format the page"
  [[ ! -s "$LOGS/man-warnings.txt" ]] || die "man warns: $(head -3 "$LOGS/man-warnings.txt")"
fi

# -- 3. run from the prefix ---------------------------------------------------
# A bare environment, an empty working directory, and (when the kernel lets
# us) the source and build trees hidden.
HIDE=("$ROOT")
case "$BUILD/" in "$ROOT"/*) ;; *) HIDE+=("$BUILD") ;; esac
# shellcheck disable=SC2016  # expanded by sh -c
hide='for d in "$@"; do case "$d" in --) shift; break ;; esac; mount -t tmpfs -o size=64k,mode=0755 none "$d" || exit 99; shift; done; exec "$@"'
hidden=no
if unshare --mount --propagation private sh -c "$hide" sh "${HIDE[@]}" -- test ! -e "$ROOT/CMakeLists.txt" 2>/dev/null; then
  hidden=yes
fi
# CMD: the bare environment, then the namespace that hides the trees.
wrapper() {
  CMD=(env -i PATH=/usr/bin:/bin HOME="$WORK/home" LANG=C.UTF-8)
  if [[ "$hidden" == yes ]]; then CMD+=(unshare --mount --propagation private sh -c "$hide" sh "${HIDE[@]}" --); fi
}
run() {
  wrapper
  (cd "$WORK/run" && exec "${CMD[@]}" "$@")
}
say "source tree hidden while the package runs: $hidden"
if [[ "$hidden" == yes ]]; then
  run test ! -e "$ROOT/node_modules/three/build/three.module.js" || die "the source tree is still visible"
fi

run "$BIN" --help >"$LOGS/help.txt" || die "oanbv --help failed"
grep -q "^  serve " "$LOGS/help.txt" || die "oanbv --help lists no serve"
run "$BIN" --version >"$LOGS/version.txt" || die "oanbv --version failed"
say "$(cat "$LOGS/version.txt")"
run "$BIN" simulate --family outdoor --env 3 --seed 7 --out capture --quiet >"$LOGS/simulate.log" 2>&1 ||
  die "oanbv simulate failed ($LOGS/simulate.log): $(tail -2 "$LOGS/simulate.log")"
run "$BIN" capture validate capture >>"$LOGS/simulate.log" 2>&1 || die "the simulated capture is not valid"
run "$BIN" plan capture --out plan >"$LOGS/plan.log" 2>&1 ||
  die "oanbv plan failed ($LOGS/plan.log): $(tail -2 "$LOGS/plan.log")"
for f in plan.json overlay.png contact_sheet.png report.html; do
  [[ -s "$WORK/run/plan/$f" ]] || die "oanbv plan wrote no plan/$f"
done
cp "$WORK/run/plan/plan.json" "$LOGS/"
grep -q '"recommended_id": *[0-9]' "$WORK/run/plan/plan.json" || die "plan.json has no recommendation"
say "$(grep -m1 '^recommended:' "$LOGS/plan.log" | cut -c1-60)..."

# serve: a free port, the plan of the capture made at start.
start_server() {
  rm -f "$WORK/run/port" "$WORK/run/token"
  wrapper
  # One process: the subshell execs env, which execs the server.
  (cd "$WORK/run" && exec "${CMD[@]}" "$BIN" serve --port 0 --port-file port --token-file token \
    --db sessions.db --plan capture) >"$LOGS/serve.log" 2>&1 &
  SERVER_PID=$!
  for _ in $(seq 200); do
    if [[ -s "$WORK/run/port" ]] && grep -q "3D view" "$LOGS/serve.log"; then
      PORT="$(cat "$WORK/run/port")"
      TOKEN="$(cat "$WORK/run/token")"
      BASE="http://127.0.0.1:$PORT"
      return 0
    fi
    kill -0 "$SERVER_PID" 2>/dev/null || die "oanbv serve exited: $(tail -3 "$LOGS/serve.log")"
    sleep 0.1
  done
  die "oanbv serve did not start in 20 s: $(tail -3 "$LOGS/serve.log")"
}
stop_server() {
  kill -TERM "$SERVER_PID"
  wait "$SERVER_PID" || die "oanbv serve did not stop cleanly (exit $?): $(tail -3 "$LOGS/serve.log")"
  SERVER_PID=""
}
start_server
URL="$(sed -n 's/.*operator page at \(http:[^ ]*\).*/\1/p' "$LOGS/serve.log" | head -1)"
[[ -n "$URL" ]] || die "oanbv serve printed no URL"
VENDOR="$(realpath "$PREFIX/usr/share/oanbv/node_modules")"
grep -qF "3D view: three.js from $VENDOR" "$LOGS/serve.log" ||
  die "the server does not serve three.js from the package ($VENDOR): $(grep '3D view' "$LOGS/serve.log")"
fetch() { # fetch PATH OUT: the status code
  curl -s -o "$2" -w '%{http_code}' -H "Authorization: Bearer $TOKEN" "$BASE$1" || echo "000"
}
[[ "$(fetch / "$WORK/page.html")" == 200 ]] || die "GET / did not answer 200"
grep -q '<meta name="oanbv-three" content="true">' "$WORK/page.html" ||
  die "the page says its 3D view is unavailable: $(grep oanbv-three "$WORK/page.html")"
[[ "$(fetch /assets/app.js "$WORK/app.js")" == 200 ]] || die "GET /assets/app.js did not answer 200"
for m in build/three.module.js examples/jsm/controls/OrbitControls.js; do
  [[ "$(fetch "/vendor/three/$m" "$WORK/module.js")" == 200 ]] || die "GET /vendor/three/$m did not answer 200"
  cmp -s "$WORK/module.js" "$THREE/$m" || die "/vendor/three/$m is not the package's file"
done
[[ "$(fetch /api/health "$WORK/health.json")" == 200 ]] || die "GET /api/health did not answer 200"
grep -q '"three":true' "$WORK/health.json" || die "/api/health: $(cat "$WORK/health.json")"
for _ in $(seq 300); do
  fetch /api/state "$WORK/state.json" >/dev/null
  grep -q '"current_plan":[0-9]' "$WORK/state.json" && break
  sleep 0.1
done
grep -q '"current_plan":[0-9]' "$WORK/state.json" || die "the server did not plan the capture: $(cat "$WORK/state.json")"
say "serve: page, app.js, three.js from $VENDOR, health and the plan answered"

# The page in Chromium, when node is there (the browser tests need it too).
if command -v node >/dev/null && [[ -f "$ROOT/tests/browser/package_page.mjs" ]]; then
  node "$ROOT/tests/browser/package_page.mjs" --url "$URL" --oanbv "$BIN" --out "$LOGS" >"$LOGS/browser.log" 2>&1 ||
    die "the page in Chromium ($LOGS/browser.log): $(tail -3 "$LOGS/browser.log")"
  if grep -q '^SKIPPED' "$LOGS/browser.log"; then
    say "browser check not run: $(grep '^SKIPPED' "$LOGS/browser.log" | cut -c10-)"
  else
    say "$(grep -m1 '3D view drawn' "$LOGS/browser.log" | sed 's/^e2e: //')"
  fi
elif [[ "${CI:-}" == "true" ]]; then
  die "under CI the package's page must be checked in Chromium: no node"
fi
stop_server
grep -q "oanbv serve: stopping (signal 15)" "$LOGS/serve.log" || die "oanbv serve did not report stopping"

# -- 4. no fallback to the source tree ------------------------------------------
# With its own three.js gone, the installed binary has no 3D view, even with
# the source tree (and its node_modules) in place.
mv "$PREFIX/usr/share/oanbv/node_modules" "$WORK/three-aside"
hidden_before=$hidden
hidden=no
start_server
grep -q "3D view off" "$LOGS/serve.log" ||
  die "without its three.js the installed binary found another: $(grep '3D view' "$LOGS/serve.log")"
if [[ "$(fetch / "$WORK/page.html")" != 200 ]] || ! grep -q 'content="false"' "$WORK/page.html"; then
  die "without three.js the page does not say its 3D view is off"
fi
stop_server
hidden=$hidden_before
mv "$WORK/three-aside" "$PREFIX/usr/share/oanbv/node_modules"

say "PASSED in $(($(date +%s) - t0)) s (package $((t_pack - t0)) s; logs in $LOGS)"
