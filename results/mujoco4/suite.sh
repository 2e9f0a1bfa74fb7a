#!/usr/bin/env bash
# The performance suite (configs/suites/performance.toml: Table II on the prism, with the prior the
# suite pins) on one engine: the first EPISODES episodes (default 10) of the policy, CEM and PG-CEM
# cells, whose seeds depend on (suite seed, episode index) only, so both engines face the same poses.
#   bash results/mujoco4/suite.sh mujoco2 [EPISODES]   # Debian's MuJoCo 2.2.2 (euler-bias)
#   bash results/mujoco4/suite.sh mujoco4 [EPISODES]   # MuJoCo 4.1 (implicitfast-gravcomp)
#   python3 results/mujoco4/compare.py results/mujoco4/performance-mujoco2/episodes.jsonl \
#       results/mujoco4/performance-mujoco4/episodes.jsonl
# Writes results/mujoco4/performance-<engine>/ and appends the command to COMMANDS.log. Resumable:
# rerunning it continues an interrupted run. The binary is built first and copied to
# results/mujoco4/.bin/<engine>/ (gitignored), so the two engines can run side by side.
set -euo pipefail
cd "$(dirname "$0")/../.."
engine="${1:?usage: suite.sh mujoco2|mujoco4 [EPISODES]}"
episodes="${2:-10}"
case "$engine" in
  mujoco2) features=(); physics=euler-bias ;;
  mujoco4) bash deploy/setup.sh --mujoco4; features=(--features pgcem-worker/mujoco4); physics=implicitfast-gravcomp ;;
  *) echo "unknown engine $engine (mujoco2 or mujoco4)" >&2; exit 2 ;;
esac
bins="results/mujoco4/.bin/$engine"
if [[ "${PGCEM_REUSE_BIN:-0}" != 1 || ! -x "$bins/pgcem" ]]; then
  cargo build --release -p pgcem-cli --bins "${features[@]}"
  mkdir -p "$bins" && cp target/release/pgcem "$bins/"
fi
out="results/mujoco4/performance-$engine"
cells=policy:prism:nominal:d1:nominal,cem:prism:nominal:d1:nominal,pg-cem:prism:nominal:d1:nominal
cmd=("$bins/pgcem" eval --suite configs/suites/performance.toml --out "$out"
     --episodes "$episodes" --jobs 1 --keep-going --cells "$cells")
log=results/mujoco4/COMMANDS.log
echo "# $(date -u +%FT%TZ) git $(git rev-parse --short HEAD) $(nproc) cores; uptime:$(uptime)" >>"$log"
echo "PGCEM_PHYSICS=$physics ${cmd[*]}  # binary: cargo build --release -p pgcem-cli ${features[*]}" >>"$log"
PGCEM_PHYSICS="$physics" "${cmd[@]}"
"$bins/pgcem" --version >"$out/VERSION"
