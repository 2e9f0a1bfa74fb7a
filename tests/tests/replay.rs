//! `pgcem replay DIR/plan.mcap --step K` against logs of real episodes: the
//! re-planned action equals the logged one bit for bit, for an in-process and an
//! iceoryx2 run, and a log that cannot be replayed says what it lacks.

use std::path::Path;
use std::process::Command;

use pgcem_e2e::harness::{assert_one_error_line, bin, episode, run_to_end};

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// PG-CEM with two iterations per step, N = 16, T = 5, randomized over 2 domains.
fn config(dir: &Path) -> String {
    let path = dir.join("replay.toml");
    std::fs::write(
        &path,
        "[planner]\nn_samples = 16\nn_elites = 4\niterations = 2\nhorizon_s = 0.1\n\n\
         [randomization]\ndomains = 2\nrisk = \"cvar\"\n",
    )
    .unwrap();
    s(&path)
}

fn replay(mcap: &Path, step: u64, extra: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(bin("pgcem"))
        .args(["replay", &s(mcap), "--step", &step.to_string(), "--threads", "1"])
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn assert_reproduced(mcap: &Path, steps: &[u64]) {
    for &k in steps {
        let (code, stdout, stderr) = replay(mcap, k, &[]);
        assert_eq!(code, Some(0), "step {k}: {stdout}{stderr}");
        assert!(stdout.contains(&format!("step {k}: reproduced the logged action bit for bit")), "{stdout}");
    }
}

#[test]
fn replay_reproduces_logged_steps_of_an_in_process_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "pg-cem",
        "--config",
        &config(dir.path()),
        "--seed",
        "4",
        "--duration",
        "0.2",
        "--threads",
        "1",
        "--out",
        &s(&out),
    ]));
    assert!(st.success(), "{log}");
    // the first step (no warm start yet), a middle one and the last
    assert_reproduced(&out.join("plan.mcap"), &[0, 5, 9]);
}

#[test]
fn replay_reproduces_logged_steps_of_an_iceoryx2_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "pg-cem",
        "--config",
        &config(dir.path()),
        "--seed",
        "6",
        "--duration",
        "0.2",
        "--backend",
        "iceoryx2",
        "--out",
        &s(&out),
    ]));
    assert!(st.success(), "{log}");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"backend\": \"iceoryx2\""), "{summary}");
    assert_reproduced(&out.join("plan.mcap"), &[3, 8]);
}

#[test]
fn replay_says_what_a_log_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "pg-cem",
        "--config",
        &config(dir.path()),
        "--duration",
        "0.06",
        "--threads",
        "1",
        "--out",
        &s(&out),
    ]));
    assert!(st.success(), "{log}");
    let mcap = out.join("plan.mcap");
    let (code, _, stderr) = replay(&mcap, 7, &[]);
    assert_eq!(code, Some(1));
    assert_one_error_line(&stderr, &["has no plan step 7", "it holds steps 0 to 2"]);

    let other = bin("pgcem").parent().unwrap().join("../../assets/policy/push_prism_bc1.safetensors");
    let (code, _, stderr) = replay(&mcap, 1, &["--policy", &s(&other)]);
    assert_eq!(code, Some(1));
    assert_one_error_line(&stderr, &["policy", "pass the episode's --policy"]);

    // a log written without the replay inputs (as before replay existed)
    let bare = dir.path().join("bare.mcap");
    {
        let mut logger = pgcem_planner::mcap_log::McapLogger::create(&bare).unwrap();
        logger.log_step(&pgcem_planner::mcap_log::StepRecord::default()).unwrap();
        logger.finish().unwrap();
    }
    let (code, _, stderr) = replay(&bare, 0, &[]);
    assert_eq!(code, Some(1));
    assert_one_error_line(&stderr, &["lacks the episode setup"]);
}
