#!/usr/bin/env bash
# install-deps.sh - install what the build and the tests need on a fresh Debian machine.
#
#   libclang-dev            bindgen in the `fmi` crate (the FMU importer used by the tests)
#   can-utils               cangen / candump, the independent CAN peers of the vcan tests
#   user-mode-linux, busybox-static, gcc, libc6-dev
#                           the CAN-capable guest of scripts/vcan-vm.sh (this kernel has no CAN)
# Idempotent: installs only what is missing. Needs root (or sudo) for apt-get.
set -euo pipefail
pkgs=(libclang-dev can-utils user-mode-linux busybox-static gcc libc6-dev iproute2)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
  echo "install-deps: apt-get install ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
