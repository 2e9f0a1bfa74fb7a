#!/bin/bash
# The real-time study (issue 40, part 4): configs/suites/realtime.toml, eleven wall-clock cells
# at 30 episodes, one episode at a time (a wall-clock episode's result depends on the
# machine's load: nothing else may run meanwhile). The ten planner cells ran first; the policy
# cell was added to the suite afterwards and the same command run again (the runner skips
# finished episodes).
# PGCEM names the binary: a MuJoCo 4 build (`cargo build --release --workspace --bins --features
# pgcem-worker/mujoco4`); the sourced file refuses a binary of another engine.
source "$(dirname "$0")/../mujoco4-eval-env.sh"
uptime | tee -a runs/realtime.times
date -u +"start %FT%TZ" >> runs/realtime.times
$B eval --suite configs/suites/realtime.toml --out runs/realtime --episodes 30 --jobs 1 \
  --policy assets/policy/push_prism.safetensors
date -u +"end %FT%TZ" >> runs/realtime.times
uptime | tee -a runs/realtime.times
