//! `pgcem episode` shows its progress: plain lines on stderr when it is a file or a
//! pipe (CI, logs), a live bar when it is a terminal (a pseudo-terminal from `script`).

use std::process::Command;

use pgcem_e2e::release_bin;

/// A 0.4 s episode of the prior alone (20 control steps, no rollouts: quick).
fn episode_args(out: &std::path::Path) -> Vec<String> {
    ["episode", "--controller", "policy", "--duration", "0.4", "--seed", "3", "--out"]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
}

#[test]
fn progress_lines_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        Command::new(release_bin("pgcem")).args(episode_args(&dir.path().join("run"))).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "pgcem episode failed: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("episode: plan step")).collect();
    // The first step at once, the last one at the end (the episode is shorter than
    // the 5 s between lines).
    assert_eq!(lines.len(), 2, "progress lines: {lines:?}\n{stderr}");
    assert!(lines[0].starts_with("episode: plan step 1/20 (t = 0.02 s), 0:0"), "{}", lines[0]);
    assert!(lines[1].starts_with("episode: plan step 20/20 (t = 0.40 s), 0:0"), "{}", lines[1]);
    for l in &lines {
        assert!(l.contains(" m, ori err ") && l.ends_with(" deg"), "{l}");
    }
    // The last line's errors are the summary's final errors.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/summary.json")).unwrap()).unwrap();
    let pos = summary["final_pos_err_m"].as_f64().unwrap();
    assert!(lines[1].contains(&format!("pos err {pos:.3} m")), "{} vs {pos}", lines[1]);
}

#[test]
fn a_progress_bar_on_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = vec![release_bin("pgcem").display().to_string()];
    cmd.extend(episode_args(&dir.path().join("run")));
    // util-linux `script`: runs the command on a pseudo-terminal, its output to stdout.
    let out = Command::new("script")
        .args(["--quiet", "--return", "--command", &cmd.join(" "), "/dev/null"])
        .output()
        .expect("util-linux script runs");
    let screen = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "pgcem episode under script failed: {screen}");
    assert!(screen.contains("20/20 plan steps, ETA"), "no bar on the terminal: {screen}");
    assert!(screen.contains("pos err ") && screen.contains(" deg"), "{screen}");
    assert!(!screen.contains("episode: plan step"), "plain lines on a terminal: {screen}");
}
