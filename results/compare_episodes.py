"""Compare re-run episodes with committed ones (the reproduction checks of the COMMAND.md files).

    python3 results/compare_episodes.py NEW_RUN_FOLDER COMMITTED_RUN_FOLDER [MORE_COMMITTED_FOLDERS...]

For every line of NEW_RUN_FOLDER/episodes.jsonl, finds the committed line of the same
(cell, episode_index) (the first folder that has it wins, as in `pgcem report`) and prints the
keys whose values differ, leaving out the timing fields and the suite's name (the same episode can
be re-run inside another suite that has the cell: same seed, same cell, another name), which it
reports apart; `[]` means the per-episode numbers are reproduced exactly.
"""
import json
import sys

TIMING = {"plan_ms_median", "plan_ms_p99", "ipc_overhead_pct", "wall_s"}
LABELS = {"suite"}


def records(folder):
    with open(folder + "/episodes.jsonl") as f:
        return [json.loads(line) for line in f]


def main(new_folder, committed_folders):
    committed = {}
    for folder in committed_folders:
        for e in records(folder):
            committed.setdefault((e["cell"], e["episode_index"]), e)
    new = records(new_folder)
    missing = [(a["cell"], a["episode_index"]) for a in new if (a["cell"], a["episode_index"]) not in committed]
    if missing:
        sys.exit(f"not in the committed folders: {missing}")
    changed = {k for a in new for k in a if a[k] != committed[(a["cell"], a["episode_index"])].get(k)}
    differing = sorted(changed - TIMING - LABELS)
    labels = sorted(changed & LABELS)
    note = f" (labels that differ: {labels})" if labels else ""
    print(f"{len(new)} episodes, {sum(a['success'] for a in new)} successes; differing keys: {differing}{note}")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
