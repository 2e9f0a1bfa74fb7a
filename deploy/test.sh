#!/usr/bin/env bash
# The test command: installs what is missing, builds in release mode (one profile
# for tests and binaries) and runs every test of the workspace on the default
# engine (Debian's MuJoCo 2.2.2), then the same build and the whole suite again on
# the opt-in MuJoCo 4.1 (docs/mujoco4.md; `bash deploy/setup.sh --mujoco4` installs
# it into .venv-mujoco4/). The time the second engine adds is printed at the end.
#   PGCEM_SKIP_MUJOCO4=1 bash deploy/test.sh    only the default engine
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup.sh
cargo build --release --workspace --bins
cargo test --release --workspace
if [ -z "${PGCEM_SKIP_MUJOCO4:-}" ]; then
  start=$SECONDS
  bash deploy/setup.sh --mujoco4
  # The end-to-end tests run target/release/{pgcem,pgcem-worker}: build them on MuJoCo 4 first.
  cargo build --release --workspace --bins --features pgcem-worker/mujoco4
  ./target/release/pgcem --version
  cargo test --release --workspace --features pgcem-worker/mujoco4
  # Leave the default engine's binaries in target/release (nothing to compile: only relinked).
  cargo build --release --workspace --bins
  echo "test: the MuJoCo 4.1 build and tests took $((SECONDS - start)) s" >&2
fi
