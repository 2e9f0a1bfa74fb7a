#!/usr/bin/env bash
# The test command: installs what is missing, builds in release mode (one profile
# for tests and binaries), runs every test of the workspace (the fault-injection
# suite tests/tests/faults.rs included) and fails if the tests left a shared-memory
# file behind.
#
# Test run ids start with a tag of this invocation (PGCEM_RUN_TAG, see
# pgcem_protocol::ipc::RunId::unique), so files of other processes on the machine,
# present before or created meanwhile, do not count.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup.sh
cargo build --release --workspace --bins

export PGCEM_RUN_TAG="t$$-"
shm_files() {
    # /dev/shm and iceoryx2's folder under /tmp, only names of this test run
    { ls -1 /dev/shm 2>/dev/null; find /tmp/iceoryx2 -maxdepth 3 2>/dev/null; } \
        | grep -F "pgcem_${PGCEM_RUN_TAG}" | sort || true
}
before=$(shm_files)
cargo test --release --workspace --exclude pgcem-e2e
# End-to-end tests one at a time: each runs several processes with worker
# deadlines, which two at once on a loaded 2-core machine can miss.
cargo test --release -p pgcem-e2e -- --test-threads=1
after=$(shm_files)
left=$(comm -13 <(echo "$before") <(echo "$after") | sed '/^$/d')
if [ -n "$left" ]; then
    echo "test.sh: error: the tests left shared-memory files behind:" >&2
    echo "$left" >&2
    exit 1
fi
echo "test.sh: no shared-memory file of this test run left behind"
