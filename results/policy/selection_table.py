#!/usr/bin/env python3
"""Markdown table of prior-selection runs: `python3 results/policy/selection_table.py NAME=FOLDER...`.

Each FOLDER is a `pgcem eval --suite configs/suites/prior-selection.toml` output; the table gives
successes, the Wilson 95 % interval and the success rate by the rotation the episode asks for
(target yaw - initial yaw, which the task draws from U[0, 45 deg])."""
import json, math, os, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from stats import wilson  # noqa: E402


def main():
    print("| candidate | successes | rate [Wilson 95 %] | rotation 0-15 deg | 15-30 deg | 30-45 deg |")
    print("|---|---|---|---|---|---|")
    for arg in sys.argv[1:]:
        name, folder = arg.split("=", 1)
        eps = [json.loads(l) for l in open(f"{folder}/episodes.jsonl")]
        k, n = sum(e["success"] for e in eps), len(eps)
        lo, hi = wilson(k, n)
        bins = [[0, 0] for _ in range(3)]
        for e in eps:
            b = min(int(math.degrees(e["target_pose"][2] - e["initial_pose"][2]) // 15), 2)
            bins[b][0] += e["success"]
            bins[b][1] += 1
        cols = " | ".join(f"{s / t:.0%} ({t})" for s, t in bins)
        print(f"| {name} | {k} / {n} | {k / n:.1%} [{lo:.1%}-{hi:.1%}] | {cols} |")


if __name__ == "__main__":
    main()
