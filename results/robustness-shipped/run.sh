#!/bin/bash
# Fig. 5 with the shipped prior: policy cells at 100, then the ten planner cells at 30.
# Run from anywhere; it works in the repository root. Resumes: finished episodes are skipped.
# PGCEM names the binary: a MuJoCo 4 build (`cargo build --release --workspace --bins --features
# pgcem-worker/mujoco4`); the committed episodes ran with the build of 35807a6.
# The episodes are MuJoCo 4.1: the sourced file refuses a binary of another engine.
source "$(dirname "$0")/../mujoco4-eval-env.sh"
P=assets/policy/push_prism.safetensors
S=configs/suites/robustness.toml
date -u +"policy start %FT%TZ" >> runs/robustness-shipped.times
$B eval --suite $S --out runs/robustness-shipped --episodes 100 --jobs 2 --cells policy:prism:light:d1:nominal,policy:prism:heavy:d1:nominal,policy:prism:slippery:d1:nominal,policy:prism:sticky:d1:nominal,policy:prism:light-slippery:d1:nominal --policy $P
date -u +"planners start %FT%TZ" >> runs/robustness-shipped.times
C=""
for c in light heavy slippery sticky light-slippery; do C="$C,cem:prism:$c:d1:nominal,pg-cem:prism:$c:d1:nominal"; done
$B eval --suite $S --out runs/robustness-shipped --episodes 30 --jobs 2 --cells ${C#,} --policy $P
date -u +"planners end %FT%TZ" >> runs/robustness-shipped.times
