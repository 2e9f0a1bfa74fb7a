//! Workers take their run from the planner (the handshake's run description): a
//! supervisor needs only `--domains` and the planner's arguments; a worker whose
//! compiled model or prior differs from the planner's is refused with one line
//! naming what differs, and the planner says so too.

use std::path::Path;
use std::time::Duration;

use pgcem_e2e::harness::*;
use pgcem_protocol::ipc::RunId;

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `pgcem episode` on the iceoryx2 backend of `run` with one domain (the worker is
/// started by hand), `extra` arguments after the common ones.
fn planner_cmd(run: &RunId, out: &Path, extra: &[&str]) -> std::process::Command {
    let mut args =
        vec!["--backend", "iceoryx2", "--run-id", run.as_str(), "--domains", "1", "--duration", "0.1"];
    let out = s(out);
    args.extend(["--out", &out]);
    args.extend(extra);
    episode(&args)
}

fn planner_on(run: &RunId, out: &Path, extra: &[&str]) -> Running {
    Running::start(planner_cmd(run, out, extra))
}

/// Runs a hand-started worker of domain 0 with `worker_args` against a planner with
/// `planner_args`; both must fail. Returns (worker status and log, planner log).
fn refused(worker_args: &[&str], planner_args: &[&str]) -> (std::process::ExitStatus, String, String) {
    let dir = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let mut worker_cmd = worker_of_domain_0(&run, "60");
    worker_cmd.args(["--threads", "1"]).args(worker_args);
    let worker = Running::start(worker_cmd);
    let planner = planner_on(&run, &dir.path().join("out"), planner_args);
    let (planner_status, planner_log) = planner.finish();
    let (worker_status, worker_log) = worker.finish();
    assert!(!planner_status.success(), "the planner ran with a refused worker:\n{planner_log}");
    assert!(wait_no_run_files(&run, Duration::from_secs(10)).is_empty(), "run files left");
    (worker_status, worker_log, planner_log)
}

#[test]
fn a_worker_that_compiled_another_object_is_refused_with_one_line() {
    let (status, worker_log, planner_log) =
        refused(&["--object", "cube"], &["--controller", "cem", "--risk", "nominal", "--object", "prism"]);
    assert_eq!(status.code(), Some(2), "{worker_log}");
    let line = worker_log.lines().find(|l| l.contains("error:")).expect("the worker says why");
    assert!(line.contains("model mismatch") && line.contains("prism") && line.contains("cube"), "{line}");
    assert!(planner_log.contains("refused the run: model mismatch"), "{planner_log}");
}

#[test]
fn a_worker_with_another_prior_is_refused_with_one_line() {
    let repo = pgcem_e2e::repo_root();
    let other = s(&repo.join("assets/policy/push_prism_bc1.safetensors"));
    let (status, worker_log, planner_log) =
        refused(&["--policy", &other], &["--controller", "pg-cem", "--risk", "nominal"]);
    assert_eq!(status.code(), Some(2), "{worker_log}");
    let line = worker_log.lines().find(|l| l.contains("error:")).expect("the worker says why");
    assert!(line.contains("prior mismatch") && line.contains("push_prism_bc1.safetensors"), "{line}");
    assert!(line.contains("push_prism.safetensors"), "the planner's prior is named: {line}");
    assert!(planner_log.contains("refused the run: prior mismatch"), "{planner_log}");
}

#[test]
fn a_worker_loads_a_user_object_from_the_path_the_planner_names() {
    // A copy of the prism as a user file, named relative to the planner's folder only.
    let dir = tempfile::tempdir().unwrap();
    let repo = pgcem_e2e::repo_root();
    std::fs::copy(repo.join("assets/objects/prism.xml"), dir.path().join("my_prism.xml")).unwrap();
    let run = RunId::unique();
    let mut worker_cmd = worker_of_domain_0(&run, "60");
    worker_cmd.args(["--threads", "1"]).current_dir("/");
    let worker = Running::start(worker_cmd);
    let out = dir.path().join("out");
    let extra = ["--risk", "nominal", "--controller", "cem", "--object", "my_prism.xml"];
    let mut planner_cmd = planner_cmd(&run, &out, &extra);
    planner_cmd.current_dir(dir.path());
    let (status, log) = Running::start(planner_cmd).finish();
    assert!(status.success(), "{log}");
    let (worker_status, worker_log) = worker.finish();
    assert!(worker_status.success(), "{worker_log}");
    assert!(summary_json(&out)["object"].as_str().unwrap().ends_with("my_prism.xml"));
}

#[test]
fn a_supervisor_needs_only_domains_and_the_planners_arguments() {
    // pg-cem with the planner's default prior, workers given no object and no prior, and
    // the flags the supervisor sets itself repeated after `--`.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cfg = small_config(dir.path(), "");
    let run = RunId::unique();
    let args = [
        "--controller",
        "pg-cem",
        "--risk",
        "average",
        "--duration",
        "0.1",
        "--config",
        &s(&cfg),
        "--backend",
        "iceoryx2",
        "--domains",
        "2",
        "--out",
        &s(&out),
    ];
    let (status, log) = run_to_end(supervise(&run, 2, &args));
    assert!(status.success(), "{log}");
    let summary = summary_json(&out);
    assert_eq!(summary["controller"], "pg-cem");
    assert_eq!(summary["backend"], "iceoryx2");
    assert_eq!(summary["domains"], 2);
    assert_no_run_files(&run);
}

#[test]
fn a_supervisor_refuses_bad_planner_arguments_before_it_starts_anything() {
    let run = RunId::unique();
    // The default config's nominal risk plans in one domain only.
    let (status, log) = run_to_end(supervise(&run, 2, &["--controller", "cem"]));
    assert_eq!(status.code(), Some(64), "{log}");
    assert!(log.contains("randomization.risk") && log.contains("--risk"), "{log}");
    assert!(log.contains("nothing was started") && !log.contains("started 2 workers"), "{log}");
    assert_no_run_files(&run);
}

#[test]
fn a_worker_started_for_another_sharding_is_refused_with_one_line() {
    let (status, worker_log, planner_log) =
        refused(&["--shard", "0", "--shards", "2"], &["--controller", "cem", "--risk", "nominal"]);
    assert_eq!(status.code(), Some(2), "{worker_log}");
    let line = worker_log.lines().find(|l| l.contains("error:")).expect("the worker says why");
    assert!(line.contains("shard mismatch") && line.contains("into 1 shards"), "{line}");
    assert!(planner_log.contains("refused the run: shard mismatch"), "{planner_log}");
}
