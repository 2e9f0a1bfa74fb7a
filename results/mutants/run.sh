#!/usr/bin/env bash
# Mutation testing (cargo-mutants) of the equation code at the checked-out revision, so the
# claim in docs/testing.md can be checked again after any change of these files:
#
#   bash results/mutants/run.sh [PART...]     PART: planner | rollout-cost | policy (default: all three)
#   PGCEM_MUTANTS_RE=REGEX bash results/mutants/run.sh PART
#                 only the mutants whose names match REGEX (cargo-mutants --re), into
#                 PART-rerun.txt: to check that new tests kill the mutants a full run missed
#   PGCEM_MUTANTS_RESUME=1 bash results/mutants/run.sh PART
#                 goes on from results/mutants/PART.txt: its caught and unviable mutants in
#                 files whose code (all but the trailing unit-test module) is unchanged since the
#                 revision it names are carried over; its missed, timed-out and untested ones,
#                 and every mutant of a changed file, are tested (again), into PART.txt
#
#   planner       planner/src/scoring.rs, risk.rs, controller/gaussian.rs, controller/sampling.rs
#                 (Eq. 14 scoring and elites, Eqs. 15-18 risk, the sampling distribution, the
#                 CEM / PG-CEM loop), tested by the planner crate's unit tests, toy problems and
#                 scoring limits
#   rollout-cost  worker/src/rollout.rs, worker/src/task/pose.rs, worker/src/task/push/cost.rs,
#                 worker/src/task/pusht/cost.rs, worker/src/value/mod.rs (Eqs. 12, 13, 19, 20, the
#                 rollout's accumulation, both shipped tasks' costs and the learned terminal
#                 value's phi(x_T)), tested by the worker's unit tests (each task's own tests
#                 among them) and physics tests
#   policy        worker/src/policy/*.rs (the prior: the MLP layers, the Gaussian head's mu_pi and
#                 Sigma_pi^-1, observation features, the safetensors loader), tested by the
#                 worker's unit tests, the shipped-prior and loader property tests and policy_layer
#
# Each part mutates a spare git worktree of HEAD (your checkout is left alone; HEAD must hold
# the files to test, so commit first), with a copy of target/release so that only the
# workspace's own crates rebuild (incrementally). It writes results/mutants/PART.txt: the
# revision, the command, start and end time with `uptime`, the counts, and every mutant with
# its outcome (caught / missed / timeout / unviable), then removes the worktree. Stopped early
# (Ctrl-C, SIGTERM), a part still writes its file, marked INCOMPLETE, with the mutants it did
# not reach. Needs cargo-mutants (cargo install cargo-mutants --locked; 27.1.0 was used) and the
# default engine (bash deploy/setup.sh). On a quiet 2-core machine a mutant takes about 14 s
# (an incremental release build and the tests): the planner part (238 mutants) about an hour.
set -euo pipefail
cd "$(dirname "$0")/../.."
repo=$(pwd)
command -v cargo-mutants >/dev/null || { echo "run.sh: cargo-mutants not found (cargo install cargo-mutants --locked)" >&2; exit 1; }
parts=("$@")
[ ${#parts[@]} -gt 0 ] || parts=(planner rollout-cost policy)
for part in "${parts[@]}"; do
  case "$part" in
    planner|rollout-cost|policy) ;;
    *) echo "run.sh: unknown part '$part' (planner, rollout-cost, policy)" >&2; exit 64 ;;
  esac
done

stopped=0
trap 'stopped=1' INT TERM

# The lines of FILE at REV before its trailing unit-test module (`#[cfg(test)]` then `mod tests`).
code_outside_tests() {
  git show "$1:$2" 2>/dev/null | awk '/^#\[cfg\(test\)\]$/ {held=$0; next}
    held != "" && /^mod tests/ {exit} held != "" {print held; held=""} {print}'
}

run_part() {
  local part=$1 files=() tests=()
  case "$part" in
    planner)
      files=(planner/src/scoring.rs planner/src/risk.rs planner/src/controller/gaussian.rs
             planner/src/controller/sampling.rs)
      tests=(--lib --test toy_problems --test scoring_limits --test gaussian --test sampling_controller) ;;
    rollout-cost)
      files=(worker/src/rollout.rs worker/src/task/pose.rs worker/src/task/push/cost.rs
             worker/src/task/pusht/cost.rs worker/src/value/mod.rs)
      tests=(--lib --test physics) ;;
    policy)
      files=(worker/src/policy/*.rs)
      tests=(--lib --test shipped_policy --test loader_props --test policy_layer) ;;
  esac
  local dirty
  dirty=$(git status --porcelain -- "${files[@]}")
  if [ -n "$dirty" ]; then
    echo "run.sh: $part: uncommitted changes in ${files[*]}; commit them first (the run mutates HEAD)" >&2
    return 1
  fi
  local tree out rev
  tree=$(mktemp -d "${TMPDIR:-/tmp}/pgcem-mutants-$part.XXXXXX")
  out="$tree.out"
  git worktree add --detach --quiet "$tree" HEAD
  rev=$(git -C "$tree" rev-parse --short HEAD)
  if [ -d target/release ]; then
    mkdir -p "$tree/target"
    cp -a target/release "$tree/target/"
  fi
  local args=(--in-place --no-shuffle --baseline skip --profile release --timeout 300 --build-timeout 900)
  for f in "${files[@]}"; do args+=(-f "$f"); done
  for t in "${tests[@]}"; do args+=(--cargo-arg="$t"); done
  local file="results/mutants/$part.txt"
  if [ -n "${PGCEM_MUTANTS_RE:-}" ]; then
    args+=(--re "$PGCEM_MUTANTS_RE")
    file="results/mutants/$part-rerun.txt"
  fi
  local started load0 listed carried_caught carried_unviable files_rev first_started
  started=$(date -u +'%Y-%m-%d %H:%M UTC'); load0=$(uptime)
  files_rev=$(git -C "$tree" log -1 --format=%h -- "${files[@]}")
  first_started=$started
  listed=$(mktemp); carried_caught=$(mktemp); carried_unviable=$(mktemp)
  (cd "$tree" && cargo mutants --list "${args[@]}" 2>/dev/null) > "$listed"
  if [ -n "${PGCEM_MUTANTS_RESUME:-}" ] && [ -f "$file" ]; then
    local prev_rev changed
    prev_rev=$(sed -n 's/^# revision \([0-9a-f]*\);.*$/\1/p' "$file")
    if ! git cat-file -e "$prev_rev^{commit}" 2>/dev/null; then
      echo "run.sh: $part: cannot resume: $file names no revision of this repository ($prev_rev)" >&2
      git worktree remove --force "$tree" || true
      return 1
    fi
    # Outcomes carry over only for files whose code did not change since that revision: a file
    # whose only change is in its trailing `#[cfg(test)] mod tests` (which cargo-mutants does not
    # mutate) keeps its mutants, their lines and their code, and more tests catch no fewer.
    changed=$(for f in $(git diff --name-only "$prev_rev" HEAD -- "${files[@]}"); do
      cmp -s <(code_outside_tests "$prev_rev" "$f") <(code_outside_tests HEAD "$f") || echo "$f"
    done)
    local section
    for section in caught unviable; do
      awk -v want="# $section:" '/^# [a-z ]+:$/ {s=$0; next} /^#/ {s=""; next} s==want' "$file" |
        while IFS= read -r mutant; do
          grep -qxF "${mutant%%:*}" <<< "$changed" || printf '%s\n' "$mutant"
        done > "$out.$section"
    done
    mv "$out.caught" "$carried_caught"; mv "$out.unviable" "$carried_unviable"
    first_started=$(sed -n 's/^# first run started \(.*\)$/\1/p; s/^# started \(.*\); uptime.*$/\1/p' "$file" | head -1)
    # cargo-mutants --iterate skips the mutants named in mutants.out/caught.txt.
    mkdir -p "$out/mutants.out"
    cat "$carried_caught" "$carried_unviable" > "$out/mutants.out/caught.txt"
    args+=(--iterate)
    echo "run.sh: $part: resuming $file of $prev_rev: $(wc -l < "$carried_caught") caught and $(wc -l < "$carried_unviable") unviable carried over${changed:+ (changed since: $(echo $changed))}" >&2
  fi
  echo "run.sh: $part: $(wc -l < "$listed") mutants at $rev, in $tree" >&2
  # Incremental release builds: a mutant recompiles only what its change touches.
  (cd "$tree" && exec env CARGO_PROFILE_RELEASE_INCREMENTAL=true cargo mutants "${args[@]}" -o "$out") &
  local pid=$!
  while kill -0 "$pid" 2>/dev/null; do
    if [ "$stopped" = 1 ]; then kill -INT "$pid" 2>/dev/null || true; fi
    sleep 2
  done
  wait "$pid" || true
  local m="$out/mutants.out" outcome
  if [ ! -f "$m/outcomes.json" ]; then
    echo "run.sh: $part: cargo-mutants wrote no outcomes ($m)" >&2
    git worktree remove --force "$tree" || true
    return 1
  fi
  # This run's outcomes plus those carried over (a resumed run).
  local all="$out/all"
  mkdir -p "$all"
  for outcome in caught missed timeout unviable; do
    sed '/^$/d' "$m/$outcome.txt" 2>/dev/null > "$all/$outcome.txt" || true
  done
  cat "$carried_caught" >> "$all/caught.txt"
  cat "$carried_unviable" >> "$all/unviable.txt"
  m=$all
  local tested total carried
  tested=$(cat "$m"/{caught,missed,timeout,unviable}.txt 2>/dev/null | sed '/^$/d' | wc -l)
  total=$(wc -l < "$listed")
  carried=$(cat "$carried_caught" "$carried_unviable" | wc -l)
  {
    echo "# cargo-mutants $(cargo mutants --version | awk '{print $2}') on ${files[*]}"
    echo "# revision $rev; these files last changed at $files_rev"
    echo "# command (in a worktree of $rev with a copy of target/release, CARGO_PROFILE_RELEASE_INCREMENTAL=true):"
    echo "#   cargo mutants ${args[*]}"
    if [ "$carried" -gt 0 ]; then
      echo "# resumed: $carried outcomes (caught, unviable) carried over from earlier runs, of files unchanged since"
      echo "# first run started $first_started"
    fi
    echo "# started $started; uptime: $load0"
    echo "# ended   $(date -u +'%Y-%m-%d %H:%M UTC'); uptime: $(uptime)"
    local counts=""
    for outcome in caught missed timeout unviable; do
      counts+="$(sed '/^$/d' "$m/$outcome.txt" 2>/dev/null | wc -l) $outcome, "
    done
    echo "# result: ${counts%, } (of $total mutants)"
    if [ "$tested" -lt "$total" ]; then
      echo "# INCOMPLETE: the run was stopped after $tested of $total mutants; 'not tested' lists the rest"
    fi
    for outcome in missed timeout caught unviable; do
      echo "# $outcome:"
      sed '/^$/d' "$m/$outcome.txt" 2>/dev/null || true
    done
    if [ "$tested" -lt "$total" ]; then
      echo "# not tested:"
      cat "$m"/{caught,missed,timeout,unviable}.txt 2>/dev/null | sed '/^$/d' | sort > "$listed.done"
      sort "$listed" | comm -23 - "$listed.done"
    fi
  } > "$file"
  rm -f "$listed" "$listed.done" "$carried_caught" "$carried_unviable"
  rm -rf "$out"
  git worktree remove --force "$tree" || true
  echo "run.sh: $part: $(sed -n 's/^# result: //p' "$file") -> $file" >&2
}

for part in "${parts[@]}"; do
  [ "$stopped" = 1 ] && break
  run_part "$part"
done
