#!/usr/bin/env bash
# test-sampled.sh - the sampled-data analysis of `ofpid gains` against an outside computation
# (to be called by scripts/test.sh).
#
# 1. the project's Python environment .venv (scripts/python-venv.sh) with Pinocchio, SciPy and
#    NumPy, pinned in gains/tests/peer/requirements.txt
# 2. gains/tests/peer/sampled_peer.py: for the paper's arm (three settings) and the UR5
#    example, `ofpid gains sampled --json` against Pinocchio's linearisation, SciPy's
#    zero-order hold and NumPy's eigenvalues: spectral radius per configuration, continuous-
#    time abscissa, largest stable sample period
# Nothing is skipped: a missing package or a disagreement fails the run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
step() { printf '\n==== %s\n' "$*"; }

step "Python environment (.venv) with Pinocchio, SciPy and NumPy"
bash scripts/python-venv.sh gains/tests/peer/requirements.txt

step "the release binary"
cargo build --release -p ofpid-cli --quiet

step "ofpid gains sampled against Pinocchio + SciPy + NumPy"
.venv/bin/python gains/tests/peer/sampled_peer.py "$PWD/target/release/ofpid"
