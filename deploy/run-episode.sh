#!/usr/bin/env bash
# The main job: one closed-loop Policy-guided CEM push episode of the rectangular prism with the
# shipped default config (configs/default.toml, the paper's Table I) and the shipped policy,
# planner plus two worker processes (one randomized physics domain each, average risk) under the
# supervisor. Extra arguments go to `pgcem episode` (e.g. --seed 3 --duration 5).
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup.sh
# Only the two programs the episode runs (the test helpers' binaries are built by the tests).
cargo build --release --bin pgcem --bin pgcem-worker
run_id="main-$(date +%Y%m%d-%H%M%S)-$$"
out="runs/$run_id"
# The prior is the shipped default (assets/policy/push_prism.safetensors) unless "$@" names
# another with --policy.
bash deploy/supervise.sh --domains 2 --run-id "$run_id" -- \
  --config configs/default.toml --controller pg-cem --risk average --object prism --out "$out" "$@"
