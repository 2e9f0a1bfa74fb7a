#!/bin/bash
# Collects what run.sh wrote under runs/ into this folder and writes the report and table.md.
# Run from anywhere, after run.sh has ended or been stopped with SIGINT (a stopped run records
# `interrupted: true` and resumes where it stopped). PGCEM names the binary for `pgcem report`
# (any engine: the report only reads the episodes).
#   run/            the D = 4 episodes (runs/domain-randomization-shipped)
#   nominal-check/  episode 0 of the two nominal cells, re-run inside this suite
#   nominal/        episodes 1-29 of those cells from results/robustness-shipped/run, only the
#                   suite's name changed, so that `pgcem report` shows the nominal column
set -euo pipefail
cd "$(dirname "$0")/../.."
D=results/domain-randomization-shipped
B=${PGCEM:-target/release/pgcem}
for f in runs/domain-randomization-shipped runs/dr-shipped-nominal-check; do
  # Never replace the committed episodes with nothing (a fresh checkout has no runs/).
  [ -s $f/episodes.jsonl ] || { echo "$0: $f/episodes.jsonl is missing; nothing was changed" >&2; exit 1; }
done
rm -rf $D/run $D/nominal-check $D/nominal
cp -r runs/domain-randomization-shipped $D/run
cp -r runs/dr-shipped-nominal-check $D/nominal-check
mkdir -p $D/nominal
cp $D/nominal-check/suite.json $D/nominal/
python3 - "$D/nominal/episodes.jsonl" <<'EOF'
import json, sys
cells = {"pg-cem:prism:slippery:d1:nominal", "pg-cem:prism:sticky:d1:nominal"}
with open(sys.argv[1], "w") as out:
    for line in open("results/robustness-shipped/run/episodes.jsonl"):
        e = json.loads(line)
        if e["cell"] in cells and e["episode_index"] >= 1:
            relabelled = line.replace('"suite":"robustness"', '"suite":"domain-randomization"', 1)
            assert json.loads(relabelled) == {**e, "suite": "domain-randomization"}
            out.write(relabelled)
EOF
python3 results/compare_episodes.py $D/nominal-check results/robustness-shipped/run
rm -rf /tmp/dr-shipped-report
"$B" report $D/run $D/nominal-check $D/nominal --out /tmp/dr-shipped-report
cp /tmp/dr-shipped-report/domain-randomization/* $D/
P=""
for c in slippery sticky; do
  for r in average cvar worst-case exp-weight; do
    P="$P --pair pg-cem:prism:$c:d4:$r=pg-cem:prism:$c:d1:nominal"
  done
done
python3 results/cells_table.py $D/run $D/nominal-check $D/nominal $P > $D/table.md
cat $D/table.md
