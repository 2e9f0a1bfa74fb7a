#!/usr/bin/env bash
# The no-steer heteroscedastic prior: fit, calibrate, shift, then its PG-CEM check on the ablation.
set -euo pipefail
cd /work/main
B=./target/release/pgcem
mkdir -p runs/bc-nosteer-logstd
date -u +"%FT%TZ fit"
nice -n 5 $B bc --config results/policy/bc-v3-nosteer-logstd/config.toml --out runs/bc-nosteer-logstd/logstd-s2.safetensors
date -u +"%FT%TZ calibration episode"
nice -n 5 $B episode --controller pg-cem --risk nominal --seed 4 --policy runs/bc-nosteer-logstd/logstd-s2.safetensors --out runs/bc-nosteer-logstd/pgcem-seed4
python3 deploy/read_mcap.py runs/bc-nosteer-logstd/pgcem-seed4/plan.mcap --topic /plan/step 2>/dev/null | python3 results/policy/bc-v3-logstd-shifted/calibrate.py | tee runs/bc-nosteer-logstd/calibration.txt
c=$(awk '/shift c/ {print $4}' runs/bc-nosteer-logstd/calibration.txt)
python3 results/policy/bc-v3-logstd-shifted/make.py runs/bc-nosteer-logstd/logstd-s2.safetensors runs/bc-nosteer-logstd/logstd-s2-shifted.safetensors "$c"
date -u +"%FT%TZ performance suite, policy alone"
$B eval --suite configs/suites/performance.toml --out runs/bc-nosteer-logstd/perf-100 --episodes 100 --jobs 1 --cells policy:prism:nominal:d1:nominal --policy runs/bc-nosteer-logstd/logstd-s2-shifted.safetensors
date -u +"%FT%TZ ablation episodes"
pkill -f "runs/continue.sh" || true
pkill -f "sigma-ablation/run.sh" || true
pkill -f "bin-m4/pgcem eval" || true
sleep 2
cd /work/wt-ablation
mkdir -p results/policy/bc-v3-nosteer-logstd
cp /work/main/runs/bc-nosteer-logstd/logstd-s2-shifted.safetensors results/policy/bc-v3-nosteer-logstd/
PGCEM_PHYSICS=euler-bias bin-m4/pgcem eval --suite configs/suites/sigma-ablation.toml --out runs/sigma-ablation-m4/nosteer-logstd-shifted \
  --policy results/policy/bc-v3-nosteer-logstd/logstd-s2-shifted.safetensors --episodes 15 --jobs 2 \
  --cells "pg-cem:prism:nominal:d1:nominal+eta0.01,pg-cem:cube:nominal:d1:nominal+eta0.01"
date -u +"%FT%TZ done"
