#!/usr/bin/env bash
# bench-vcan.sh - the CAN latency benchmark of ofpid-can (can-driver/benches/vcan_latency.rs)
# where vcan exists (native, or the user-mode-linux guest of scripts/vcan-vm.sh). Prints
# figures and ratios; asserts nothing.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/vcan-vm.sh --setup
OFPID_HOST="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), $(nproc) CPUs, kernel $(uname -r)"
export OFPID_HOST
export CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER="$PWD/scripts/vcan-vm.sh --ifaces vcan0 --"
cargo bench -p ofpid-can --features vcan_tests --bench vcan_latency "$@"
