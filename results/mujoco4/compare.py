"""Side by side: the episodes of one suite on two engines, paired by cell and episode seed.

    python3 results/mujoco4/compare.py BASELINE/episodes.jsonl OTHER/episodes.jsonl

Each file may be a suite's `episodes.jsonl` (read while the suite still runs) or `episodes.csv`.
Only (cell, seed) pairs present in both count. Per cell and engine: n, successes with a 95 %
Wilson interval, median final position / orientation error, median of the per-episode plan-step
medians, and how many paired episodes differ in outcome (success).
"""
import csv
import json
import math
import os
import statistics
import sys
from collections import defaultdict


def wilson(k, n, z=1.96):
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z / d * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, c - h), min(1.0, c + h)


def read(path):
    """(cell, seed) -> record, and the engine the records name (or the folder)."""
    if path.endswith(".jsonl"):
        recs = [json.loads(line) for line in open(path) if line.strip()]
    else:
        recs = list(csv.DictReader(open(path)))
        for r in recs:
            r["success"] = r["success"] == "true"
    engines = {r.get("engine") for r in recs if r.get("engine")}
    label = " / ".join(sorted(engines)) if engines else os.path.dirname(path)
    return {(r["cell"], str(r["seed"])): r for r in recs}, label


def main():
    (base, base_label), (other, other_label) = read(sys.argv[1]), read(sys.argv[2])
    cells = defaultdict(list)
    for key in sorted(set(base) & set(other), key=lambda k: (k[0], int(base[k]["episode_index"]))):
        cells[key[0]].append(key)
    print("| cell | engine | n | success (95 % Wilson) | median pos err (m) | median ori err (deg) "
          "| plan step median (ms) | paired outcomes that differ |")
    print("|---|---|---|---|---|---|---|---|")
    for cell, keys in cells.items():
        differ = sum(bool(base[k]["success"]) != bool(other[k]["success"]) for k in keys)
        for label, table in ((base_label, base), (other_label, other)):
            rs = [table[k] for k in keys]
            n = len(rs)
            k = sum(bool(r["success"]) for r in rs)
            lo, hi = wilson(k, n)
            med = lambda f: statistics.median(float(r[f]) for r in rs)
            print(f"| {cell} | {label} | {n} | {k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %) "
                  f"| {med('final_pos_err_m'):.3f} | {med('final_ori_err_deg'):.1f} "
                  f"| {med('plan_ms_median'):.1f} | {differ} |")


if __name__ == "__main__":
    main()
