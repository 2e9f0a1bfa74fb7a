//! `deploy/supervise.sh` with the fake planner and fake workers standing in for
//! `pgcem` and `pgcem-worker` (via `PGCEM_BIN_DIR`).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use pgcem_protocol::ipc::{run_files, RunId};

const FAKE_WORKER: &str = env!("CARGO_BIN_EXE_pgcem-fake-worker");
const FAKE_PLANNER: &str = env!("CARGO_BIN_EXE_pgcem-fake-planner");

fn supervise_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/supervise.sh")
}

/// A folder with `pgcem` and `pgcem-worker` linked to the given executables.
fn bin_dir(planner: &str, worker: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(planner, dir.path().join("pgcem")).unwrap();
    std::os::unix::fs::symlink(worker, dir.path().join("pgcem-worker")).unwrap();
    dir
}

fn supervise(bins: &Path, supervisor_args: &[&str], planner_args: &[&str]) -> Child {
    Command::new("bash")
        .arg(supervise_script())
        .args(supervisor_args)
        .arg("--")
        .args(planner_args)
        .env("PGCEM_BIN_DIR", bins)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn pids_after(line: &str, word: &str) -> Vec<u32> {
    line.strip_prefix(word).unwrap().split_whitespace().map(|p| p.parse().unwrap()).collect()
}

fn assert_gone(pids: &[u32]) {
    for pid in pids {
        assert!(!Path::new(&format!("/proc/{pid}")).exists(), "worker {pid} is still there (not reaped)");
    }
}

fn assert_no_run_files(run: &RunId) {
    let left = run_files(run);
    assert!(left.is_empty(), "files of run {run} left behind: {left:?}");
}

#[test]
fn a_run_ends_with_the_planners_exit_code_and_leaves_nothing_behind() {
    let bins = bin_dir(FAKE_PLANNER, FAKE_WORKER);
    let run = RunId::unique();
    let child = supervise(
        bins.path(),
        &["--domains", "2", "--run-id", run.as_str()],
        &["--batches", "5", "--exit-code", "7"],
    );
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(7), "stdout: {stdout}\nstderr: {stderr}");
    let connected = stdout.lines().find(|l| l.starts_with("connected")).expect("planner connected");
    let pids = pids_after(connected, "connected");
    assert_eq!(pids.len(), 2);
    assert!(stdout.contains("done 5"), "{stdout}");
    assert!(
        stderr.contains("exiting (planner finished)"),
        "workers should stop on the planner's shutdown: {stderr}"
    );
    assert_gone(&pids);
    assert_no_run_files(&run);
}

#[test]
fn sigterm_to_the_supervisor_stops_everything() {
    let bins = bin_dir(FAKE_PLANNER, FAKE_WORKER);
    let run = RunId::unique();
    let mut child = supervise(
        bins.path(),
        &["--domains", "2", "--run-id", run.as_str()],
        &["--batches", "100000", "--pause-ms", "5"],
    );
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let pids = pids_after(line.trim(), "connected");
    let start = Instant::now();
    Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap();
    let status = child.wait().unwrap();
    assert!(start.elapsed() < Duration::from_secs(10));
    // the planner died of the forwarded SIGTERM: 128 + 15
    assert_eq!(status.code(), Some(143));
    assert_gone(&pids);
    assert_no_run_files(&run);
}

#[test]
fn a_worker_that_dies_before_it_is_ready_fails_the_run() {
    let bins = bin_dir(FAKE_PLANNER, "/bin/false");
    let run = RunId::unique();
    let output = supervise(bins.path(), &["--domains", "1", "--run-id", run.as_str()], &[])
        .wait_with_output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("exited (status 1) before it became ready"), "{stderr}");
    assert!(output.stdout.is_empty(), "the planner must not start");
    assert_no_run_files(&run);
}

#[test]
fn bad_arguments_are_refused() {
    let bins = bin_dir(FAKE_PLANNER, FAKE_WORKER);
    for args in [&["--domains", "17"][..], &["--domains", "1", "--run-id", "bad_id"], &["--frobnicate"]] {
        let output = supervise(bins.path(), args, &[]).wait_with_output().unwrap();
        assert_eq!(output.status.code(), Some(64), "{args:?}");
    }
}

/// Runs the supervisor with the fake binaries; returns (exit code, stdout, stderr).
fn supervise_output(supervisor_args: &[&str], planner_args: &[&str]) -> (Option<i32>, String, String) {
    let bins = bin_dir(FAKE_PLANNER, FAKE_WORKER);
    let output = supervise(bins.path(), supervisor_args, planner_args).wait_with_output().unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (output.status.code(), text(&output.stdout), text(&output.stderr))
}

#[test]
fn the_workers_files_are_the_planners_options() {
    for flag in ["--object", "--policy"] {
        let (code, _, stderr) = supervise_output(&["--domains", "1", flag, "x"], &[]);
        assert_eq!(code, Some(64), "{stderr}");
        assert!(stderr.contains(&format!("{flag} is the planner's option: give it after --")), "{stderr}");
        assert!(!stderr.contains("started"), "nothing may start: {stderr}");
    }
}

#[test]
fn the_supervisors_own_flags_after_the_separator_are_taken_or_refused() {
    let run = RunId::unique();
    // Only after `--`: taken.
    let (code, stdout, stderr) =
        supervise_output(&[], &["--domains", "2", "--run-id", run.as_str(), "--batches", "1"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(
        pids_after(stdout.lines().find(|l| l.starts_with("connected")).unwrap(), "connected").len(),
        2
    );
    // Repeated with the same value (and --backend iceoryx2): redundant, accepted.
    let (code, _, stderr) =
        supervise_output(&["--domains", "1"], &["--domains=1", "--backend", "iceoryx2", "--batches", "1"]);
    assert_eq!(code, Some(0), "{stderr}");
    // Contradicting the supervisor, or another backend: refused before anything starts.
    for (sup, planner, needle) in [
        (
            &["--domains", "2"][..],
            &["--domains", "3"][..],
            "--domains 3 after -- differs from the supervisor's --domains 2",
        ),
        (&["--domains", "1", "--run-id", "a1"], &["--run-id", "b2"], "--run-id b2 after -- differs"),
        (&["--domains", "1"], &["--backend", "in-process"], "runs the planner on the iceoryx2 backend"),
        (&["--domains", "1"], &["--backend", "zenoh"], "runs the planner on the iceoryx2 backend"),
        (
            &["--domains", "1", "--transport", "zenoh"],
            &["--listen", "tcp/0.0.0.0:9"],
            "sets the planner's endpoint",
        ),
        (&["--domains", "1", "--transport", "tcp"], &[], "--transport must be iceoryx2 or zenoh"),
        (&["--domains", "1", "--transport", "zenoh", "--port", "0"], &[], "--port must be in 1..65535"),
    ] {
        let (code, _, stderr) = supervise_output(sup, planner);
        assert_eq!(code, Some(64), "{sup:?} -- {planner:?}: {stderr}");
        assert!(stderr.contains(needle) && !stderr.contains("started"), "{stderr}");
    }
}

#[test]
fn planner_arguments_the_planner_refuses_stop_the_run_before_it_starts() {
    let run = RunId::unique();
    let (code, stdout, stderr) =
        supervise_output(&["--domains", "2", "--run-id", run.as_str()], &["--refuse-check"]);
    assert_eq!(code, Some(64), "{stderr}");
    assert!(
        stderr.contains("these arguments are refused") && stderr.contains("nothing was started"),
        "{stderr}"
    );
    assert!(!stderr.contains("started 2 workers") && stdout.is_empty(), "{stderr}");
    assert_no_run_files(&run);
}

#[test]
fn workers_per_domain_starts_domains_times_w_workers() {
    let (code, stdout, stderr) =
        supervise_output(&["--domains", "2", "--workers-per-domain", "2"], &["--batches", "2"]);
    assert_eq!(code, Some(0), "{stderr}");
    let connected = stdout.lines().find(|l| l.starts_with("connected")).expect("planner connected");
    assert_eq!(pids_after(connected, "connected").len(), 4, "{stdout}");
    assert!(stderr.contains("started 4 workers"), "{stderr}");
    let (code, _, stderr) = supervise_output(&["--domains", "4", "--workers-per-domain", "5"], &[]);
    assert_eq!(code, Some(64), "{stderr}");
    assert!(stderr.contains("at most 16"), "{stderr}");
}
