#!/usr/bin/env bash
# MuJoCo 2.2.2 against MuJoCo 4.1, side by side in one run, on the same model, start state and
# controls (docs/mujoco4.md). Builds pgcem on both engines, then, REPEATS times, interleaved:
#   * `pgcem bench-rollout` of each: raw mj_step (1 thread, all threads), the rollout engine without
#     and with the policy prior (costs included) - on 2.2.2 (euler-bias), on 4.1 with the same
#     physics (euler-bias: like for like) and with Playground's (implicitfast-gravcomp);
#   * MuJoCo 4.1's Python `rollout` module on the same compiled model and start state
#     (results/bench/rollout_peer.py; 1 thread and all threads), and, for implicitfast-gravcomp,
#     the same module replaying the plan step's own physics steps (`--replay`: the torques pgcem
#     applied; it must end in pgcem's final states bit for bit).
# Prints medians and the ratios; the plan step is D = 1, N x T control steps with the prior and
# costs (N = 96, T = 25: 9,600 physics steps) against the Python rollout of the same steps.
#
#   bash results/bench/engines.sh | tee results/bench/engines.txt      (on a quiet machine)
#   REPEATS=1 N=4 HORIZON=2 bash results/bench/engines.sh              (a quick check that it runs)
# Also: THREADS (default: nproc), KEEP=DIR (keep the raw JSON of every run there; several such
# folders pooled: python3 results/bench/paired_ci.py DIR...).
set -euo pipefail
cd "$(dirname "$0")/../.."
repeats="${REPEATS:-7}"
n="${N:-96}"
horizon="${HORIZON:-25}"
threads="${THREADS:-$(nproc)}"
steps=$((horizon * 4))

bash deploy/setup.sh --mujoco4
py="${PGCEM_MUJOCO4_VENV:-$PWD/.venv-mujoco4}/bin/python"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

echo "building pgcem on MuJoCo 2.2.2 and on MuJoCo 4.1 ..." >&2
cargo build --release --workspace --bins -q
cp target/release/pgcem "$tmp/pgcem-2"
cargo build --release --workspace --bins -q --features pgcem-worker/mujoco4
cp target/release/pgcem "$tmp/pgcem-4"
"$tmp/pgcem-2" --version >&2
"$tmp/pgcem-4" --version >&2
# Leave the default engine's binaries in target/release (only relinked).
cargo build --release --workspace --bins -q

# The shared start state: the scripted pushing state, simulated once on MuJoCo 2.2.2.
"$tmp/pgcem-2" bench-rollout --json --n 1 --horizon 1 --repeats 1 --export "$tmp/x0" >/dev/null

configs=("2.2.2:pgcem-2:euler-bias" "4.1:pgcem-4:euler-bias" "4.1:pgcem-4:implicitfast-gravcomp")
for r in $(seq 1 "$repeats"); do
  echo "repeat $r/$repeats" >&2
  for c in "${configs[@]}"; do
    IFS=: read -r engine bin physics <<<"$c"
    label="$engine-$physics"
    PGCEM_PHYSICS="$physics" "$tmp/$bin" bench-rollout --json --n "$n" --horizon "$horizon" \
      --threads "$threads" --repeats 1 --state "$tmp/x0/state.json" --export "$tmp/$label" \
      >>"$tmp/$label.pgcem.jsonl"
    if [ "$engine" = 4.1 ]; then
      "$py" results/bench/rollout_peer.py "$tmp/$label" --n "$n" --steps "$steps" \
        --threads "1,$threads" --repeats 1 >>"$tmp/$label.peer.jsonl"
      # The plan step's own physics steps (same trajectories), where the peer can replay them.
      if [ "$physics" = implicitfast-gravcomp ]; then
        "$py" results/bench/rollout_peer.py "$tmp/$label" --replay --threads "$threads" --repeats 1 \
          >>"$tmp/$label.replay.jsonl"
      fi
    fi
  done
done
[ -n "${KEEP:-}" ] && mkdir -p "$KEEP" && cp "$tmp"/*.jsonl "$KEEP"/

python3 - "$tmp" "$threads" "$n" "$horizon" "$repeats" <<'EOF'
import json, statistics, sys
from pathlib import Path
tmp, threads, n, horizon, repeats = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
steps = n * horizon * 4
med = lambda rows, f: statistics.median(f(r) for r in rows)
load = lambda p: [json.loads(l) for l in p.read_text().splitlines() if l.strip()]
res = {}
for label in ["2.2.2-euler-bias", "4.1-euler-bias", "4.1-implicitfast-gravcomp"]:
    rows = load(tmp / f"{label}.pgcem.jsonl")
    r = {
        "engine": rows[0]["engine"],
        "raw1": med(rows, lambda x: x["raw_steps_per_s_1thread"]),
        "rawn": med(rows, lambda x: x["raw_steps_per_s_all_cores"]),
        "eng": med(rows, lambda x: x["engine_steps_per_s"]),
        "engp": med(rows, lambda x: x["engine_with_policy_steps_per_s"]),
        # the with-prior batch's own physics replayed in pgcem, and the paired ratio
        "phys": med(rows, lambda x: x["policy_physics_steps_per_s"]),
        "own": med(rows, lambda x: x["ratio_with_policy_to_its_physics"]),
    }
    peer = tmp / f"{label}.peer.jsonl"
    if peer.exists():
        prow = load(peer)
        r["peer_engine"] = prow[0]["engine"]
        r["py1"] = med(prow, lambda x: x["threads"]["1"]["steps_per_s"])
        r["pyn"] = med(prow, lambda x: x["threads"][threads]["steps_per_s"])
    # The plan step's peer: the replay of its own physics steps where there is one (the same
    # trajectories, checked bit for bit), else the raw benchmark's constant controls.
    replay = tmp / f"{label}.replay.jsonl"
    if replay.exists():
        prow = load(replay)
        r["same_states"] = all(x["same_final_states"] for x in prow)
    if peer.exists():
        r["peer_kind"] = "replay" if replay.exists() else "constant"
        r["py_ms"] = med(prow, lambda x: x["threads"][threads]["batch_ms"])
        # The same repeat's two runs are seconds apart: their ratio shares the machine's state.
        r["paired"] = sorted(
            steps / x["engine_with_policy_steps_per_s"] * 1e3 / y["threads"][threads]["batch_ms"]
            for x, y in zip(rows, prow)
        )
    res[label] = r

print(f"MuJoCo engines, same model / start state / controls: N={n}, T={horizon} ({steps} physics steps "
      f"per batch), {threads} threads, median of {repeats} interleaved repeats")
print(f"{'':28} {'raw 1 thr':>11} {'raw all':>11} {'pgcem':>11} {'pgcem+prior':>12} {'py 1 thr':>11} {'py all':>11}  steps/s")
for label, r in res.items():
    py = f"{r['py1']:>11.0f} {r['pyn']:>11.0f}" if "py1" in r else f"{'-':>11} {'-':>11}"
    print(f"{label:28} {r['raw1']:>11.0f} {r['rawn']:>11.0f} {r['eng']:>11.0f} {r['engp']:>12.0f} {py}")
a, b, g = res["2.2.2-euler-bias"], res["4.1-euler-bias"], res["4.1-implicitfast-gravcomp"]
print("\nratios")
print(f"  raw 4.1 / 2.2.2, euler-bias (like for like)     1 thread {b['raw1'] / a['raw1']:.2f}   all threads {b['rawn'] / a['rawn']:.2f}")
print(f"  raw 4.1 implicitfast-gravcomp / 2.2.2 euler-bias 1 thread {g['raw1'] / a['raw1']:.2f}   all threads {g['rawn'] / a['rawn']:.2f}")
for label, r in res.items():
    print(f"  pgcem engine / raw, {label:26} {r['eng'] / r['rawn']:.3f}   with the prior {r['engp'] / r['rawn']:.3f}")
for label in ["4.1-euler-bias", "4.1-implicitfast-gravcomp"]:
    r = res[label]
    print(f"  {label}: raw mj_step / Python rollout (same constant controls), 1 thread {r['raw1'] / r['py1']:.2f}; "
          f"all threads {r['rawn'] / r['pyn']:.2f}")
print(f"\nplan step, D = 1 ({steps} physics steps, prior and costs included) against its own physics steps alone")
print("  (the actions it applied, replayed in pgcem through the control step: no prior, observations or costs)")
for label, r in res.items():
    print(f"  {label:28} plan step {steps / r['engp'] * 1e3:8.2f} ms   its physics {steps / r['phys'] * 1e3:8.2f} ms"
          f"   paired speed ratio plan / physics {r['own']:.3f}")
print(f"\nplan step, D = 1 ({steps} physics steps, prior and costs included) against the Python rollout, {threads} threads")
print("  (replay: the peer runs the plan step's own physics steps, the torques pgcem applied, and must end in")
print("   the same states bit for bit; constant: the raw benchmark's controls, other trajectories - the")
print("   rollout module cannot replay the environment's per-step bias compensation of euler-bias)")
for label, r in res.items():
    ms = steps / r["engp"] * 1e3
    line = f"  {label:28} pgcem {ms:8.2f} ms"
    if "py_ms" in r:
        kind = r["peer_kind"]
        if kind == "replay":
            kind += ", same final states" if r["same_states"] else ", FINAL STATES DIFFER"
        line += f"   Python rollout ({kind}) {r['py_ms']:8.2f} ms   ratio pgcem / Python {ms / r['py_ms']:.2f}"
        p = r["paired"]
        line += f"\n  {'':28} per repeat (paired): median ratio {statistics.median(p):.2f}, range {p[0]:.2f}-{p[-1]:.2f}"
    print(line)
print(f"\n{a['engine']} | {b['engine']} | {g['engine']} | peer: {b.get('peer_engine')}")
EOF
# The paired ratio against the replaying peer with its interval (pool several KEEP folders the same way).
python3 results/bench/paired_ci.py "$tmp"
