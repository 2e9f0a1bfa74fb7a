#!/usr/bin/env bash
# The test command: installs what is missing, builds in release mode (one profile
# for tests and binaries) and runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup.sh
cargo build --release --workspace --bins
cargo test --release --workspace
