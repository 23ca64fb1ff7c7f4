# shellcheck shell=bash
# Sourced by scripts/setup.sh and scripts/check-aarch64.sh (not run alone).
#
# oanbv_install_missing TAG PACKAGE...: installs those of the Debian packages
# that are not installed yet (apt-get, as root or via sudo); TAG starts each
# message.
oanbv_install_missing() {
  local tag=$1
  shift
  local missing=() p
  for p in "$@"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if ((${#missing[@]} == 0)); then
    echo "$tag: all Debian packages present"
    return 0
  fi
  echo "$tag: installing Debian packages: ${missing[*]}"
  local sudo=()
  if [[ $(id -u) -ne 0 ]]; then sudo=(sudo); fi
  "${sudo[@]}" apt-get update -qq
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends "${missing[@]}"
}
