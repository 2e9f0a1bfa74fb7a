#!/usr/bin/env bash
# The scaling study (issue 18, finished in issue 40): every backend layout at D = 1, 2, 4, 8
# and N = 12, 48, 96, 384, then the model fitted to the rows (docs/hosts.md).
# Run on a quiet machine from the repository root: bash results/scaling/run.sh
set -euo pipefail
out=${OUT:-results/scaling}
pgcem=${PGCEM:-target/release/pgcem}
mkdir -p "$out"
cmd="$pgcem scaling --domains 1,2,4,8 --samples 12,48,96,384 --backends in-process,iceoryx2,zenoh --workers 1,2 --threads 1,0 --repeats 7 --out $out"
{
  echo "revision: $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- planner worker protocol || echo '+ (uncommitted changes)')"
  echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(free -g | awk '/Mem:/{print $2}') GiB"
  echo "engine: $($pgcem --version 2>/dev/null || true) MuJoCo $(dpkg-query -W -f '${Version}' libmujoco-dev 2>/dev/null || echo '?') (Debian), no prior"
  echo "started: $(date -u +%FT%TZ)"
  echo "uptime before: $(uptime)"
  echo "command: $cmd"
} > "$out/COMMAND.txt"
$cmd 2>&1 | grep -v "exiting (planner finished)" | tee "$out/scaling.txt"
{
  echo "uptime after:  $(uptime)"
  echo "finished: $(date -u +%FT%TZ)"
  echo "model: $pgcem scaling-model --csv $out/scaling.csv --out $out/model.md --plot $out/scaling.png"
} >> "$out/COMMAND.txt"
$pgcem scaling-model --csv "$out/scaling.csv" --out "$out/model.md" --plot "$out/scaling.png" > /dev/null
