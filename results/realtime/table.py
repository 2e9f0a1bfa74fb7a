#!/usr/bin/env python3
"""The real-time study's table (results/realtime/): per cell of a `pgcem eval` folder of wall-clock
episodes, the success with its Wilson 95 % interval and the medians over episodes of the
replanning rate, the plan latency p50 and p99, the stale-action and hold fractions; then the
lock-step cells of another folder on the same episode indices, for comparison.

    python3 results/realtime/table.py runs/realtime [--lock-step results/performance-shipped/run]"""
import argparse, json, os, statistics, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from stats import wilson  # noqa: E402


def load(folder):
    cells = {}
    for line in open(os.path.join(folder, "episodes.jsonl")):
        if line.strip():
            e = json.loads(line)
            cells.setdefault(e["cell"], {}).setdefault(e["episode_index"], e)
    return cells


def pct(k, n):
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {100 * k / n:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}]"


def samples(cell):
    """N of a cell named `...+wall-nN[-...]`."""
    tail = cell.split("wall-n")[-1].split("-")[0]
    return int(tail) if tail.isdigit() else 0


def med(xs):
    return statistics.median(xs) if xs else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--lock-step", help="a folder of lock-step episodes of the same suite seed")
    a = ap.parse_args()
    cells = load(a.folder)
    indices = sorted({i for eps in cells.values() for i in eps})
    print("| cell | N | delay (ms) | success | replans/s | latency p50 (ms) | latency p99 (ms) | stale % | hold % |")
    print("|---|---|---|---|---|---|---|---|---|")
    def order(kv):
        rt = [e["realtime"] for e in kv[1].values() if e.get("realtime")]
        return (kv[0].split(":")[0], samples(kv[0]), med([r["plan_delay_ms"] for r in rt]))

    for cell, eps in sorted(cells.items(), key=order):
        es = [eps[i] for i in sorted(eps)]
        rt = [e["realtime"] for e in es if e.get("realtime")]
        n_samples = samples(cell)
        print(f"| `{cell}` | {n_samples or '-'} | {med([r['plan_delay_ms'] for r in rt]):.0f} | "
              f"{pct(sum(e['success'] for e in es), len(es))} | {med([r['replan_hz'] for r in rt]):.1f} | "
              f"{med([r['latency_ms_p50'] for r in rt]):.0f} | {med([r['latency_ms_p99'] for r in rt]):.0f} | "
              f"{med([r['stale_pct'] for r in rt]):.0f} | {med([r['hold_pct'] for r in rt]):.1f} |")
    if a.lock_step:
        ref = load(a.lock_step)
        print()
        print(f"Lock-step, the same {len(indices)} episode indices ({a.lock_step}):")
        print()
        print("| cell | success | plan step median (ms) |")
        print("|---|---|---|")
        for cell, eps in sorted(ref.items()):
            es = [eps[i] for i in indices if i in eps]
            if es and not cell.startswith("policy"):
                print(f"| `{cell}` | {pct(sum(e['success'] for e in es), len(es))} | "
                      f"{med([e['plan_ms_median'] for e in es]):.0f} |")


if __name__ == "__main__":
    main()
