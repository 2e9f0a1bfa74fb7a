"""Side by side: the episodes of one suite on two engines, paired by cell and episode seed.

    python3 results/mujoco4/compare.py BASELINE/episodes.csv OTHER/episodes.csv

Only seeds present in both files count. Per cell: n, successes with a 95 % Wilson interval,
median final position / orientation error, median of the per-episode plan-step medians, and the
number of episodes whose outcome (success) differs.
"""
import csv
import math
import statistics
import sys
from collections import defaultdict


def wilson(k, n, z=1.96):
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z / d * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, c - h), min(1.0, c + h))


def engine_of(csv_path):
    """The engine line of the folder's VERSION file (`pgcem --version`), else the folder."""
    import os
    folder = os.path.dirname(csv_path)
    try:
        text = open(os.path.join(folder, "VERSION")).read().strip()
        return text.split(", ", 1)[-1]
    except OSError:
        return folder


def rows(path):
    out = {}
    for r in csv.DictReader(open(path)):
        out[(r["cell"], r["seed"])] = r
    return out


def main():
    base, other = rows(sys.argv[1]), rows(sys.argv[2])
    engines = [engine_of(sys.argv[1]), engine_of(sys.argv[2])]
    cells = defaultdict(list)
    for key in sorted(set(base) & set(other), key=lambda k: (k[0], int(base[k]["episode_index"]))):
        cells[key[0]].append(key)
    print("| cell | engine | n | success (95 % Wilson) | median pos err (m) | median ori err (deg) | plan step median (ms) | outcome differs |")
    print("|---|---|---|---|---|---|---|---|")
    for cell, keys in cells.items():
        differ = sum(base[k]["success"] != other[k]["success"] for k in keys)
        for name, table in zip(engines, (base, other)):
            rs = [table[k] for k in keys]
            n = len(rs)
            k = sum(r["success"] == "true" for r in rs)
            lo, hi = wilson(k, n)
            med = lambda f: statistics.median(float(r[f]) for r in rs)
            print(f"| {cell} | {name} | {n} | {k}/{n} ({100*lo:.0f}-{100*hi:.0f} %) | {med('final_pos_err_m'):.3f} "
                  f"| {med('final_ori_err_deg'):.1f} | {med('plan_ms_median'):.1f} | {differ} |")


if __name__ == "__main__":
    main()
