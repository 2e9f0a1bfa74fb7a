//! Full closed-loop episodes with the real binaries: `pgcem episode` and D
//! `pgcem-worker` processes under `deploy/supervise.sh`, over iceoryx2 and over
//! Zenoh on loopback TCP.
//!
//! The binaries come from [`pgcem_e2e::release_bin`] (built on first use). The
//! controller is `cem` unless a test names another (`pg-cem` uses the shipped prior).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pgcem_planner::mcap_log::read_topic;
use pgcem_planner::summary::EpisodeSummary;
use pgcem_protocol::ipc::{run_files, RunId};
use pgcem_worker::assets::default_policy_path;

use pgcem_e2e::harness::free_tcp_port;
use pgcem_e2e::{release_bin as bin, release_dir, repo_root as repo};

/// The supervisor's arguments for a transport: none for iceoryx2, `--transport
/// zenoh --port <free port>` for Zenoh.
fn transport_args(transport: &str) -> Vec<String> {
    match transport {
        "iceoryx2" => Vec::new(),
        other => vec!["--transport".into(), other.into(), "--port".into(), free_tcp_port().to_string()],
    }
}

fn episode_args(out: &Path, duration: &str) -> Vec<String> {
    controller_episode_args("cem", out, duration)
}

fn controller_episode_args(controller: &str, out: &Path, duration: &str) -> Vec<String> {
    [
        "--controller",
        controller,
        "--risk",
        "average",
        "--object",
        "prism",
        "--seed",
        "11",
        "--duration",
        duration,
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

fn supervise(run: &RunId, domains: &str, planner_args: &[String]) -> Command {
    supervise_with(run, domains, "1", "1", &[], planner_args)
}

/// `deploy/supervise.sh` with `shards` workers per domain, `threads` rollout
/// threads per worker and the supervisor arguments `extra` (e.g. the transport).
/// The workers take the object and the prior from the planner.
fn supervise_with(
    run: &RunId,
    domains: &str,
    shards: &str,
    threads: &str,
    extra: &[String],
    planner_args: &[String],
) -> Command {
    bin("pgcem");
    bin("pgcem-worker");
    let mut c = Command::new("bash");
    c.arg(repo().join("deploy/supervise.sh"))
        .args(["--domains", domains, "--workers-per-domain", shards, "--run-id", run.as_str()])
        .args(["--threads", threads])
        .args(extra)
        .arg("--")
        .args(planner_args)
        .env("PGCEM_BIN_DIR", release_dir());
    c
}

fn read_summary(dir: &Path) -> EpisodeSummary {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is a valid EpisodeSummary")
}

#[test]
fn an_episode_through_the_supervisor_writes_a_summary_and_a_readable_mcap() {
    let out = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let output = supervise(&run, "2", &episode_args(out.path(), "0.3")).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("summary:") && stdout.contains("mcap:"), "{stdout}");
    let s = read_summary(out.path());
    assert_eq!((s.controller.as_str(), s.domains, s.backend.as_str()), ("cem", 2, "iceoryx2"));
    assert_eq!(s.plan_steps, 15);
    assert!(s.lost_domains.is_empty());
    let steps = read_topic(out.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    assert_eq!(steps.len(), 15, "one /plan/step message per plan step");
    assert_eq!(steps[0].json["domain_cost_mean"].as_array().unwrap().len(), 2);
    let summaries = read_topic(out.path().join("plan.mcap"), Some("/episode/summary")).unwrap();
    assert_eq!(summaries.len(), 1);
    // The binaries run this build's engine and record it (summary, /episode/summary, MCAP header).
    let engine = pgcem_worker::engine();
    assert_eq!(s.engine, engine, "the binaries in target/release run another engine than this test");
    assert_eq!(summaries[0].json["engine"], engine.as_str());
    let mcap = std::fs::read(out.path().join("plan.mcap")).unwrap();
    assert!(mcap.windows(engine.len()).any(|w| w == engine.as_bytes()), "MCAP header lacks {engine}");
    assert!(run_files(&run).is_empty(), "shared-memory files left: {:?}", run_files(&run));
}

/// Fields of a `/plan/step` record that measure time or name processes.
const TIMING_FIELDS: [&str; 4] = ["domain_compute_ms", "domain_worker_pid", "ipc_ms", "plan_ms"];

/// Runs `controller` for 0.2 s on 2 domains twice, through the supervisor over
/// `transport` with `shards` workers per domain of `ipc_threads` rollout threads each
/// and in process with `local_threads`, and checks the two episodes are the same:
/// every step, every non-timing field.
fn same_episode_on_both_backends(
    transport: &str,
    controller: &str,
    shards: &str,
    ipc_threads: &str,
    local_threads: &str,
) {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let policy = default_policy_path();
    // A generous worker deadline: on a loaded machine a first batch may take seconds.
    let cfg = a.path().join("generous.toml");
    std::fs::write(&cfg, "[runtime]\nworker_deadline_ms = 60000\n").unwrap();
    let args = |dir: &Path| {
        let mut v = controller_episode_args(controller, dir, "0.2");
        for (flag, path) in [("--policy", &policy), ("--config", &cfg)] {
            v.extend([flag.to_string(), path.display().to_string()]);
        }
        v
    };
    let ipc = supervise_with(&run, "2", shards, ipc_threads, &transport_args(transport), &args(a.path()))
        .output()
        .unwrap();
    assert!(ipc.status.success(), "{}", String::from_utf8_lossy(&ipc.stderr));
    let local = Command::new(bin("pgcem"))
        .arg("episode")
        .args(args(b.path()))
        .args(["--domains", "2", "--backend", "in-process", "--threads", local_threads])
        .output()
        .unwrap();
    assert!(local.status.success(), "{}", String::from_utf8_lossy(&local.stderr));
    let (sa, sb) = (read_summary(a.path()), read_summary(b.path()));
    assert_eq!((sa.controller.as_str(), sb.controller.as_str()), (controller, controller));
    assert_eq!((sa.backend.as_str(), sb.backend.as_str()), (transport, "in-process"));
    // Same seed, same samples, same per-sample costs: the same trajectory, bit for bit.
    assert_eq!(sa.plan_steps, 10);
    assert_eq!(sa.plan_steps, sb.plan_steps);
    assert_eq!(sa.total_cost, sb.total_cost);
    assert_eq!(sa.final_pos_err_m, sb.final_pos_err_m);
    assert_eq!(sa.pos_err_trace, sb.pos_err_trace);
    let steps_a = read_topic(a.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    let steps_b = read_topic(b.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    assert_eq!(steps_a.len(), 10, "one /plan/step message per plan step");
    assert_eq!(steps_a.len(), steps_b.len());
    for (k, (x, y)) in steps_a.iter().zip(&steps_b).enumerate() {
        let (mut x, mut y) = (x.json.clone(), y.json.clone());
        let (xo, yo) = (x.as_object_mut().unwrap(), y.as_object_mut().unwrap());
        for f in TIMING_FIELDS {
            assert!(xo.remove(f).is_some() && yo.remove(f).is_some(), "step {k}: no field {f}");
        }
        assert!(xo.len() >= 20, "step {k}: only {} fields left to compare", xo.len());
        assert_eq!(x, y, "{controller}: step {k} differs between the backends");
    }
    if controller != "cem" {
        assert!(steps_a.iter().all(|s| s.json["policy_mean"].is_array()), "{controller} logs the prior");
        let positive = |v: &serde_json::Value| {
            v.as_array()
                .is_some_and(|a| a.len() == 7 && a.iter().all(|x| x.as_f64().is_some_and(|x| x > 0.0)))
        };
        for field in ["policy_std", "policy_std_pre_squash"] {
            assert!(steps_a.iter().all(|s| positive(&s.json[field])), "{controller}: {field} not logged");
        }
    }
}

#[test]
fn in_process_and_iceoryx2_backends_give_the_same_episode() {
    same_episode_on_both_backends("iceoryx2", "cem", "1", "1", "1");
}

#[test]
fn pg_cem_gives_the_same_episode_on_both_backends_and_any_thread_count() {
    // With a prior the rollouts batch the prior per thread: 2 threads per worker
    // against 1 in process.
    same_episode_on_both_backends("iceoryx2", "pg-cem", "1", "2", "1");
}

#[test]
fn pg_cem_gives_the_same_episode_over_zenoh_as_in_process() {
    // Workers and planner in separate processes on loopback TCP, two workers per
    // domain: the same bits as the in-process (and so the iceoryx2) episode.
    same_episode_on_both_backends("zenoh", "pg-cem", "2", "1", "2");
}

#[test]
fn pg_cem_gives_the_same_episode_with_the_samples_sharded_over_two_workers_per_domain() {
    same_episode_on_both_backends("iceoryx2", "pg-cem", "2", "1", "2");
}

/// Starts a 2-domain episode over `transport`, SIGKILLs worker 1 once planning is
/// under way, and returns (exit status, stderr, output folder).
fn episode_with_a_killed_worker(
    transport: &str,
    strict: bool,
) -> (std::process::ExitStatus, String, tempfile::TempDir) {
    let out = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let mut args = episode_args(out.path(), "2.0");
    let cfg = out.path().join("runtime.toml");
    // Strict: stop at the loss. Otherwise a batch deadline (60 s) far beyond any plan
    // step, so only the liveness check can find the loss in time.
    let runtime = if strict {
        "on_worker_loss = \"stop\"\nworker_deadline_ms = 2000"
    } else {
        "worker_deadline_ms = 60000"
    };
    std::fs::write(&cfg, format!("[runtime]\n{runtime}\n")).unwrap();
    args.extend(["--config".to_string(), cfg.display().to_string()]);
    let mut child = supervise_with(&run, "2", "1", "1", &transport_args(transport), &args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut log = String::new();
    let mut pids: Vec<u32> = Vec::new();
    let mut line = String::new();
    while err.read_line(&mut line).unwrap() > 0 {
        log.push_str(&line);
        if let Some(rest) = line.split("(pids ").nth(1) {
            pids = rest
                .trim_end()
                .trim_end_matches(')')
                .split_whitespace()
                .map(|p| p.parse().unwrap())
                .collect();
        }
        if line.contains("all workers are ready") {
            break;
        }
        line.clear();
    }
    assert_eq!(pids.len(), 2, "worker pids not found in the supervisor's log:\n{log}");
    // let a few plan steps run, then kill domain 1's worker
    std::thread::sleep(Duration::from_millis(1500));
    let killed_at = Instant::now();
    Command::new("kill").args(["-KILL", &pids[1].to_string()]).status().unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    log.push_str(&rest);
    let status = child.wait().unwrap();
    assert!(killed_at.elapsed() < Duration::from_secs(120));
    assert!(run_files(&run).is_empty(), "shared-memory files left: {:?}", run_files(&run));
    (status, log, out)
}

#[test]
fn a_killed_worker_is_dropped_and_the_episode_finishes_on_the_other_domain() {
    a_killed_worker_is_dropped("iceoryx2");
}

#[test]
fn a_killed_remote_worker_is_dropped_over_zenoh_and_the_episode_finishes() {
    // Zenoh's liveliness token of the SIGKILLed worker goes with its TCP link.
    let log = a_killed_worker_is_dropped("zenoh");
    assert!(log.contains("worker process") && log.contains("died"), "{log}");
}

fn a_killed_worker_is_dropped(transport: &str) -> String {
    let (status, log, out) = episode_with_a_killed_worker(transport, false);
    assert!(status.success(), "{log}");
    let s = read_summary(out.path());
    assert_eq!(s.lost_domains, vec![1], "{log}");
    assert_eq!(s.plan_steps, 100);
    // the MCAP log is complete and readable, and later steps carry one domain only
    let steps = read_topic(out.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    assert_eq!(steps.len(), 100);
    assert_eq!(steps.last().unwrap().json["domain_cost_mean"].as_array().unwrap().len(), 1);
    // The loss is found by the liveness check (the worker's shared memory node, or its
    // Zenoh token, is gone), not by the 60 s batch deadline: no plan step waited for it.
    let slowest = steps.iter().map(|s| s.json["plan_ms"].as_f64().unwrap()).fold(0.0, f64::max);
    assert!(slowest < 30_000.0, "a plan step took {slowest} ms: the loss waited for the deadline\n{log}");
    assert!(!log.contains("missed the deadline"), "{log}");
    log
}

#[test]
fn with_the_strict_switch_a_killed_worker_stops_the_episode_with_a_clear_error() {
    a_killed_worker_stops_a_strict_episode("iceoryx2");
}

#[test]
fn with_the_strict_switch_a_killed_zenoh_worker_stops_the_episode_with_a_clear_error() {
    a_killed_worker_stops_a_strict_episode("zenoh");
}

fn a_killed_worker_stops_a_strict_episode(transport: &str) {
    let (status, log, out) = episode_with_a_killed_worker(transport, true);
    assert!(!status.success(), "{log}");
    assert!(log.contains("worker of domain 1 is gone"), "{log}");
    // what was planned before the loss is still readable
    let steps = read_topic(out.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    assert!(!steps.is_empty() && steps.len() < 100);
}

/// Stops a 20 s episode under the supervisor once planning is under way: with
/// `terminal_ctrl_c`, SIGINT to the supervisor's whole process group, as a
/// terminal's Ctrl-C sends it; otherwise SIGTERM to the supervisor alone.
fn interrupted_episode(terminal_ctrl_c: bool) {
    use std::os::unix::process::CommandExt;
    let out = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let mcap = out.path().join("plan.mcap");
    let mut command = supervise(&run, "2", &episode_args(out.path(), "20"));
    // A shell started in the background (nohup, `cmd &` in a script) ignores SIGINT, and
    // bash cannot trap a signal ignored at its start: give the supervisor a terminal's
    // default disposition, as an interactive shell would.
    // SAFETY: `signal` is async-signal-safe, as `pre_exec` requires.
    unsafe {
        command.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let mut child = command.process_group(0).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    // Wait until planning is under way: the first steps are flushed to the log.
    let t0 = Instant::now();
    while read_topic(&mcap, Some("/plan/step")).map_or(true, |s| s.len() < 3) {
        assert!(t0.elapsed() < Duration::from_secs(120), "no plan steps logged");
        std::thread::sleep(Duration::from_millis(100));
    }
    let (signal, target) = if terminal_ctrl_c {
        ("-INT", format!("-{}", child.id()))
    } else {
        ("-TERM", child.id().to_string())
    };
    assert!(Command::new("kill").args([signal, "--", &target]).status().unwrap().success());
    let log = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
    let status = child.wait().unwrap();
    // The planner ends by itself at its next control step with an error, which
    // the supervisor passes on (a planner killed by the signal would give 143).
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(log.contains("interrupted at control step"), "{log}");
    if terminal_ctrl_c {
        // The terminal's SIGINT never reaches the workers (sessions of their own):
        // they end on the planner's shutdown, not under a planner still planning.
        assert!(!log.contains("exiting (termination signal)"), "{log}");
    }
    let steps = read_topic(&mcap, Some("/plan/step")).unwrap();
    assert!(steps.len() >= 3 && steps.len() < 1000, "{} steps", steps.len());
    // Finished, not just flushed: the file ends with the MCAP magic after its footer.
    let bytes = std::fs::read(&mcap).unwrap();
    assert!(bytes.ends_with(b"\x89MCAP0\r\n"), "plan.mcap was not finished");
    assert!(!out.path().join("summary.json").exists(), "no summary for an interrupted episode");
    assert!(run_files(&run).is_empty(), "shared-memory files left: {:?}", run_files(&run));
}

#[test]
fn sigterm_to_the_supervisor_ends_the_episode_with_a_finished_mcap() {
    interrupted_episode(false);
}

#[test]
fn ctrl_c_in_the_terminal_ends_the_episode_with_a_finished_mcap() {
    interrupted_episode(true);
}

#[test]
fn a_missing_config_file_is_refused_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    let output = Command::new(bin("pgcem"))
        .args(["episode", "--config"])
        .arg(&missing)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line, no backtrace: {stderr}");
    assert!(lines[0].starts_with("error: ") && lines[0].contains(&missing.display().to_string()), "{stderr}");
    assert_eq!(lines[0].matches("os error 2").count(), 1, "the cause is named once: {stderr}");
}

#[test]
fn a_push_t_pg_cem_episode_through_the_supervisor_is_the_in_process_episode() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let run = RunId::unique();
    let cfg = a.path().join("generous.toml");
    std::fs::write(&cfg, "[runtime]\nworker_deadline_ms = 60000\n").unwrap();
    let args = |dir: &Path| -> Vec<String> {
        ["--task", "pusht", "--controller", "pg-cem", "--risk", "average", "--seed", "5", "--duration", "0.4"]
            .iter()
            .map(|s| s.to_string())
            .chain(["--config".into(), cfg.display().to_string(), "--out".into(), dir.display().to_string()])
            .collect()
    };
    let ipc = supervise(&run, "2", &args(a.path())).output().unwrap();
    assert!(ipc.status.success(), "{}", String::from_utf8_lossy(&ipc.stderr));
    let local = Command::new(bin("pgcem"))
        .arg("episode")
        .args(args(b.path()))
        .args(["--domains", "2", "--backend", "in-process", "--threads", "1"])
        .output()
        .unwrap();
    assert!(local.status.success(), "{}", String::from_utf8_lossy(&local.stderr));
    let (sa, sb) = (read_summary(a.path()), read_summary(b.path()));
    assert_eq!((sa.backend.as_str(), sb.backend.as_str(), sa.domains), ("iceoryx2", "in-process", 2));
    assert_eq!((sa.object.label(), sa.plan_steps), ("tblock".to_string(), 20));
    assert_eq!(sa.total_cost, sb.total_cost, "the same Push-T episode on both backends");
    assert_eq!(sa.pos_err_trace, sb.pos_err_trace);
    // The log names the task, and its scene holds the pusher and the T's two boxes.
    let setup = read_topic(a.path().join("plan.mcap"), Some("/episode/setup")).unwrap();
    assert_eq!(setup[0].json["task"], "pusht");
    let scene = read_topic(a.path().join("plan.mcap"), Some("/scene/entities")).unwrap();
    let ids: Vec<&str> =
        scene[0].json["entities"].as_array().unwrap().iter().filter_map(|e| e["id"].as_str()).collect();
    for id in ["pusher", "block_bar", "block_stem"] {
        assert!(ids.contains(&id), "no {id} in the scene: {ids:?}");
    }
    let steps = read_topic(a.path().join("plan.mcap"), Some("/plan/step")).unwrap();
    assert_eq!(steps[0].json["control"].as_array().unwrap().len(), 2, "Push-T's actions have 2 values");
    // PG-CEM with the task's own shipped prior (no --policy): its mean is logged every step.
    assert!(steps.iter().all(|s| s.json["policy_mean"].as_array().is_some_and(|m| m.len() == 2)));
}

#[test]
fn a_wall_clock_episode_runs_under_the_supervisor_with_two_workers_and_in_process() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let run = RunId::unique();
    let args = |dir: &Path| -> Vec<String> {
        ["--clock", "wall", "--controller", "cem", "--risk", "average", "--duration", "1", "--seed", "4"]
            .iter()
            .map(|s| s.to_string())
            .chain(["--out".into(), dir.display().to_string()])
            .collect()
    };
    let ipc = supervise(&run, "2", &args(a.path())).output().unwrap();
    assert!(ipc.status.success(), "{}", String::from_utf8_lossy(&ipc.stderr));
    assert!(
        String::from_utf8_lossy(&ipc.stdout).contains("wall clock: "),
        "the summary line of the wall clock"
    );
    let local = Command::new(bin("pgcem"))
        .arg("episode")
        .args(args(b.path()))
        .args(["--domains", "2", "--backend", "in-process"])
        .output()
        .unwrap();
    assert!(local.status.success(), "{}", String::from_utf8_lossy(&local.stderr));
    for (dir, backend) in [(a.path(), "iceoryx2"), (b.path(), "in-process")] {
        let s = read_summary(dir);
        assert_eq!((s.backend.as_str(), s.domains, s.plan_steps), (backend, 2, 50));
        let rt = s.realtime.unwrap_or_else(|| panic!("{backend}: no wall-clock figures"));
        assert!(rt.plans >= 1 && s.wall_s >= 1.0, "{backend}: {rt:?}");
        let steps = read_topic(dir.join("plan.mcap"), Some("/plan/step")).unwrap();
        assert_eq!(steps.len() as u64, rt.plans, "{backend}");
        assert!(steps.iter().all(|m| m.json["realtime"]["latency_ms"].as_f64().is_some()), "{backend}");
        if backend == "iceoryx2" {
            let pids = steps[0].json["domain_worker_pid"].as_array().unwrap();
            assert!(pids.len() == 2 && pids[0] != pids[1], "two worker processes: {pids:?}");
        }
    }
}
