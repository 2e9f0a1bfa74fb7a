#!/usr/bin/env python3
"""Runs one pgcem episode across hosts over Zenoh, from a cluster file.

    python3 deploy/cluster.py deploy/cluster.toml [--dry-run] [--run-id ID]

1. checks the file, this machine's binaries and local checkouts, and the planner's
   arguments (`pgcem episode --check`); a broken file or path gets one line
   `cluster.py: error: ...` and exit status 64, and nothing is started;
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
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESERVED = {"--backend", "--run-id", "--domains", "--workers-per-domain", "--listen", "--connect"}


class ClusterError(Exception):
    """A broken cluster file or path: main() prints it as one line and exits 64."""


def fail(message):
    raise ClusterError(message)


def show(value):
    """A value as TOML/JSON writes it: "one", 2, ["a"]."""
    return json.dumps(value, default=str)


def integer(table, key, where, default, low):
    v = table.get(key, default)
    if type(v) is not int or v < low:
        fail(f"{where}{key} must be an integer >= {low}, not {show(v)}")
    return v


def string(table, key, where, default=None):
    v = table.get(key, default)
    if v is None:
        fail(f"{where}{key} is missing")
    if not isinstance(v, str) or not v:
        fail(f"{where}{key} must be a non-empty string, not {show(v)}")
    return v


def words(table, key, where):
    v = table.get(key, [])
    if not isinstance(v, list):
        fail(f"{where}{key} must be a list of strings, not {show(v)}")
    for i, a in enumerate(v):
        if type(a) not in (str, int, float):
            fail(f"{where}{key}[{i}] must be a string, not {show(a)}")
    return [str(a) for a in v]


def endpoint(table, key, where):
    v = string(table, key, where)
    if "/" not in v:
        fail(f"{where}{key} must be an endpoint like tcp/HOST:7447, not {show(v)}")
    return v


def table(c, key, where):
    v = c.get(key)
    if not isinstance(v, dict):
        fail(f"{where}no [{key}] table" if v is None else f"{where}{key} must be a table, not {show(v)}")
    return v


def load(path):
    """The cluster file, every key checked: (file, D, W, planner args)."""
    try:
        with open(path, "rb") as f:
            c = tomllib.load(f)
    except (OSError, ValueError) as e:  # ValueError: TOMLDecodeError, UnicodeDecodeError
        fail(f"cannot read {path}: {e}")
    where = f"{path}: "
    planner = table(c, "planner", where)
    for key in ("listen", "address"):
        endpoint(planner, key, where + "planner.")
    d = integer(planner, "domains", where + "planner.", 1, 1)
    w = integer(planner, "workers_per_domain", where + "planner.", 1, 1)
    if d * w > 16:
        fail(f"{path}: planner.domains x planner.workers_per_domain must be in 1..16")
    args = words(planner, "args", where + "planner.")
    clash = sorted({a.split("=")[0] for a in args} & RESERVED)
    if clash:
        fail(f"{path}: planner.args may not hold {', '.join(clash)}: cluster.py sets them")
    if "run_id" in c:
        string(c, "run_id", where)
    if "router" in c:
        router = table(c, "router", where)
        endpoint(router, "address", where + "router.")
        cmd = router.get("command", ["zenohd"])
        if not isinstance(cmd, list) or not cmd or not all(isinstance(a, str) and a for a in cmd):
            fail(f"{path}: router.command must be a non-empty list of strings, not {show(cmd)}")
    hosts = c.get("hosts")
    if not hosts:
        fail(f"{path}: no [[hosts]]")
    if not isinstance(hosts, list) or not all(isinstance(h, dict) for h in hosts):
        fail(f"{path}: hosts must be [[hosts]] tables, not {show(hosts)}")
    total, names = 0, set()
    for i, h in enumerate(hosts):
        for key in ("name", "ssh", "workers"):
            if key not in h:
                fail(f"{path}: a [[hosts]] table (number {i + 1}) has no {key}")
        name = string(h, "name", f"{path}: [[hosts]] number {i + 1}: ")
        if name in names:
            fail(f"{path}: two [[hosts]] are named {show(name)}")
        names.add(name)
        at = f"{path}: host {name}: "
        string(h, "ssh", at)
        for key in ("repo", "bin"):
            if key in h:
                string(h, key, at)
        integer(h, "threads", at, 0, 0)
        words(h, "worker_args", at)
        total += integer(h, "workers", at, None, 0)
    if total != d * w:
        fail(f"{path}: the hosts run {total} workers in all; the planner needs domains x workers_per_domain = {d * w}")
    return c, d, w, args


def executable(path):
    return path.is_file() and os.access(path, os.X_OK)


def check_paths(path, c, bin_dir, from_env, dry_run):
    """This machine's side: the binaries, the local hosts' checkouts and, unless
    dry_run, ssh and the router's command; nothing is started before this passes."""
    named = f"PGCEM_BIN_DIR={bin_dir}" if from_env else str(bin_dir)
    if not bin_dir.is_dir():
        hint = "" if from_env else " (build with `cargo build --release --bins`, or set PGCEM_BIN_DIR)"
        fail(f"{named}: no such folder{hint}")
    if not executable(bin_dir / "pgcem"):
        fail(f"{named}: no executable pgcem there")
    for h in c["hosts"]:
        if h["ssh"] != "local" or not h["workers"]:
            continue
        cwd = REPO / h.get("repo", ".")
        if not cwd.is_dir():
            fail(f"{path}: host {h['name']}: repo {cwd}: no such folder")
        if "bin" in h:
            if not executable(cwd / h["bin"] / "pgcem-worker"):
                where = f"{path}: host {h['name']}: bin = {show(h['bin'])}"
                fail(f"{where}: no executable pgcem-worker at {cwd / h['bin']}")
        elif not executable(bin_dir / "pgcem-worker"):
            fail(f"{path}: host {h['name']}: {named}: no executable pgcem-worker there")
    if dry_run:
        return
    if any(h["ssh"] != "local" and h["workers"] for h in c["hosts"]) and not shutil.which("ssh"):
        fail("the remote hosts need ssh, and there is none on PATH")
    command = c.get("router", {}).get("command")
    if command and not shutil.which(command[0]):
        fail(f"router.command: {command[0]} not found")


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
    p.add_argument("--dry-run", action="store_true", help="check, print the commands and exit")
    a = p.parse_args()
    try:
        return run(a)
    except ClusterError as e:
        print("cluster.py: error: " + " ".join(str(e).splitlines()), file=sys.stderr)
        return 64


def run(a):
    c, d, w, args = load(a.cluster)
    run_id = a.run_id or c.get("run_id") or f"cluster-{os.getpid()}-{int(time.time())}"
    from_env = bool(os.environ.get("PGCEM_BIN_DIR"))
    bin_dir = Path(os.environ["PGCEM_BIN_DIR"]) if from_env else REPO / "target/release"
    check_paths(a.cluster, c, bin_dir, from_env, a.dry_run)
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
    try:
        checked = subprocess.run(planner_cmd + ["--check"], stdout=subprocess.DEVNULL).returncode
    except OSError as e:
        fail(f"cannot run {planner_cmd[0]}: {e}; nothing was started")
    if checked != 0:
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

    def start(name, cmd, **kw):
        try:
            return subprocess.Popen(cmd, env=env, start_new_session=True, **kw)
        except OSError as e:
            for _, q in procs:
                q.terminate()
            fail(f"cannot start {name} ({cmd[0]}): {e}; stopped the {len(procs)} processes started before it")

    if router:
        procs.append(("router", start("the router", router)))
        log(f"started the router: {shlex.join(router)}")
    for name, cmd, cwd in workers:
        procs.append((name, start(f"a worker on {name}", cmd, cwd=cwd, stdin=subprocess.DEVNULL)))
    log(f"started {len(workers)} workers on " + ", ".join(sorted({n for n, _, _ in workers})))
    planner_proc = start("the planner", planner_cmd)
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
