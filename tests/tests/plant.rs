//! The plant interface end to end (docs/realtime.md): the planner on the wall clock
//! with its plant in another process over Zenoh on loopback, that plant being
//! `deploy/plant.py`, written against PyPI's `mujoco` and `eclipse-zenoh` only
//! (`bash deploy/setup.sh --plant` installs them into `.venv-plant/`).
//!
//! Pushed by the planner, the object moves towards the target; a plant that dies
//! makes the planner say so in one line and exit, its log readable; a planner that
//! dies makes the plant stop the arm, hold, say so and exit.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use pgcem_e2e::harness::*;
use pgcem_planner::mcap_log::read_topic;
use pgcem_protocol::ipc::RunId;

/// The Python of `.venv-plant/` (or `PGCEM_PLANT_PYTHON`).
fn plant_python() -> PathBuf {
    let p = std::env::var_os("PGCEM_PLANT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv-plant/bin/python"));
    assert!(p.exists(), "{} is missing: run bash deploy/setup.sh --plant", p.display());
    p
}

fn plant(run: &RunId, port: u16, out: &Path, extra: &[&str]) -> Running {
    let mut c = Command::new(plant_python());
    c.arg(repo().join("deploy/plant.py"))
        .args(["--connect", &format!("tcp/127.0.0.1:{port}"), "--run-id", run.as_str()])
        .arg("--out")
        .arg(out)
        .args(extra);
    Running::start(c)
}

/// The planner's arguments for a wall-clock episode whose plant is over Zenoh.
fn planner_args(port: u16, out: &Path, duration: &str) -> Vec<String> {
    let listen = format!("tcp/127.0.0.1:{port}");
    let args = [
        "--clock",
        "wall",
        "--plant",
        "zenoh",
        "--plant-listen",
        &listen,
        "--duration",
        duration,
        "--seed",
        "4",
    ];
    args.iter().map(|s| s.to_string()).chain(["--out".into(), out.display().to_string()]).collect()
}

#[test]
fn the_python_plant_is_pushed_towards_the_target_by_the_planner_and_two_workers() {
    let dir = tempfile::tempdir().unwrap();
    let (run, port) = (RunId::unique(), free_tcp_port());
    let plant_out = dir.path().join("plant");
    let plant = plant(&run, port, &plant_out, &[]);
    let mut args = planner_args(port, &dir.path().join("planner"), "3");
    args.extend(["--controller", "pg-cem", "--risk", "average"].map(String::from));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let planner = supervise(&run, 2, &args).output().unwrap();
    let (status, log) = plant.finish();
    assert!(planner.status.success(), "planner: {}\nplant: {log}", String::from_utf8_lossy(&planner.stderr));
    assert!(status.success(), "plant: {log}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plant_out.join("plant_summary.json")).unwrap())
            .unwrap();
    assert_eq!(p["end"], "completed", "{p}");
    let (start, end) = (p["initial_pos_err_m"].as_f64().unwrap(), p["final_pos_err_m"].as_f64().unwrap());
    assert!(
        end < start - 0.01,
        "the plant's own score: the object from {start} m to {end} m of the target: {p}"
    );
    let applied = &p["applied"];
    let steps: u64 = ["fresh", "older", "hold"].iter().map(|k| applied[k].as_u64().unwrap()).sum();
    assert_eq!(steps, 150, "{p}");
    assert!(applied["fresh"].as_u64().unwrap() >= 1 && p["plans_received"].as_u64().unwrap() >= 2, "{p}");
    // The planner's summary reads the same trajectory from the plant's states.
    let ps = summary_json(&dir.path().join("planner"));
    let rt = &ps["realtime"];
    assert!(rt["plans"].as_u64().unwrap() >= 2, "{ps}");
    let planner_end = ps["final_pos_err_m"].as_f64().unwrap();
    assert!((planner_end - end).abs() < 0.005, "planner's copy {planner_end} m, plant's {end} m");
    let records = read_topic(dir.path().join("planner/plan.mcap"), Some("/plan/step")).unwrap();
    let pids = records[0].json["domain_worker_pid"].as_array().unwrap();
    assert!(pids.len() == 2 && pids[0] != pids[1], "two worker processes: {pids:?}");
}

#[test]
fn a_plant_that_dies_or_goes_silent_makes_the_planner_say_so_and_exit_with_a_readable_log() {
    // SIGKILL: the plant's liveliness token goes at once. SIGSTOP: the token stays
    // (the session lease is 10 s) but the states stop: the planner's timeout.
    for (sig, says) in [("-KILL", "plant left"), ("-STOP", "no new state")] {
        let dir = tempfile::tempdir().unwrap();
        let (run, port) = (RunId::unique(), free_tcp_port());
        let plant = plant(&run, port, &dir.path().join("plant"), &[]);
        let mut args = planner_args(port, &dir.path().join("planner"), "20");
        args.extend(["--run-id".into(), run.as_str().to_owned()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let planner = Running::start(episode(&args));
        let mcap = dir.path().join("planner/plan.mcap");
        wait_for_steps(&mcap, 2, Duration::from_secs(60), &planner);
        signal(sig, plant.pid());
        let t0 = std::time::Instant::now();
        let (status, log) = planner.finish();
        let waited = t0.elapsed();
        signal("-KILL", plant.pid());
        assert!(!status.success(), "{sig}: {log}");
        assert!(waited < Duration::from_secs(10), "{sig}: the planner gave up after {waited:?}");
        // stdout's lines come after stderr's: the result lines of a run that ended early.
        let stderr: Vec<&str> = log.lines().filter(|l| !l.starts_with("plant: over Zenoh")).collect();
        assert_one_error_line(&stderr.join("\n"), &[says]);
        assert!(logged_steps(&mcap) >= 2, "{sig}: the log reads after the planner's exit");
    }
}

#[test]
fn a_planner_that_dies_makes_the_plant_stop_the_arm_hold_and_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let (run, port) = (RunId::unique(), free_tcp_port());
    let plant_out = dir.path().join("plant");
    let plant = plant(&run, port, &plant_out, &["--planner-timeout", "1.0", "--stop-s", "0.5"]);
    let mut args = planner_args(port, &dir.path().join("planner"), "20");
    args.extend(["--run-id".into(), run.as_str().to_owned()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let planner = Running::start(episode(&args));
    wait_for_steps(&dir.path().join("planner/plan.mcap"), 2, Duration::from_secs(60), &planner);
    signal("-KILL", planner.pid());
    let (status, log) = plant.finish();
    assert_eq!(status.code(), Some(3), "{log}");
    assert!(log.contains("the planner is gone"), "{log}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plant_out.join("plant_summary.json")).unwrap())
            .unwrap();
    assert_eq!(p["end"], "planner-lost", "{p}");
    assert!(p["final_arm_speed"].as_f64().unwrap() < 0.05, "the arm stopped: {p}");
}

#[test]
fn plant_flags_that_do_not_fit_are_refused_with_one_line() {
    for (args, says) in [
        (&["--plant", "zenoh", "--plant-listen", "tcp/127.0.0.1:7448"][..], "add --clock wall"),
        (&["--clock", "wall", "--plant", "zenoh"][..], "needs an endpoint"),
        (&["--clock", "wall", "--plant-connect", "tcp/127.0.0.1:7448"][..], "settings of --plant zenoh"),
        (
            &["--clock", "wall", "--plant", "zenoh", "--plant-listen", "127.0.0.1:7448"][..],
            "<protocol>/<address>",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let mut args = args.to_vec();
        args.extend(["--out", out.to_str().unwrap()]);
        let (status, log) = run_to_end(episode(&args));
        assert_eq!(status.code(), Some(1), "{args:?}: {log}");
        assert_one_error_line(&log, &[says]);
        assert!(!out.exists(), "{args:?}: nothing written");
    }
}
