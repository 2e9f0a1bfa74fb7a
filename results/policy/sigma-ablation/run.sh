#!/usr/bin/env bash
# Issue 20, item 3: the Sigma-source x eta ablation of Policy-guided CEM
# (configs/suites/sigma-ablation.toml). Resumable: re-running it skips the episodes
# already in runs/sigma-ablation/<source>/episodes.jsonl. Run it niced in the
# background:  nohup nice -n 19 bash results/policy/sigma-ablation/run.sh > runs/sigma-ablation.log 2>&1 &
#   EPISODES=15 (per object cell; two objects -> 30 per variant)
#   OUT_ROOT=runs/sigma-ablation (one folder per Sigma source below it)
#   PGCEM=./target/release/pgcem (e.g. a MuJoCo 4 build; PGCEM_PHYSICS=euler-bias picks the
#   default engine's physics on it - the engine is recorded with every episode)
set -euo pipefail
cd "$(dirname "$0")/../../.."
episodes=${EPISODES:-15}
out_root=${OUT_ROOT:-runs/sigma-ablation}
declare -A prior=(
  [constant]=assets/policy/push_prism_bc3.safetensors
  [logstd-head]=results/policy/bc-v3-logstd/logstd-s2.safetensors
  [ppo]=results/policy/ppo-v3-anchored/policy.safetensors
  # PPO of the clone without the steering feature (issue 20 items 1 and 4), the RL-trained
  # shipping candidate; added after the first three sources.
  [ppo-nosteer]=results/policy/ppo-nosteer/policy-19.4M.safetensors
  # The log-std head shifted by +2.414, so that the KL weight of Eq. (12) (the per-step mean of
  # Sigma_pi^-1) has the constant head's median along a PG-CEM episode
  # (../bc-v3-logstd-shifted/): the learned shape at the constant's strength.
  [logstd-shifted]=results/policy/bc-v3-logstd-shifted/logstd-s2-shift2.41.safetensors
  # The same construction on the clone without the steering feature (issue 20 item 4;
  # ../bc-v3-nosteer-logstd/).
  [nosteer-logstd-shifted]=results/policy/bc-v3-nosteer-logstd/logstd-s2-shifted.safetensors
  # The shipped prior with a per-joint log-std shift, so that each joint's median Sigma_pi^-1
  # is the constant head's on selection states (issue 41 item 3; ../bc-v3-logstd-perjoint/).
  [perjoint-shifted]=results/policy/bc-v3-logstd-perjoint/perjoint.safetensors
)
# (source eta) in the order they run: the 3 x 3 design first, then the later sources.
variants=(
  "constant eta0.01" "logstd-head eta0.01" "ppo eta0.01" "ppo-nosteer eta0.01"
  "constant eta0" "logstd-head eta0" "ppo eta0"
  "constant eta0.1" "logstd-head eta0.1" "ppo eta0.1"
  "logstd-shifted eta0.01" "nosteer-logstd-shifted eta0.01" "ppo-nosteer eta0" "ppo-nosteer eta0.1"
  "perjoint-shifted eta0.01"
)
# ONLY="source eta" runs that one variant (e.g. ONLY="perjoint-shifted eta0.01").
if [ -n "${ONLY:-}" ]; then variants=("$ONLY"); fi
for v in "${variants[@]}"; do
  read -r source eta <<< "$v"
  cells="pg-cem:prism:nominal:d1:nominal+$eta,pg-cem:cube:nominal:d1:nominal+$eta"
  echo "== $(date -u +%FT%TZ) $source $eta (rev $(git rev-parse --short HEAD), $(${PGCEM:-./target/release/pgcem} --version))"
  ${PGCEM:-./target/release/pgcem} eval --suite configs/suites/sigma-ablation.toml --out "$out_root/$source" \
    --policy "${prior[$source]}" --episodes "$episodes" --jobs 2 --cells "$cells"
done
