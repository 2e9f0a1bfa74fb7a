# Sourced by the results/*/run.sh scripts whose episodes ran on MuJoCo 4.1: goes to the repository
# root, selects the euler-bias physics, sets B to the binary named by PGCEM (default
# target/release/pgcem) and refuses a binary built for any other engine.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export PGCEM_PHYSICS=euler-bias
B=${PGCEM:-target/release/pgcem}
"$B" --version | grep -q "MuJoCo 4.1" || { echo "$0: $B is not a MuJoCo 4.1 build; set PGCEM" >&2; exit 1; }
mkdir -p runs
