"""The plan step against MuJoCo 4.1's Python `rollout` replaying its own physics steps, per repeat.

Reads the JSON lines `results/bench/engines.sh` keeps (KEEP=DIR) from one or more folders, pools
the repeats, and prints for each physics with a replay the paired ratio (pgcem's plan step time over
the peer's time for the same 9,600 steps, the same repeat): its median, a distribution-free 95 %
interval of the median (order statistics of the binomial), and how many repeats pgcem was faster.

  python3 results/bench/paired_ci.py results/bench/engines-raw/d0a3c61-run1 results/bench/engines-raw/d0a3c61-run2
"""
import json
import statistics
import sys
from math import comb
from pathlib import Path


def load(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def median_interval(values, level=0.95):
    """The widest order statistics (s[k], s[n-1-k]) that cover the median with >= level."""
    s, n = sorted(values), len(values)
    k = None
    for j in range(n // 2):
        if sum(comb(n, i) for i in range(j + 1)) / 2**n > (1 - level) / 2:
            break
        k = j
    return (s[k], s[n - 1 - k]) if k is not None else (s[0], s[-1])


def main():
    dirs = [Path(d) for d in sys.argv[1:]] or sys.exit(__doc__)
    # The only physics the rollout module can replay (see engines.sh).
    label = "4.1-implicitfast-gravcomp"
    ratios, same = [], True
    for d in dirs:
        rows, replay = load(d / f"{label}.pgcem.jsonl"), load(d / f"{label}.replay.jsonl")
        threads = next(iter(replay[0]["threads"]))
        for x, y in zip(rows, replay):
            steps = y["n"] * y["steps"]
            ratios.append(steps / x["engine_with_policy_steps_per_s"] * 1e3 / y["threads"][threads]["batch_ms"])
            same &= y["same_final_states"]
    lo, hi = median_interval(ratios)
    faster = sum(r < 1 for r in ratios)
    print(f"{label}: plan step / Python rollout of the same steps, paired, n = {len(ratios)} repeats: "
          f"median {statistics.median(ratios):.3f} [95 % {lo:.3f}-{hi:.3f}], pgcem faster in {faster}; "
          f"same final states in every repeat: {same}")

if __name__ == "__main__":
    main()
