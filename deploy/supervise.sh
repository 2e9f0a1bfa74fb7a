#!/usr/bin/env bash
# Runs one distributed pgcem episode: D rollout workers plus the planner, each a
# separate process talking over iceoryx2 shared memory (or Zenoh on loopback TCP).
#
#   deploy/supervise.sh --domains D [--workers-per-domain W] [--run-id ID] [--threads N]
#                       [--ready-timeout S] [--transport iceoryx2|zenoh] [--port P]
#                       -- <pgcem episode arguments>
#
# --transport zenoh: the planner listens on tcp/127.0.0.1:P (default 7447) and the
# workers connect to it, the one-host rehearsal of a run across hosts
# (deploy/cluster.py runs the workers on other hosts).
#
# The planner is the one source of the run: the workers take the object and the
# prior from its handshake (give --object and --policy to the planner, after --)
# and refuse it if their compiled model or prior would differ. --domains,
# --workers-per-domain and --run-id may also be given after -- (the same value twice
# is fine; two different values are refused); --backend iceoryx2 (zenoh with
# --transport zenoh) after -- is accepted, another backend refused, and so are
# --listen/--connect (the supervisor sets the endpoint). With W > 1 workers per domain (sample sharding)
# each worker rolls out one contiguous shard of the samples; the results are the same.
#
# 0. checks the planner's arguments (pgcem episode --check ...): a bad argument or
#    config is reported before anything starts (exit 64);
# 1. starts D x W workers: pgcem-worker --run-id ID --domain d [--shard k --shards W]
#    --threads N --ready-file <tmp>/ready-<slot>   (N defaults to max(1, cores / (D W)));
# 2. waits until every worker wrote its ready file (fails if one exits first or
#    S seconds, default 120, pass);
# 3. starts the planner: pgcem episode --backend iceoryx2|zenoh --run-id ID --domains D
#    --workers-per-domain W [--listen tcp/127.0.0.1:P] <args>;
# 4. forwards Ctrl-C / SIGTERM as SIGTERM: to the planner once it runs (it ends at
#    its next control step and finishes its log; the workers then exit on their own,
#    and are killed after 5 s if not; a second signal makes the planner exit at once),
#    to every worker before that. Reaps everything, removes
#    the run's shared-memory files (/dev/shm and /tmp/iceoryx2 entries named
#    pgcem_<ID>_*), and exits with the planner's exit code (1 if it never started).
#
# A run id belongs to one run at a time: a second supervisor on a live run id is
# refused (exit 75) before it starts anything, and leaves the live run alone. The
# workers and the planner die with this script (SIGTERM through
# PR_SET_PDEATHSIG, see PGCEM_PARENT_PID), also when it is killed with SIGKILL;
# the last of them to exit removes the run's shared memory.
#
# Binaries come from ${PGCEM_BIN_DIR:-target/release} (build them with
# `cargo build --release -p pgcem-worker -p pgcem-cli`).
set -u

usage() {
    sed -n '2,44p' "$0" | sed 's/^# \{0,1\}//'
    exit "${1:-64}"
}

die() {
    echo "supervise.sh: error: $*" >&2
    exit 64
}

domains=""
shards=""
run_id=""
threads=""
ready_timeout=120
transport=iceoryx2
port=7447
while [ $# -gt 0 ]; do
    case "$1" in
        --domains) [ $# -ge 2 ] || die "--domains needs a value"; domains=$2; shift 2 ;;
        --workers-per-domain) [ $# -ge 2 ] || die "--workers-per-domain needs a value"; shards=$2; shift 2 ;;
        --run-id) [ $# -ge 2 ] || die "--run-id needs a value"; run_id=$2; shift 2 ;;
        --object|--policy|--object=*|--policy=*)
            die "${1%%=*} is the planner's option: give it after -- (the workers take the object and the prior from the planner)" ;;
        --threads) [ $# -ge 2 ] || die "--threads needs a value"; threads=$2; shift 2 ;;
        --ready-timeout) [ $# -ge 2 ] || die "--ready-timeout needs a value"; ready_timeout=$2; shift 2 ;;
        --transport) [ $# -ge 2 ] || die "--transport needs a value"; transport=$2; shift 2 ;;
        --port) [ $# -ge 2 ] || die "--port needs a value"; port=$2; shift 2 ;;
        -h|--help) usage 0 ;;
        --) shift; break ;;
        *) die "unknown option $1 (planner arguments go after --)" ;;
    esac
done

# The planner's arguments: --backend, --run-id and --domains are the supervisor's
# to set; the same values after -- are taken (or dropped as redundant), others refused.
planner_args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --backend|--run-id|--domains|--workers-per-domain)
            [ $# -ge 2 ] || die "$1 after -- needs a value"; key=${1#--}; value=$2; shift 2 ;;
        --backend=*|--run-id=*|--domains=*|--workers-per-domain=*)
            key=${1%%=*}; key=${key#--}; value=${1#*=}; shift ;;
        --listen|--connect|--listen=*|--connect=*)
            die "${1%%=*} after --: the supervisor sets the planner's endpoint (--transport zenoh --port P)" ;;
        *) planner_args+=("$1"); shift; continue ;;
    esac
    case "$key" in
        backend)
            [ "$value" = "$transport" ] || die "--backend $value after --: the supervisor runs the planner on the $transport backend (--transport iceoryx2|zenoh; run pgcem episode yourself for another)" ;;
        run-id)
            if [ -z "$run_id" ]; then run_id=$value
            elif [ "$value" != "$run_id" ]; then die "--run-id $value after -- differs from the supervisor's --run-id $run_id"; fi ;;
        domains)
            if [ -z "$domains" ]; then domains=$value
            elif [ "$value" != "$domains" ]; then die "--domains $value after -- differs from the supervisor's --domains $domains"; fi ;;
        workers-per-domain)
            if [ -z "$shards" ]; then shards=$value
            elif [ "$value" != "$shards" ]; then die "--workers-per-domain $value after -- differs from the supervisor's --workers-per-domain $shards"; fi ;;
    esac
done

[[ "$domains" =~ ^[0-9]+$ ]] && [ "$domains" -ge 1 ] && [ "$domains" -le 16 ] \
    || die "--domains must be an integer in 1..16 (got '${domains}')"
[ -n "$shards" ] || shards=1
[[ "$shards" =~ ^[0-9]+$ ]] && [ "$shards" -ge 1 ] && [ $(( domains * shards )) -le 16 ] \
    || die "--workers-per-domain must be an integer >= 1 with domains x workers-per-domain at most 16 (got '${shards}')"
workers=$(( domains * shards ))
[ -n "$run_id" ] || run_id="sup-$$-$(date +%s)"
[[ "$run_id" =~ ^[A-Za-z0-9-]{1,40}$ ]] || die "--run-id must be 1..40 characters from [A-Za-z0-9-] (got '$run_id')"
[[ "$ready_timeout" =~ ^[0-9]+$ ]] || die "--ready-timeout must be whole seconds"
if [ -z "$threads" ]; then
    cores=$(nproc 2>/dev/null || echo 1)
    threads=$(( cores / workers )); [ "$threads" -ge 1 ] || threads=1
fi
[[ "$threads" =~ ^[0-9]+$ ]] || die "--threads must be an integer"
case "$transport" in
    iceoryx2) endpoint_args=(); worker_transport_args=() ;;
    zenoh)
        [[ "$port" =~ ^[0-9]+$ ]] && [ "$port" -ge 1 ] && [ "$port" -le 65535 ] || die "--port must be in 1..65535 (got '$port')"
        endpoint_args=(--listen "tcp/127.0.0.1:$port")
        worker_transport_args=(--transport zenoh --connect "tcp/127.0.0.1:$port") ;;
    *) die "--transport must be iceoryx2 or zenoh (got '$transport')" ;;
esac

bin_dir=${PGCEM_BIN_DIR:-target/release}
worker_exe="$bin_dir/pgcem-worker"
planner_exe="$bin_dir/pgcem"
[ -x "$worker_exe" ] || die "$worker_exe not found (build it or set PGCEM_BIN_DIR)"
[ -x "$planner_exe" ] || die "$planner_exe not found (build it or set PGCEM_BIN_DIR)"
planner_cmd=("$planner_exe" episode --backend "$transport" --run-id "$run_id" --domains "$domains"
             --workers-per-domain "$shards" "${endpoint_args[@]}" "${planner_args[@]}")

# 0. the planner's arguments, before anything starts
if ! "${planner_cmd[@]}" --check >/dev/null; then
    echo "supervise.sh: error: the planner refuses its arguments (see above); nothing was started" >&2
    exit 64
fi

# One run per run id: hold a lock for the whole run (children inherit it, so it is
# held until the last process of the run is gone).
lock_file="${TMPDIR:-/tmp}/pgcem-run-$run_id.lock"
if command -v flock >/dev/null 2>&1; then
    exec 9>>"$lock_file" || die "cannot open the run lock $lock_file"
    if ! flock -n 9; then
        echo "supervise.sh: error: run id $run_id is in use by another run (it holds $lock_file); pick another --run-id" >&2
        exit 75
    fi
fi
# Children stop themselves when this script dies, even by SIGKILL (pgcem_protocol::lifecycle).
export PGCEM_PARENT_PID=$$

state_dir=$(mktemp -d "${TMPDIR:-/tmp}/pgcem-supervise.XXXXXX") || die "cannot create a temporary folder"
worker_pids=()
planner_pid=""
stopping=0

log() { echo "supervise.sh[$run_id]: $*" >&2; }

alive() { kill -0 "$1" 2>/dev/null; }

# SIGTERM to every child that still runs (background children of a script ignore
# SIGINT, so Ctrl-C is forwarded as SIGTERM).
terminate_children() {
    local pid
    for pid in ${planner_pid:+"$planner_pid"} "${worker_pids[@]}"; do
        alive "$pid" && kill -TERM "$pid" 2>/dev/null
    done
}

on_signal() {
    stopping=1
    if [ -n "$planner_pid" ] && alive "$planner_pid"; then
        log "$1 received, stopping the planner"
        kill -TERM "$planner_pid" 2>/dev/null
    else
        log "$1 received, stopping the run"
        terminate_children
    fi
}
trap 'on_signal SIGINT' INT
trap 'on_signal SIGTERM' TERM

# Waits up to $1 seconds for the workers to exit, then kills the rest, reaps all,
# and removes the run's shared-memory files.
cleanup() {
    local grace=$1 pid waited=0
    while [ "$waited" -lt $(( grace * 10 )) ]; do
        local running=0
        for pid in "${worker_pids[@]}"; do alive "$pid" && running=1; done
        [ "$running" -eq 0 ] && break
        sleep 0.1
        waited=$(( waited + 1 ))
    done
    for pid in ${planner_pid:+"$planner_pid"} "${worker_pids[@]}"; do
        if alive "$pid"; then
            log "process $pid still running; killing it"
            kill -KILL "$pid" 2>/dev/null
        fi
        wait "$pid" 2>/dev/null
    done
    local prefix="pgcem_${run_id}_"
    rm -f /dev/shm/"$prefix"* 2>/dev/null
    [ -d /tmp/iceoryx2 ] && find /tmp/iceoryx2 -maxdepth 3 -name "$prefix*" -exec rm -rf {} + 2>/dev/null
    rm -rf "$state_dir"
    rm -f "$lock_file"
}

# Children run in sessions of their own where setsid exists: a terminal's Ctrl-C
# (SIGINT to the whole foreground group) then reaches them only through this
# script. The workers' SIGINT handler would otherwise end them at once, under a
# planner still planning. Not group leaders, setsid keeps their pids.
launcher=()
command -v setsid >/dev/null 2>&1 && launcher=(setsid)

# 1. workers
for (( slot = 0; slot < workers; slot++ )); do
    shard_args=()
    [ "$shards" -gt 1 ] && shard_args=(--shard $(( slot % shards )) --shards "$shards")
    "${launcher[@]}" "$worker_exe" --run-id "$run_id" --domain $(( slot / shards )) "${shard_args[@]}" \
        "${worker_transport_args[@]}" --threads "$threads" --ready-file "$state_dir/ready-$slot" &
    worker_pids+=($!)
done
log "started $workers workers over $transport (pids ${worker_pids[*]})"

# 2. readiness
deadline=$(( SECONDS + ready_timeout ))
for (( slot = 0; slot < workers; slot++ )); do
    d=$(( slot / shards ))
    while [ ! -f "$state_dir/ready-$slot" ]; do
        if [ "$stopping" -eq 1 ]; then cleanup 5; exit 130; fi
        if ! alive "${worker_pids[$slot]}"; then
            wait "${worker_pids[$slot]}"; rc=$?
            log "worker of domain $d exited (status $rc) before it became ready"
            terminate_children; cleanup 5; exit 1
        fi
        if [ "$SECONDS" -ge "$deadline" ]; then
            log "worker of domain $d not ready after ${ready_timeout}s"
            terminate_children; cleanup 5; exit 1
        fi
        sleep 0.05
    done
done
log "all workers ready"

# 3. planner, in its own session too: a terminal's Ctrl-C reaches it only through
# this script, as one SIGTERM (two signals would make it exit without finishing its log).
"${launcher[@]}" "${planner_cmd[@]}" &
planner_pid=$!
log "started the planner (pid $planner_pid)"
# `wait` returns early (status > 128) whenever a trapped signal arrives: loop until
# the planner is really gone, then collect its status.
while alive "$planner_pid"; do
    wait "$planner_pid"
done
wait "$planner_pid"
planner_rc=$?
log "planner exited with status $planner_rc"

# 4. workers exit on the planner's shutdown (or on its absence); reap and clean up
cleanup 5
exit "$planner_rc"
