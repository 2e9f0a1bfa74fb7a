//! `pgcem eval` stopped by SIGTERM: the episode in flight ends at its next
//! control step, nothing half-done is recorded, and `run.json` says what
//! happened, so the same command resumes.
//!
//! Uses the release `pgcem` ([`pgcem_e2e::release_bin`] builds it on first use).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pgcem_eval::runner::{read_records, EPISODES_FILE, RUN_FILE, SUITE_FILE};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn wait_for(what: &str, limit: Duration, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn sigterm_stops_eval_and_writes_its_run_record() {
    let bin = pgcem_e2e::release_bin("pgcem");
    let out = tempfile::tempdir().unwrap();
    // A 20 s CEM episode takes far longer than the test waits, so the signal
    // always finds it in flight (or about to start).
    let mut child = Command::new(&bin)
        .current_dir(repo())
        .args([
            "eval",
            "--suite",
            "configs/suites/performance.toml",
            "--cells",
            "cem:prism:nominal:d1:nominal",
        ])
        .args(["--episodes", "2", "--jobs", "1", "--duration", "20", "--out"])
        .arg(out.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // suite.json is written after the signal handler is installed.
    wait_for("suite.json", Duration::from_secs(60), || out.path().join(SUITE_FILE).is_file());
    std::thread::sleep(Duration::from_millis(500));
    let signalled = Instant::now();
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let mut status = None;
    wait_for("pgcem eval to exit after SIGTERM", Duration::from_secs(60), || {
        status = child.try_wait().unwrap();
        status.is_some()
    });
    let stopped_in = signalled.elapsed();
    let stderr = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
    let status = status.unwrap();
    assert!(!status.success(), "an interrupted run exits with an error status");
    assert!(status.code().is_some(), "it exits by itself, not killed by the signal: {status:?}\n{stderr}");
    assert!(stderr.contains("interrupted") && stderr.contains("resume"), "{stderr}");

    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join(RUN_FILE)).expect("run.json written"))
            .unwrap();
    assert_eq!(run["interrupted"], true, "{run}");
    assert_eq!(run["completed"], 0, "{run}");
    assert_eq!(run["failed"].as_array().map(Vec::len), Some(0), "a dropped episode is no failure: {run}");
    let dropped = run["dropped"].as_u64().unwrap();
    let not_started = run["not_started"].as_u64().unwrap();
    assert_eq!(dropped + not_started, 2, "{run}");
    assert!(out.path().join("runs.jsonl").is_file());
    let (records, _) = read_records(&out.path().join(EPISODES_FILE)).unwrap();
    assert!(records.is_empty(), "nothing half-done is recorded");
    eprintln!("stopped {:.2} s after SIGTERM ({dropped} dropped)", stopped_in.as_secs_f64());
}
