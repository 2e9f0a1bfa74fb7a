#!/usr/bin/env python3
"""The Sigma-source x eta table of the ablation (issue 20, item 3).

    python3 results/policy/sigma-ablation/table.py ROOT [SOURCE...]

ROOT holds one `pgcem eval` folder per Sigma source (run.sh's OUT_ROOT); SOURCE defaults to every
folder in it. One row per source and eta: episodes, success with the Wilson 95 % interval (both
objects together and per object), and medians of the final position and orientation errors and of
the executed trajectory's task cost (Eq. (19)-(20) summed over the episode; it holds no KL term,
so it compares across eta). Sources share the suite's seeds: each cell's episode k starts from the
same state under every source and eta, so two more tables pair the variants episode by episode,
with the constant source at Table I's eta (REFERENCE: the shipped prior until this ablation) and with the same
source at eta = 0 (no KL term): the episodes only one of the two solves, and the exact two-sided
McNemar (sign) test on them."""
import json, os, statistics, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
from stats import fmt_p, mcnemar_p, rate  # noqa: E402

ETAS = ["eta0", "eta0.01", "eta0.1"]
REFERENCE = ("constant", "eta0.01")


def median(eps, key, scale=1.0):
    return f"{statistics.median(e[key] for e in eps) * scale:.1f}" if eps else "-"


def load(root, sources):
    """{(source, eta): {(object, episode index): episode}} for every cell that has episodes."""
    cells = {}
    for source in sources:
        path = os.path.join(root, source, "episodes.jsonl")
        if not os.path.exists(path):
            continue
        for line in open(path):
            if line.strip():
                e = json.loads(line)
                eta = e["cell"].rsplit("+", 1)[1]
                cells.setdefault((source, eta), {})[(e["object"], e["episode_index"])] = e
    return cells


def main():
    root = sys.argv[1]
    sources = sys.argv[2:] or sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    cells = load(root, sources)
    print("| Sigma source | eta | episodes | success [Wilson 95 %] | prism | cube "
          "| final pos. err. (mm, median) | final ori. err. (deg, median) | total cost (median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    variants = [(s, eta) for s in sources for eta in ETAS if (s, eta) in cells]
    for source, eta in variants:
        cell = list(cells[(source, eta)].values())
        by_obj = {o: [e for e in cell if e["object"] == o] for o in ("prism", "cube")}
        print(f"| {source} | {eta[3:]} | {len(cell)} | {rate(cell)} | {rate(by_obj['prism'])} "
              f"| {rate(by_obj['cube'])} | {median(cell, 'final_pos_err_m', 1e3)} "
              f"| {median(cell, 'final_ori_err_deg')} | {median(cell, 'total_cost')} |")
    paired(cells, variants, lambda v: REFERENCE,
           f"Paired with {REFERENCE[0]} at eta {REFERENCE[1][3:]} (the shipped prior until this ablation, at Table I's eta)")
    paired(cells, variants, lambda v: (v[0], "eta0"),
           "Paired with the same source at eta 0 (what the KL term of Eq. (12) changes)")


def paired(cells, variants, reference_of, title):
    """Episode-by-episode comparison of each variant with its reference variant."""
    rows = [(v, reference_of(v)) for v in variants if reference_of(v) != v and reference_of(v) in cells]
    if not rows:
        return
    print()
    print(f"{title}, on the episodes both ran:")
    print()
    print("| Sigma source | eta | reference | pairs | only the variant succeeds | only the reference succeeds "
          "| McNemar p (exact, two-sided) |")
    print("|---|---|---|---|---|---|---|")
    for (source, eta), ref_key in rows:
        ref = cells[ref_key]
        pairs = [(v, ref[k]) for k, v in cells[(source, eta)].items() if k in ref]
        b = sum(v["success"] and not r["success"] for v, r in pairs)
        c = sum(r["success"] and not v["success"] for v, r in pairs)
        print(f"| {source} | {eta[3:]} | {ref_key[0]}, eta {ref_key[1][3:]} | {len(pairs)} | {b} | {c} "
              f"| {fmt_p(mcnemar_p(b, c))} |")


if __name__ == "__main__":
    main()
