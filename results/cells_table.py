#!/usr/bin/env python3
"""Per-cell success with intervals, and cell-against-cell comparisons, from `pgcem eval` folders.

    python3 results/cells_table.py [TAG=]FOLDER [...] [--pair CELL_A=CELL_B ...] [--by-band]

Reads every FOLDER/episodes.jsonl (a cell's episode seen in two folders counts once, the first
folder winning, as in `pgcem report`). A folder given as TAG=FOLDER names its cells TAG/CELL, so
the same cell run twice (e.g. with two priors, `pgcem eval --policy`) can be compared. Prints, per
cell: episodes, successes with the Wilson 95 % interval, medians of the final errors, the median
share of violating steps and the episodes with any violation (Eq. (20)). `--pair A=B` compares two
cells on the episodes both ran (same index, so the same start state): the episodes only one solves,
the exact two-sided McNemar p, and Newcombe's unpaired 95 % interval of the difference of the two
rates. `--by-band` splits success and violations by how far the episode's target lies outside the
suite's workspace box (the first folder's suite.json), for the constraint suites."""
import argparse, json, os, statistics, sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from stats import fmt_p, mcnemar_p, newcombe_diff, rate  # noqa: E402

# Target distance beyond the box (m): inside, within the 5 cm success tolerance, beyond it.
BANDS = [(-1.0, 0.0, "inside the box"), (0.0, 0.05, "0-5 cm outside"), (0.05, 1.0, "> 5 cm outside")]


def load(folders):
    cells = {}
    for arg in folders:
        tag, _, folder = arg.rpartition("=")
        path = os.path.join(folder, "episodes.jsonl")
        if not os.path.exists(path):
            sys.exit(f"{path} does not exist: give `pgcem eval --out` folders")
        for line in open(path):
            if line.strip():
                e = json.loads(line)
                cell = f"{tag}/{e['cell']}" if tag else e["cell"]
                cells.setdefault(cell, {}).setdefault(e["episode_index"], e)
    return cells


def outside_by(ws, x, y):
    """Signed distance of (x, y) beyond the workspace box (negative inside), as the suite samples it."""
    return max(x - ws["x_max"], ws["x_min"] - x, y - ws["y_max"], ws["y_min"] - y)


def cell_rows(cells):
    print("| cell | episodes | success [Wilson 95 %] | final pos. err. (mm, median) "
          "| final ori. err. (deg, median) | violating steps (%, median) | episodes with a violation |")
    print("|---|---|---|---|---|---|---|")
    for cell, by_index in cells.items():
        eps = list(by_index.values())
        viol = sum(e["violation_pct"] > 0 for e in eps)
        print(f"| {cell} | {len(eps)} | {rate(eps)} "
              f"| {statistics.median(e['final_pos_err_m'] for e in eps) * 1e3:.1f} "
              f"| {statistics.median(e['final_ori_err_deg'] for e in eps):.1f} "
              f"| {statistics.median(e['violation_pct'] for e in eps):.1f} | {viol}/{len(eps)} |")


def pair_rows(cells, pairs):
    print()
    print("| A | B | pairs | A rate | B rate | only A succeeds | only B succeeds | McNemar p (exact) "
          "| A - B, Newcombe 95 % (unpaired) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for a, b in pairs:
        for c in (a, b):
            if c not in cells:
                sys.exit(f"no cell {c!r}; the cells are: {', '.join(cells)}")
        both = [(cells[a][i], cells[b][i]) for i in cells[a] if i in cells[b]]
        ka, kb, n = sum(x["success"] for x, _ in both), sum(y["success"] for _, y in both), len(both)
        only_a = sum(x["success"] and not y["success"] for x, y in both)
        only_b = sum(y["success"] and not x["success"] for x, y in both)
        lo, hi = newcombe_diff(ka, n, kb, n)
        print(f"| {a} | {b} | {n} | {ka / n:.0%} | {kb / n:.0%} | {only_a} | {only_b} "
              f"| {fmt_p(mcnemar_p(only_a, only_b))} | {ka / n - kb / n:+.1%} [{lo:+.1%}, {hi:+.1%}] |")


def band_rows(cells, ws):
    print()
    print("| cell | target | episodes | success [Wilson 95 %] | episodes with a violation "
          "| violating steps (%, median) |")
    print("|---|---|---|---|---|---|")
    for cell, by_index in cells.items():
        for lo, hi, name in BANDS:
            eps = [e for e in by_index.values() if lo < outside_by(ws, *e["target_pose"][:2]) <= hi]
            if eps:
                viol = sum(e["violation_pct"] > 0 for e in eps)
                print(f"| {cell} | {name} | {len(eps)} | {rate(eps)} | {viol}/{len(eps)} "
                      f"| {statistics.median(e['violation_pct'] for e in eps):.1f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--pair", action="append", default=[], metavar="CELL_A=CELL_B")
    ap.add_argument("--by-band", action="store_true")
    args = ap.parse_args()
    cells = load(args.folders)
    cell_rows(cells)
    if args.pair:
        pair_rows(cells, [tuple(p.split("=", 1)) for p in args.pair])
    if args.by_band:
        ws = json.load(open(os.path.join(args.folders[0].rpartition("=")[2], "suite.json")))["workspace"]
        if ws is None:
            sys.exit("--by-band needs a suite with a [workspace]")
        band_rows(cells, ws)


if __name__ == "__main__":
    main()
