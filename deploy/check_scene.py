#!/usr/bin/env python3
"""Check the 3D scene of an episode log: every plan step's `/scene/entities`
(`foxglove.SceneUpdate`) must hold every geom of the model, each with finite poses,
plus the planned object path.

    python3 deploy/check_scene.py RUN/plan.mcap [--geoms N]

Exits non-zero with one line per problem. Needs the Python mcap package (pip install mcap).
"""
import argparse
import math
import sys

from read_mcap import messages


def finite_pose(pose):
    p, q = pose["position"], pose["orientation"]
    return all(math.isfinite(v) for v in (p["x"], p["y"], p["z"], q["x"], q["y"], q["z"], q["w"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap")
    ap.add_argument("--geoms", type=int, help="expected number of geom entities (default: those of the first message)")
    args = ap.parse_args()
    steps = [m for t, _, m in messages(args.mcap) if t == "/plan/step"]
    scenes = [m for t, _, m in messages(args.mcap) if t == "/scene/entities"]
    problems = []
    if not scenes:
        sys.exit(f"{args.mcap}: no /scene/entities messages")
    if len(scenes) != len(steps):
        problems.append(f"{len(scenes)} scene messages for {len(steps)} plan steps")
    first_ids = [e["id"] for e in scenes[0]["entities"] if e["id"] != "planned_object_path"]
    expected = args.geoms if args.geoms is not None else len(first_ids)
    for k, scene in enumerate(scenes):
        geoms = [e for e in scene["entities"] if e["id"] != "planned_object_path"]
        if [e["id"] for e in geoms] != first_ids or len(geoms) != expected:
            problems.append(f"message {k}: {len(geoms)} geom entities, expected {expected}")
        for e in geoms:
            prims = e["cubes"] + e["spheres"] + e["cylinders"]
            if not prims:
                problems.append(f"message {k}: geom {e['id']} has no primitive")
            if not all(finite_pose(p["pose"]) for p in prims):
                problems.append(f"message {k}: geom {e['id']} has a non-finite pose")
        if not any(e["id"] == "planned_object_path" for e in scene["entities"]):
            problems.append(f"message {k}: no planned_object_path")
    for p in problems[:20]:
        print(p)
    if problems:
        sys.exit(f"{args.mcap}: {len(problems)} problem(s)")
    print(f"{args.mcap}: {len(scenes)} scene messages, {expected} geoms each, all poses finite")


if __name__ == "__main__":
    main()
