#!/usr/bin/env bash
# test.sh - every test of ofpid, from a fresh machine: the README's test command and CI's.
#
# 1. installs the system packages the tests need (scripts/install-deps.sh)
# 2. checks formatting, lints and the no_std build of the core
# 3. runs the Rust unit, integration and end-to-end tests (cargo test), then the AFL++ codec
#    fuzzers for 10 s each (scripts/fuzz.sh; the first run installs cargo-afl and AFL++);
#    the accuracy of the law's power against mpmath (scripts/test-pow.sh, which makes the .venv)
# 4. the FMU tests with outside importers: FMPy validate/simulate, FMU2Slave, SSP, libcosim
#    (scripts/test-fmu.sh, which makes the .venv)
# 5. the URDF plant against Pinocchio (scripts/test-urdf.sh); the sampled-data analysis of
#    `ofpid gains` against Pinocchio, SciPy and NumPy (scripts/test-sampled.sh)
# 6. the SocketCAN tests on vcan: natively, or in a user-mode-linux guest (scripts/test-vcan.sh)
# Each step stops the run on failure; nothing is skipped.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
step() { printf '\n==== %s\n' "$*"; }

step "system packages"
bash scripts/install-deps.sh

step "format and lints"
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings

step "ofpid-core builds without std (microcontroller drives)"
cargo build -p ofpid-core --no-default-features --quiet

step "Rust tests"
cargo test --workspace --quiet

step "the law's power against mpmath on 10^6 arguments (below 1 ULP)"
bash scripts/test-pow.sh

step "codec fuzzing (AFL++, bounded)"
bash scripts/fuzz.sh

step "FMU tests with FMPy and other masters"
bash scripts/test-fmu.sh

step "the URDF plant against Pinocchio"
bash scripts/test-urdf.sh

step "the sampled-data analysis against Pinocchio, SciPy and NumPy"
bash scripts/test-sampled.sh

step "SocketCAN tests on vcan"
bash scripts/test-vcan.sh

step "all test stages passed"
