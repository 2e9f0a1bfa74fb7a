//! Process-level helpers of the end-to-end fault tests: the real binaries, the
//! supervisor, short configs, running processes whose stderr is collected while
//! they run, process trees, and the shared-memory files of one run.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pgcem_protocol::ipc::{remove_run_files, run_files, RunId};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A release binary of the workspace (`cargo build --release --workspace --bins`), from
/// `$PGCEM_BIN_DIR` if set ([`crate::release_dir`]).
pub fn bin(name: &str) -> PathBuf {
    let p = crate::release_dir().join(name);
    assert!(p.is_file(), "{} missing: run `cargo build --release --workspace --bins` first", p.display());
    p
}

/// `pgcem episode <args>`.
pub fn episode(args: &[&str]) -> Command {
    let mut c = Command::new(bin("pgcem"));
    c.arg("episode").args(args);
    c
}

/// `deploy/supervise.sh --domains D --run-id R --threads 1 -- <planner args>` on the release binaries.
pub fn supervise(run: &RunId, domains: usize, planner_args: &[&str]) -> Command {
    supervise_over(run, domains, &[], planner_args)
}

/// [`supervise`] with extra supervisor arguments (e.g. `--transport zenoh --port P`).
pub fn supervise_over(
    run: &RunId,
    domains: usize,
    supervisor_args: &[String],
    planner_args: &[&str],
) -> Command {
    bin("pgcem");
    bin("pgcem-worker");
    let mut c = Command::new("bash");
    c.arg(repo().join("deploy/supervise.sh"))
        .args(["--domains", &domains.to_string(), "--run-id", run.as_str(), "--threads", "1"])
        .args(supervisor_args)
        .arg("--")
        .args(planner_args)
        .env("PGCEM_BIN_DIR", repo().join("target/release"));
    c
}

/// A worker of domain 0 of `run`, started by hand: it waits `planner_timeout`
/// seconds for a planner, with a short heartbeat.
pub fn worker_of_domain_0(run: &RunId, planner_timeout: &str) -> Command {
    let mut c = Command::new(bin("pgcem-worker"));
    c.args([
        "--run-id",
        run.as_str(),
        "--domain",
        "0",
        "--planner-timeout",
        planner_timeout,
        "--heartbeat",
        "0.05",
    ]);
    c
}

/// The identity a test's hand-made worker endpoint (domain 0, this process) states.
pub fn forged_worker_identity() -> pgcem_protocol::wire::WorkerIdentity {
    pgcem_protocol::wire::WorkerIdentity {
        domain: 0,
        shard: 0,
        pid: std::process::id(),
        state_len: 3,
        scene_hash: 0,
        policy_checksum: 0,
    }
}

/// A small, fast planner config in `dir` (N = 16, T = 5, 300 ms worker deadline)
/// with `extra` TOML appended; returns its path.
pub fn small_config(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("small.toml");
    let text = format!(
        "[planner]\nn_samples = 16\nn_elites = 4\nhorizon_s = 0.1\n\n[runtime]\nworker_deadline_ms = 300\n{extra}"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// A child process whose stderr is collected by a thread while it runs.
pub struct Running {
    pub child: Child,
    log: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
}

impl Running {
    /// Starts `cmd` with stdout discarded and stderr collected.
    pub fn start(mut cmd: Command) -> Self {
        let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("process starts");
        let stderr = child.stderr.take().unwrap();
        let stdout = child.stdout.take().unwrap();
        let log = Arc::new(Mutex::new(String::new()));
        let sink = log.clone();
        let reader = std::thread::spawn(move || {
            // stdout is drained on its own thread so the child never blocks on it.
            let out = std::thread::spawn(move || {
                let mut s = String::new();
                let _ = BufReader::new(stdout).read_to_string(&mut s);
                s
            });
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut l = sink.lock().unwrap();
                l.push_str(&line);
                l.push('\n');
            }
            let out = out.join().unwrap_or_default();
            sink.lock().unwrap().push_str(&out);
        });
        Self { child, log, reader: Some(reader) }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// stderr so far.
    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits until stderr contains `needle`; panics after `timeout`.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) -> String {
        let t0 = Instant::now();
        loop {
            let log = self.log();
            if log.contains(needle) {
                return log;
            }
            assert!(t0.elapsed() < timeout, "no {needle:?} within {timeout:?}; stderr:\n{log}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the process itself to exit (its stderr may stay open in processes
    /// it started: [`Running::finish`] waits for those too).
    pub fn wait_exit(&mut self) -> ExitStatus {
        self.child.wait().unwrap()
    }

    /// Waits for the exit; returns the status and everything it printed (stderr, then stdout).
    pub fn finish(mut self) -> (ExitStatus, String) {
        let status = self.child.wait().unwrap();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        (status, self.log())
    }
}

/// Runs `cmd` to the end: (exit status, stderr).
pub fn run_to_end(mut cmd: Command) -> (ExitStatus, String) {
    let out = cmd.stdin(Stdio::null()).output().expect("process runs");
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The pids in `started N workers (pids A B ...)` of a supervisor log.
pub fn worker_pids(log: &str) -> Vec<u32> {
    let rest = log.split("(pids ").nth(1).expect("supervisor names its worker pids");
    rest.split(')').next().unwrap().split_whitespace().map(|p| p.parse().unwrap()).collect()
}

/// A TCP port on loopback that was free a moment ago (for Zenoh endpoints).
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port()
}

/// Sends `signal` (e.g. "-KILL") to `pid`.
pub fn signal(signal: &str, pid: u32) {
    let ok = Command::new("kill").args([signal, &pid.to_string()]).status().unwrap().success();
    assert!(ok, "kill {signal} {pid} failed");
}

/// Whether `pid` is a running process (zombies count as gone).
pub fn is_running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat.rsplit(')').next().unwrap_or("").trim_start().starts_with('Z'),
        Err(_) => false,
    }
}

/// The direct children of `pid`.
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else { continue };
        let ppid =
            stat.rsplit(')').next().and_then(|s| s.split_whitespace().nth(1)).and_then(|p| p.parse().ok());
        if ppid == Some(pid) {
            out.push(child);
        }
    }
    out
}

/// Waits up to `timeout` for every pid to be gone; returns those still running.
pub fn wait_gone(pids: &[u32], timeout: Duration) -> Vec<u32> {
    let t0 = Instant::now();
    loop {
        let left: Vec<u32> = pids.iter().copied().filter(|&p| is_running(p)).collect();
        if left.is_empty() || t0.elapsed() > timeout {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits up to `timeout` for the run's shared-memory files to disappear; returns those left.
pub fn wait_no_run_files(run: &RunId, timeout: Duration) -> Vec<PathBuf> {
    let t0 = Instant::now();
    loop {
        let left = run_files(run);
        if left.is_empty() || t0.elapsed() > timeout {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Panics if files of `run` are still there a moment after its processes ended.
pub fn assert_no_run_files(run: &RunId) {
    let left = wait_no_run_files(run, Duration::from_secs(3));
    if !left.is_empty() {
        let _ = remove_run_files(run);
        panic!("shared-memory files of run {run} left behind: {left:?}");
    }
}

/// Kills what is left of a failed case and panics with `message`.
pub fn fail_and_kill(pids: &[u32], run: Option<&RunId>, message: String) -> ! {
    for &p in pids {
        if is_running(p) {
            let _ = Command::new("kill").args(["-KILL", &p.to_string()]).status();
        }
    }
    if let Some(run) = run {
        std::thread::sleep(Duration::from_millis(200));
        let _ = remove_run_files(run);
    }
    panic!("{message}")
}

/// Number of `/plan/step` messages in `mcap` (0 while it does not exist or is unreadable).
pub fn logged_steps(mcap: &Path) -> usize {
    pgcem_planner::mcap_log::read_topic(mcap, Some("/plan/step")).map_or(0, |s| s.len())
}

/// Waits until `mcap` holds at least `n` plan steps; panics after `timeout`.
pub fn wait_for_steps(mcap: &Path, n: usize, timeout: Duration, what: &Running) {
    let t0 = Instant::now();
    while logged_steps(mcap) < n {
        if t0.elapsed() > timeout {
            panic!(
                "fewer than {n} plan steps in {} after {timeout:?}; stderr:\n{}",
                mcap.display(),
                what.log()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `DIR/summary.json` as JSON.
pub fn summary_json(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// The start of the progress lines `pgcem episode` prints on a stderr that is no terminal.
pub const PROGRESS_LINE: &str = "episode: plan step ";

/// Asserts that `stderr` is exactly one `error: ...` line containing every needle
/// (besides the episode's progress lines, if it got as far as a step).
pub fn assert_one_error_line(stderr: &str, needles: &[&str]) {
    let lines: Vec<&str> =
        stderr.lines().filter(|l| !l.trim().is_empty() && !l.starts_with(PROGRESS_LINE)).collect();
    assert_eq!(lines.len(), 1, "expected one line, got:\n{stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for n in needles {
        assert!(lines[0].contains(n), "{n:?} missing from: {stderr}");
    }
}
