#!/usr/bin/env bash
# A Zenoh run across two network namespaces joined by a veth link (two "hosts" with their own
# interfaces and addresses on one machine; needs root and iproute2): the planner in pgcem-a
# (10.77.0.1), D = 2 workers in pgcem-b (10.77.0.2). Runs the same PG-CEM episode (seed 11, 1 s)
# in process, across the link, and across the link limited to 1 Gbit/s (tc tbf), and prints total
# cost, the transport's share of the plan steps and the plan-step median of each.
#   sudo bash results/bench/zenoh-netns.sh | tee results/bench/zenoh-netns.txt
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${PGCEM_BIN_DIR:-target/release}
tmp=$(mktemp -d)
cleanup() { ip netns del pgcem-a 2>/dev/null || true; ip netns del pgcem-b 2>/dev/null || true; rm -rf "$tmp"; }
trap cleanup EXIT
cleanup
ip netns add pgcem-a; ip netns add pgcem-b
ip link add pgcem-va type veth peer name pgcem-vb
ip link set pgcem-va netns pgcem-a; ip link set pgcem-vb netns pgcem-b
ip -n pgcem-a addr add 10.77.0.1/24 dev pgcem-va; ip -n pgcem-b addr add 10.77.0.2/24 dev pgcem-vb
for ns in a b; do ip -n "pgcem-$ns" link set "pgcem-v$ns" up; ip -n "pgcem-$ns" link set lo up; done
episode=(--domains 2 --controller pg-cem --risk average --seed 11 --duration 1)
report() { python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(f'{sys.argv[2]:<34} total cost {s[\"total_cost\"]!r:<20} transport {s[\"ipc_overhead_pct\"]:.2f} % of the plan step, plan step median {s[\"plan_ms_median\"]:.1f} ms')" "$1/summary.json" "$2"; }
across() {  # $1: run id, $2: output folder
    for d in 0 1; do
        ip netns exec pgcem-b "$bin/pgcem-worker" --transport zenoh --connect tcp/10.77.0.1:7447 \
            --run-id "$1" --domain "$d" --threads 1 2>/dev/null &
    done
    ip netns exec pgcem-a "$bin/pgcem" episode --backend zenoh --listen tcp/10.77.0.1:7447 --run-id "$1" \
        "${episode[@]}" --out "$2" >/dev/null 2>&1
    wait
}
echo "# git $(git rev-parse --short HEAD), $(date -u +%FT%TZ), uptime: $(uptime)"
"$bin/pgcem" episode --backend in-process "${episode[@]}" --out "$tmp/local" >/dev/null 2>&1
report "$tmp/local" "in process"
across netns-veth "$tmp/veth"
report "$tmp/veth" "zenoh, two namespaces, veth"
for ns in a b; do ip netns exec "pgcem-$ns" tc qdisc add dev "pgcem-v$ns" root tbf rate 1gbit burst 128kb latency 50ms; done
across netns-1gbit "$tmp/gbit"
report "$tmp/gbit" "zenoh, two namespaces, 1 Gbit/s"
