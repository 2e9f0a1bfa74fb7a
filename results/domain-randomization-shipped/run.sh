#!/bin/bash
# Fig. 6 with the shipped prior (issue 21, item 5): PG-CEM over D = 4 randomized domains with each of
# the four risk aggregators, on the slippery and the sticky plant, 20 episodes per cell. The nominal
# column is results/robustness-shipped/'s pg-cem cell of the same id and seeds; this script first
# re-runs its episode 0 in this suite (runs/dr-shipped-nominal-check) to show the episodes are the same.
# Run from anywhere; it works in the repository root. Resumes: finished episodes are skipped.
# PGCEM names the binary: a MuJoCo 4 build (`cargo build --release --workspace --bins --features
# pgcem-worker/mujoco4`).
# The episodes are MuJoCo 4.1: the sourced file refuses a binary of another engine.
source "$(dirname "$0")/../mujoco4-eval-env.sh"
P=assets/policy/push_prism.safetensors
S=configs/suites/domain-randomization.toml
T=runs/domain-randomization-shipped.times
if [ ! -s runs/dr-shipped-nominal-check/episodes.jsonl ]; then
  date -u +"nominal check start %FT%TZ" >> $T
  $B eval --suite $S --out runs/dr-shipped-nominal-check --episodes 1 --jobs 2 --policy $P \
    --cells pg-cem:prism:slippery:d1:nominal,pg-cem:prism:sticky:d1:nominal
fi
python3 results/compare_episodes.py runs/dr-shipped-nominal-check results/robustness-shipped/run
C=""
for c in slippery sticky; do for r in average cvar worst-case exp-weight; do C="$C,pg-cem:prism:$c:d4:$r"; done; done
date -u +"dr start %FT%TZ" >> $T
$B eval --suite $S --out runs/domain-randomization-shipped --episodes 20 --jobs 2 --cells ${C#,} --policy $P
date -u +"dr end %FT%TZ" >> $T
