#!/usr/bin/env python3
"""Runs one pgcem episode across hosts over Zenoh, from a cluster file.

    python3 deploy/cluster.py deploy/cluster.toml [--dry-run] [--run-id ID]

1. checks the file and the planner's arguments (`pgcem episode --check`);
2. starts the Zenoh router of [router], if any;
3. starts the D x W workers on their hosts (`ssh HOST 'cd REPO && target/release/
   pgcem-worker --transport zenoh --connect ADDRESS --run-id ID --domain d ...'`,
   or directly for ssh = "local"); slots (domain d, shard k) go to the hosts in order;
4. runs the planner here: `pgcem episode --backend zenoh --listen LISTEN --run-id ID
   --domains D --workers-per-domain W <args>`; it waits for every worker's Ready;
5. on Ctrl-C / SIGTERM stops the planner once (it finishes its log); the workers
   exit on their own when the planner's liveliness token goes (remote ones too),
   the local processes left are stopped after 5 s. Exits with the planner's code.

The workers need the same revision, engine, object and prior as the planner: the
handshake refuses any difference with one line naming it.
"""

import argparse
import os
import shlex
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESERVED = {"--backend", "--run-id", "--domains", "--workers-per-domain", "--listen", "--connect"}


def fail(message, code=64):
    print(f"cluster.py: error: {message}", file=sys.stderr)
    sys.exit(code)


def load(path):
    try:
        with open(path, "rb") as f:
            c = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        fail(f"cannot read {path}: {e}")
    planner = c.get("planner") or fail(f"{path}: no [planner] table")
    hosts = c.get("hosts") or fail(f"{path}: no [[hosts]]")
    for key in ("listen", "address"):
        if "/" not in str(planner.get(key, "")):
            fail(f"{path}: planner.{key} must be an endpoint like tcp/HOST:7447")
    d, w = int(planner.get("domains", 1)), int(planner.get("workers_per_domain", 1))
    if not (1 <= d and 1 <= w and d * w <= 16):
        fail(f"{path}: planner.domains x planner.workers_per_domain must be in 1..16")
    args = [str(a) for a in planner.get("args", [])]
    clash = sorted({a.split("=")[0] for a in args} & RESERVED)
    if clash:
        fail(f"{path}: planner.args may not hold {', '.join(clash)}: cluster.py sets them")
    total = 0
    for h in hosts:
        for key in ("name", "ssh", "workers"):
            if key not in h:
                fail(f"{path}: a [[hosts]] table has no {key}")
        total += int(h["workers"])
    if total != d * w:
        fail(f"{path}: the hosts run {total} workers in all; the planner needs domains x workers_per_domain = {d * w}")
    return c, d, w, args


def worker_commands(c, d, w, run_id, local_bin):
    """(host name, argv to run here, cwd) for every worker slot, in slot order."""
    planner, router = c["planner"], c.get("router")
    connect = router["address"] if router else planner["address"]
    slot, out = 0, []
    for h in c["hosts"]:
        for _ in range(int(h["workers"])):
            domain, shard = divmod(slot, w)
            repo = h.get("repo", ".")
            worker = [
                f"{h.get('bin', 'target/release')}/pgcem-worker", "--transport", "zenoh", "--connect", connect,
                "--run-id", run_id, "--domain", str(domain), "--threads", str(h.get("threads", 0)),
            ]
            if w > 1:
                worker += ["--shard", str(shard), "--shards", str(w)]
            worker += [str(a) for a in h.get("worker_args", [])]
            if h["ssh"] == "local":
                cwd = REPO / repo
                exe = cwd / worker[0] if "bin" in h else local_bin / "pgcem-worker"
                out.append((h["name"], [str(exe)] + worker[1:], cwd))
            else:
                remote = f"cd {shlex.quote(repo)} && exec {shlex.join(worker)}"
                out.append((h["name"], ["ssh", "-o", "BatchMode=yes", h["ssh"], remote], None))
            slot += 1
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cluster", help="cluster file, e.g. deploy/cluster.toml")
    p.add_argument("--run-id", help="run id (default: the file's, else cluster-<pid>-<time>)")
    p.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    a = p.parse_args()
    c, d, w, args = load(a.cluster)
    run_id = a.run_id or c.get("run_id") or f"cluster-{os.getpid()}-{int(time.time())}"
    bin_dir = Path(os.environ.get("PGCEM_BIN_DIR", REPO / "target/release"))
    planner = c["planner"]
    connect = [c["router"]["address"]] if c.get("router") else []
    planner_cmd = [str(bin_dir / "pgcem"), "episode", "--backend", "zenoh", "--run-id", run_id,
                   "--domains", str(d), "--workers-per-domain", str(w), "--listen", planner["listen"]]
    for e in connect:
        planner_cmd += ["--connect", e]
    planner_cmd += args
    workers = worker_commands(c, d, w, run_id, bin_dir)
    router = c.get("router", {}).get("command")
    if a.dry_run:
        if router:
            print("router:  " + shlex.join(router))
        for name, cmd, _ in workers:
            print(f"worker on {name}: " + shlex.join(cmd))
        print("planner: " + shlex.join(planner_cmd))
        return 0
    if subprocess.run(planner_cmd + ["--check"], stdout=subprocess.DEVNULL).returncode != 0:
        fail("the planner refuses its arguments (see above); nothing was started")

    procs = []
    log = lambda m: print(f"cluster.py[{run_id}]: {m}", file=sys.stderr, flush=True)
    stop = {"planner": None, "signals": 0}

    def on_signal(signum, _frame):
        stop["signals"] += 1
        target = stop["planner"]
        if target and target.poll() is None:
            log(f"{signal.Signals(signum).name} received, stopping the planner")
            target.send_signal(signal.SIGTERM if stop["signals"] == 1 else signal.SIGKILL)
        else:
            for _, q in procs:
                q.terminate()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Local children stop themselves when this script dies (pgcem_protocol::lifecycle).
    env = dict(os.environ, PGCEM_PARENT_PID=str(os.getpid()))
    if router:
        procs.append(("router", subprocess.Popen(router, env=env, start_new_session=True)))
        log(f"started the router: {shlex.join(router)}")
    for name, cmd, cwd in workers:
        procs.append((name, subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL, start_new_session=True)))
    log(f"started {len(workers)} workers on " + ", ".join(sorted({n for n, _, _ in workers})))
    planner_proc = subprocess.Popen(planner_cmd, env=env, start_new_session=True)
    stop["planner"] = planner_proc
    log(f"started the planner (pid {planner_proc.pid}), listening on {planner['listen']}")
    while True:
        try:
            rc = planner_proc.wait()
            break
        except InterruptedError:
            continue
    log(f"planner exited with status {rc}")
    deadline = time.monotonic() + 5
    for name, q in procs:
        try:
            q.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log(f"{name}: process {q.pid} still running; stopping it")
            q.terminate()
            try:
                q.wait(timeout=2)
            except subprocess.TimeoutExpired:
                q.kill()
    return rc


if __name__ == "__main__":
    sys.exit(main())
