#!/usr/bin/env bash
# The test command: installs what is missing, checks formatting and lints, builds in
# release mode (one profile for tests and binaries), runs every test of the workspace
# (the fault-injection suite tests/tests/faults.rs included) on the default engine
# (Debian's MuJoCo 2.2.2), fails if the tests left a shared-memory file behind, then
# runs the worker's and the end-to-end tests again on the opt-in MuJoCo 4.1
# (docs/mujoco4.md; `bash deploy/setup.sh --mujoco4` installs it into .venv-mujoco4/).
#   PGCEM_SKIP_MUJOCO4=1 bash deploy/test.sh    only the default engine
#
# Test run ids start with a tag of this invocation (PGCEM_RUN_TAG, see
# pgcem_protocol::ipc::RunId::unique), so files of other processes on the machine,
# present before or created meanwhile, do not count.
set -euo pipefail
cd "$(dirname "$0")/.."
# Seconds since the start at the end of each phase: CI's budget is 25 minutes in all.
phase() { echo "test.sh: $1 after ${SECONDS} s" >&2; }
bash deploy/setup.sh
cargo fmt --all -- --check
cargo build --release --workspace --bins
phase "setup and build"
cargo clippy --release --workspace --all-targets -- -D warnings
phase "clippy"

export PGCEM_RUN_TAG="t$$-"
shm_files() {
    # /dev/shm and iceoryx2's folder under /tmp, only names of this test run
    { ls -1 /dev/shm 2>/dev/null; find /tmp/iceoryx2 -maxdepth 3 2>/dev/null; } \
        | grep -F "pgcem_${PGCEM_RUN_TAG}" | sort || true
}
before=$(shm_files)
cargo test --release --workspace --exclude pgcem-e2e
phase "workspace tests"
# The reference plant of tests/tests/plant.rs: PyPI's mujoco and eclipse-zenoh in .venv-plant/.
bash deploy/setup.sh --plant
# End-to-end tests one at a time: each runs several processes with worker
# deadlines, which two at once on a loaded 2-core machine can miss.
cargo test --release -p pgcem-e2e -- --test-threads=1
phase "end-to-end tests"

if [ -z "${PGCEM_SKIP_MUJOCO4:-}" ]; then
  start=$SECONDS
  bash deploy/setup.sh --mujoco4
  # The end-to-end tests run target/release/{pgcem,pgcem-worker}: build them on MuJoCo 4 first.
  cargo build --release --workspace --bins --features pgcem-worker/mujoco4
  ./target/release/pgcem --version
  # The engine-dependent tests: physics, rollouts, determinism, policy, and the
  # end-to-end tests whose numbers come from the engine (episodes across processes
  # equal to in-process ones, physics across processes, the handshake's model check,
  # replay) with MuJoCo 4 binaries. Fault handling, the supervisors and the
  # transports (Zenoh included) do not depend on the engine: they ran above.
  # One package selection (worker + e2e) for both commands: cargo then resolves the
  # dependencies' features as for the workspace and reuses their build; the worker
  # alone would resolve them differently and rebuild every dependency.
  mj4=(--release -p pgcem-worker -p pgcem-e2e --features pgcem-worker/mujoco4)
  worker_tests=()
  for f in worker/tests/*.rs; do worker_tests+=(--test "$(basename "$f" .rs)"); done
  cargo test "${mj4[@]}" --lib "${worker_tests[@]}"
  cargo test "${mj4[@]}" --test ipc_physics --test run_description --test replay -- --test-threads=1
  cargo test "${mj4[@]}" --test episode -- --test-threads=1 same_episode writes_a_summary --skip zenoh
  # Leave the default engine's binaries in target/release (nothing to compile: only relinked).
  cargo build --release --workspace --bins
  echo "test: the MuJoCo 4.1 build and tests took $((SECONDS - start)) s" >&2
  phase "MuJoCo 4.1 part"
fi

after=$(shm_files)
left=$(comm -13 <(echo "$before") <(echo "$after") | sed '/^$/d')
if [ -n "$left" ]; then
    echo "test.sh: error: the tests left shared-memory files behind:" >&2
    echo "$left" >&2
    exit 1
fi
echo "test.sh: no shared-memory file of this test run left behind"
