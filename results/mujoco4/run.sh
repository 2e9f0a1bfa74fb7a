#!/usr/bin/env bash
# The main job's episode (configs/default.toml, PG-CEM, average risk, 2 worker processes under the
# supervisor, the shipped prior, the rectangular prism) on MuJoCo 4.1 (docs/mujoco4.md), once with
# Playground's physics (implicitfast-gravcomp) and once with the 2.2.2 physics (euler-bias), plus
# the same episode on the default MuJoCo 2.2.2 for comparison. Writes
# results/mujoco4/<engine>-<physics>-seed<S>/{summary.json,plan.mcap} and COMMANDS.log.
#   bash results/mujoco4/run.sh [SEED] [extra pgcem episode arguments, e.g. --duration 5]
# Run it on a quiet machine: the episodes' plan-step times are recorded.
set -euo pipefail
cd "$(dirname "$0")/../.."
seed="${1:-0}"
shift || true
policy=assets/policy/push_prism_bc3.safetensors
bash deploy/setup.sh --mujoco4
bins="$(mktemp -d)"
trap 'rm -rf "$bins"' EXIT
build() { # $1: label, then cargo features
  local label=$1; shift
  cargo build --release --workspace --bins "$@"
  mkdir -p "$bins/$label" && cp target/release/pgcem target/release/pgcem-worker "$bins/$label/"
}
build mujoco2
build mujoco4 --features pgcem-worker/mujoco4
log=results/mujoco4/COMMANDS.log
echo "# $(date -u +%FT%TZ) git $(git rev-parse --short HEAD) $(nproc) cores" >>"$log"
for run in mujoco2:euler-bias mujoco4:implicitfast-gravcomp mujoco4:euler-bias; do
  IFS=: read -r label physics <<<"$run"
  out="results/mujoco4/$label-$physics-seed$seed"
  rm -rf "$out"
  cmd=(bash deploy/supervise.sh --domains 2 --run-id "m4-$label-$physics-$$" --
       --config configs/default.toml --controller pg-cem --risk average --object prism --policy "$policy"
       --seed "$seed" --out "$out" "$@")
  echo "PGCEM_PHYSICS=$physics PGCEM_BIN_DIR=<$label build> ${cmd[*]}" >>"$log"
  PGCEM_PHYSICS="$physics" PGCEM_BIN_DIR="$bins/$label" "${cmd[@]}"
  "$bins/$label/pgcem" --version >"$out/VERSION"
done
# Leave the default engine's binaries in target/release.
cargo build --release --workspace --bins
