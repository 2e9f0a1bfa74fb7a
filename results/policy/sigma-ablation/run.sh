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
  [constant]=assets/policy/push_prism.safetensors
  [logstd-head]=results/policy/bc-v3-logstd/logstd-s2.safetensors
  [ppo]=results/policy/ppo-v3-anchored/policy.safetensors
  # The shipping candidate (issue 20): PPO of the clone without the steering feature;
  # run at Table I's eta only, as the PG-CEM check of that prior.
  [ppo-nosteer]=results/policy/ppo-nosteer/policy-19.4M.safetensors
)
for eta in eta0.01 eta0 eta0.1; do
  sources=(constant logstd-head ppo)
  [ "$eta" = eta0.01 ] && sources+=(ppo-nosteer)
  for source in "${sources[@]}"; do
    cells="pg-cem:prism:nominal:d1:nominal+$eta,pg-cem:cube:nominal:d1:nominal+$eta"
    echo "== $(date -u +%FT%TZ) $source $eta (rev $(git rev-parse --short HEAD), $(${PGCEM:-./target/release/pgcem} --version))"
    ${PGCEM:-./target/release/pgcem} eval --suite configs/suites/sigma-ablation.toml --out "$out_root/$source" \
      --policy "${prior[$source]}" --episodes "$episodes" --jobs 2 --cells "$cells"
  done
done
