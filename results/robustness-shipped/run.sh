#!/bin/bash
# Fig. 5 with the shipped prior: policy cells at 100, then the ten planner cells at 30.
# Run from anywhere; it works in the repository root. Resumes: finished episodes are skipped.
cd "$(dirname "$0")/../.."
export PGCEM_PHYSICS=euler-bias
B=/work/bin-m4-35807a6/pgcem
P=assets/policy/push_prism.safetensors
S=configs/suites/robustness.toml
date -u +"policy start %FT%TZ" >> runs/robustness-shipped.times
$B eval --suite $S --out runs/robustness-shipped --episodes 100 --jobs 2 --cells policy:prism:light:d1:nominal,policy:prism:heavy:d1:nominal,policy:prism:slippery:d1:nominal,policy:prism:sticky:d1:nominal,policy:prism:light-slippery:d1:nominal --policy $P
date -u +"planners start %FT%TZ" >> runs/robustness-shipped.times
C=""
for c in light heavy slippery sticky light-slippery; do C="$C,cem:prism:$c:d1:nominal,pg-cem:prism:$c:d1:nominal"; done
$B eval --suite $S --out runs/robustness-shipped --episodes 30 --jobs 2 --cells ${C#,} --policy $P
date -u +"planners end %FT%TZ" >> runs/robustness-shipped.times
