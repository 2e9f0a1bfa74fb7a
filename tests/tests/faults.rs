//! Fault injection with the real binaries (`pgcem`, `pgcem-worker`,
//! `deploy/supervise.sh`): killed and stopped processes, a second run on a live
//! run id, a full disk, oversized and bad inputs. Every case checks the exit
//! code, the message, the outputs and that no shared-memory file of its run is
//! left. Episodes are sub-second with N = 16, T = 5 (`harness::small_config`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use pgcem_e2e::harness::*;
use pgcem_planner::mcap_log::read_topic;
use pgcem_protocol::ipc::RunId;

const LONG: Duration = Duration::from_secs(60);

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `--controller cem --risk average --seed 5 --config CFG --duration D --out OUT`.
fn cem_args(cfg: &Path, duration: &str, out: &Path) -> Vec<String> {
    ["--controller", "cem", "--risk", "average", "--seed", "5", "--config", &s(cfg), "--duration", duration]
        .iter()
        .map(|a| a.to_string())
        .chain(["--out".to_string(), s(out)])
        .collect()
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// The controls of every `/plan/step` of a log.
fn controls(mcap: &Path) -> Vec<serde_json::Value> {
    read_topic(mcap, Some("/plan/step")).unwrap().into_iter().map(|m| m.json["control"].clone()).collect()
}

// ---- defect 1: a second run on a live run id ----

#[test]
fn a_second_run_on_a_live_run_id_is_refused_and_the_first_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let (a, b, base) = (dir.path().join("A"), dir.path().join("B"), dir.path().join("base"));
    let run = RunId::unique();
    let a_args = cem_args(&cfg, "1.5", &a);
    let first = Running::start(supervise(&run, 2, &strs(&a_args)));
    wait_for_steps(&a.join("plan.mcap"), 3, LONG, &first);
    let a_workers = worker_pids(&first.log());

    let b_args = cem_args(&cfg, "0.3", &b);
    let (b_status, b_log) = run_to_end(supervise(&run, 2, &strs(&b_args)));
    let (a_status, a_log) = first.finish();
    assert!(a_status.success(), "the first run must finish: {a_log}");
    assert!(!b_status.success(), "the second run on a live run id must be refused: {b_log}");
    assert!(b_log.contains("in use"), "the refusal says why: {b_log}");
    assert!(!b.join("summary.json").exists(), "the refused run wrote no summary");

    // A only ever heard its own workers and ran exactly the deterministic episode.
    let sa = summary_json(&a);
    assert_eq!(sa["lost_domains"], serde_json::json!([]), "{a_log}");
    for step in read_topic(a.join("plan.mcap"), Some("/plan/step")).unwrap() {
        for pid in step.json["domain_worker_pid"].as_array().unwrap() {
            assert!(
                a_workers.contains(&(pid.as_u64().unwrap() as u32)),
                "foreign worker {pid} in A: {a_log}"
            );
        }
    }
    let base_args = cem_args(&cfg, "1.5", &base);
    let mut local = strs(&base_args);
    local.extend(["--domains", "2", "--backend", "in-process", "--threads", "1"]);
    let (st, log) = run_to_end(episode(&local));
    assert!(st.success(), "{log}");
    assert_eq!(controls(&a.join("plan.mcap")), controls(&base.join("plan.mcap")), "A left the baseline");
    assert_no_run_files(&run);
}

#[test]
fn a_worker_started_by_hand_on_a_live_domain_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunId::unique();
    let worker = |timeout: &str| worker_of_domain_0(&run, timeout);
    let first = Running::start(worker("20"));
    // the first worker is up once its node exists
    let t0 = std::time::Instant::now();
    while pgcem_protocol::ipc::run_files(&run).is_empty() && t0.elapsed() < LONG {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let (status, log) = run_to_end(worker("1"));
    signal("-TERM", first.pid());
    let (_, first_log) = first.finish();
    drop(dir);
    assert!(!status.success(), "{log}");
    assert!(log.contains("in use") && log.contains("domain 0"), "{log}\nfirst worker: {first_log}");
    assert_no_run_files(&run);
}

// ---- defect 2: orphans and leaked files ----

#[test]
fn a_killed_supervisor_takes_its_planner_and_workers_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("out");
    let run = RunId::unique();
    let args = cem_args(&cfg, "30", &out);
    let mut sup = Running::start(supervise(&run, 2, &strs(&args)));
    wait_for_steps(&out.join("plan.mcap"), 3, LONG, &sup);
    let children = children_of(sup.pid());
    assert_eq!(children.len(), 3, "two workers and the planner: {children:?}\n{}", sup.log());
    signal("-KILL", sup.pid());
    sup.wait_exit();
    // Not `finish` first: orphans would keep the supervisor's stderr open.
    let left = wait_gone(&children, Duration::from_secs(10));
    if !left.is_empty() {
        fail_and_kill(&children, Some(&run), format!("orphans left running: {left:?}\n{}", sup.log()));
    }
    let (_, log) = sup.finish();
    assert!(log.contains("interrupted at control step"), "the planner ended its episode: {log}");
    assert_no_run_files(&run);
    // the planner ended its log properly on the way out
    assert!(logged_steps(&out.join("plan.mcap")) >= 3);
}

#[test]
fn a_worker_that_never_sees_a_planner_gives_up_and_leaves_no_files() {
    let run = RunId::unique();
    let (status, log) = run_to_end(worker_of_domain_0(&run, "0.3"));
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(log.contains("no planner joined run"), "{log}");
    assert_no_run_files(&run);
}

// ---- process faults that already worked: one harness, one case each ----

enum Fault {
    KillWorker,
    StopWorker,
    KillPlanner,
    TermSupervisor,
}

struct Outcome {
    code: Option<i32>,
    log: String,
    out: tempfile::TempDir,
}

/// A 2-domain episode under the supervisor; once 3 steps are logged the fault
/// is injected. Checks that every process of the run is gone and no file is left.
fn episode_with(fault: Fault, duration: &str) -> Outcome {
    episode_over(&[], fault, duration)
}

/// [`episode_with`] over Zenoh on loopback TCP.
fn zenoh_episode_with(fault: Fault, duration: &str) -> Outcome {
    let transport = ["--transport", "zenoh", "--port", &free_tcp_port().to_string()].map(String::from);
    episode_over(&transport, fault, duration)
}

fn episode_over(supervisor_args: &[String], fault: Fault, duration: &str) -> Outcome {
    let out = tempfile::tempdir().unwrap();
    let cfg = small_config(out.path(), "");
    let run = RunId::unique();
    let args = cem_args(&cfg, duration, out.path());
    let sup = Running::start(supervise_over(&run, 2, supervisor_args, &strs(&args)));
    wait_for_steps(&out.path().join("plan.mcap"), 3, LONG, &sup);
    let children = children_of(sup.pid());
    let workers = worker_pids(&sup.log());
    let planner: Vec<u32> = children.iter().copied().filter(|p| !workers.contains(p)).collect();
    assert_eq!(planner.len(), 1, "{children:?} {workers:?}");
    match fault {
        Fault::KillWorker => signal("-KILL", workers[1]),
        Fault::StopWorker => {
            signal("-STOP", workers[0]);
            std::thread::sleep(Duration::from_millis(1200));
            signal("-CONT", workers[0]);
        }
        Fault::KillPlanner => signal("-KILL", planner[0]),
        Fault::TermSupervisor => signal("-TERM", sup.pid()),
    }
    let (status, log) = sup.finish();
    let left = wait_gone(&children, Duration::from_secs(5));
    if !left.is_empty() {
        fail_and_kill(&children, Some(&run), format!("processes left running: {left:?}\n{log}"));
    }
    assert_no_run_files(&run);
    Outcome { code: status.code(), log, out }
}

#[test]
fn a_killed_worker_is_lost_and_the_episode_finishes_on_the_other_domain() {
    let o = episode_with(Fault::KillWorker, "1.0");
    assert_eq!(o.code, Some(0), "{}", o.log);
    let s = summary_json(o.out.path());
    assert_eq!(s["lost_domains"], serde_json::json!([1]), "{}", o.log);
    assert_eq!(s["plan_steps"], 50);
}

// defect 6
#[test]
fn a_stopped_worker_that_comes_back_is_reported_as_missed_steps_not_lost() {
    a_stopped_worker_comes_back(episode_with(Fault::StopWorker, "1.5"));
}

#[test]
fn a_stopped_zenoh_worker_that_comes_back_is_reported_as_missed_steps_not_lost() {
    // The planner's plans to the stopped worker are dropped, never block the planner.
    a_stopped_worker_comes_back(zenoh_episode_with(Fault::StopWorker, "1.5"));
}

fn a_stopped_worker_comes_back(o: Outcome) {
    assert_eq!(o.code, Some(0), "{}", o.log);
    let s = summary_json(o.out.path());
    assert_eq!(s["lost_domains"], serde_json::json!([]), "domain 0 came back: {}", o.log);
    let missed = s["missed_steps"].as_array().expect("missed_steps per domain");
    assert!(missed[0].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(missed[1], 0, "{s}");
    assert!(!o.log.contains("domain 0 lost"), "{}", o.log);
    assert!(o.log.contains("domain 0 is back"), "{}", o.log);
}

#[test]
fn a_killed_planner_ends_the_run_and_its_workers() {
    a_killed_planner_ends_its_workers(episode_with(Fault::KillPlanner, "30"));
}

#[test]
fn a_killed_planner_ends_its_zenoh_workers() {
    // Its liveliness token goes with its TCP links.
    a_killed_planner_ends_its_workers(zenoh_episode_with(Fault::KillPlanner, "30"));
}

fn a_killed_planner_ends_its_workers(o: Outcome) {
    assert_eq!(o.code, Some(137), "{}", o.log);
    assert!(o.log.contains("exiting (planner is gone)"), "{}", o.log);
    assert!(!o.out.path().join("summary.json").exists());
    assert!(logged_steps(&o.out.path().join("plan.mcap")) >= 3, "flushed steps stay readable");
}

#[test]
fn sigterm_to_the_supervisor_ends_the_episode_with_a_finished_log() {
    let o = episode_with(Fault::TermSupervisor, "30");
    assert_eq!(o.code, Some(1), "{}", o.log);
    assert!(o.log.contains("interrupted at control step"), "{}", o.log);
    assert!(!o.out.path().join("summary.json").exists());
    let bytes = std::fs::read(o.out.path().join("plan.mcap")).unwrap();
    assert!(bytes.ends_with(b"\x89MCAP0\r\n"), "plan.mcap was not finished");
}

#[test]
fn a_planner_facing_a_worker_of_another_protocol_version_stops_with_a_clear_error() {
    use iceoryx2::prelude::SignalHandlingMode;
    use pgcem_protocol::ipc::{IceoryxWorker, Wake};
    use pgcem_protocol::wire::ResultHeader;
    use std::sync::atomic::{AtomicBool, Ordering};
    let run = RunId::unique();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let (forger_run, forger_stop) = (run.clone(), stop.clone());
    // Answers every Hello with a Ready of another protocol version.
    let forger = std::thread::spawn(move || {
        let w = IceoryxWorker::open(&forger_run, 0, SignalHandlingMode::Disabled).unwrap();
        let who = pgcem_e2e::harness::forged_worker_identity();
        while !forger_stop.load(Ordering::Relaxed) {
            if w.wait(Duration::from_millis(20)).unwrap() == Wake::Notified {
                while let Some(plan) = w.receive_plan().unwrap() {
                    let ready = ResultHeader {
                        version: pgcem_protocol::PROTOCOL_VERSION + 1,
                        ..ResultHeader::ready(&who, plan.user_header())
                    };
                    w.publish(&ready, &[], &[]).unwrap();
                }
            }
        }
    });
    let dir = tempfile::tempdir().unwrap();
    let out = s(&dir.path().join("out"));
    let (status, log) = run_to_end(episode(&[
        "--controller",
        "cem",
        "--backend",
        "iceoryx2",
        "--run-id",
        run.as_str(),
        "--domains",
        "1",
        "--duration",
        "0.1",
        "--out",
        &out,
    ]));
    stop.store(true, Ordering::Relaxed);
    forger.join().unwrap();
    assert_eq!(status.code(), Some(1), "{log}");
    assert_one_error_line(&log, &["protocol version mismatch"]);
    assert_no_run_files(&run);
}

// ---- defect 3: sizes beyond the memory budget ----

#[test]
fn an_oversized_sample_count_is_refused_with_the_bytes_it_needs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("big.toml");
    std::fs::write(&cfg, "[planner]\nn_samples = 10000000\n").unwrap();
    // Under a 4 GB address-space limit the unchecked allocation aborts.
    let script = format!(
        "ulimit -v 4000000; exec {} episode --controller cem --config {} --duration 0.1 --out {}",
        s(&bin("pgcem")),
        s(&cfg),
        s(&dir.path().join("out"))
    );
    let (status, log) = run_to_end({
        let mut c = Command::new("bash");
        c.args(["-c", &script]);
        c
    });
    assert_eq!(status.code(), Some(1), "{log}");
    assert_one_error_line(&log, &["planner.n_samples", "bytes", &s(&cfg)]);
}

// ---- defect 4: an interrupted rerun into a used folder ----

#[test]
fn an_interrupted_rerun_into_a_used_folder_leaves_no_stale_summary() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("D");
    let run = |seed: &str, duration: &str| {
        episode(&[
            "--controller",
            "cem",
            "--config",
            &s(&cfg),
            "--seed",
            seed,
            "--duration",
            duration,
            "--out",
            &s(&out),
        ])
    };
    let (st, log) = run_to_end(run("2", "0.06"));
    assert!(st.success(), "{log}");
    assert!(out.join("summary.json").exists());
    let second = Running::start(run("3", "30"));
    // seed 2 logged 3 steps: more means seed 3's log
    wait_for_steps(&out.join("plan.mcap"), 6, LONG, &second);
    signal("-TERM", second.pid());
    let (st, log) = second.finish();
    assert_eq!(st.code(), Some(1), "{log}");
    assert!(!out.join("summary.json").exists(), "seed 2's summary.json survived next to seed 3's log");
    let leftovers: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(leftovers, vec![std::ffi::OsString::from("plan.mcap")], "no temporary files either");
}

// ---- defect 5: a full disk ----

/// python3 with the `mcap` package, if there is one.
fn python_mcap() -> bool {
    Command::new("python3").args(["-c", "import mcap"]).status().is_ok_and(|s| s.success())
}

/// `deploy/read_mcap.py FILE`: (success, stdout + stderr).
fn read_mcap_py(file: &Path) -> (bool, String) {
    let out = Command::new("python3").arg(repo().join("deploy/read_mcap.py")).arg(file).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn a_full_disk_leaves_a_log_that_reads_up_to_its_last_complete_step() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("out");
    // A 32 KB file-size limit stands in for a full disk (no mount needed; the log
    // reaches it after about 5 of the 100 steps, its schemas and first chunks): writes
    // past it fail with EFBIG. No `trap '' XFSZ`: pgcem ignores SIGXFSZ itself, so it
    // reports the write error instead of dying of the signal (issue 43, defect 6).
    let script = format!(
        "ulimit -f 32; exec {} episode --controller cem --config {} --duration 2 --out {}",
        s(&bin("pgcem")),
        s(&cfg),
        s(&out)
    );
    let (status, log) = run_to_end({
        let mut c = Command::new("bash");
        c.args(["-c", &script]);
        c
    });
    assert_eq!(status.code(), Some(1), "killed by a signal? {status:?}: {log}");
    assert_one_error_line(&log, &["plan.mcap", "File too large"]);
    let mcap = out.join("plan.mcap");
    let steps = read_topic(&mcap, Some("/plan/step")).expect("the cut log reads");
    assert!(steps.len() >= 2, "{} steps recovered", steps.len());
    for (i, st) in steps.iter().enumerate() {
        assert_eq!(st.json["step"], i as u64);
    }
    // What a writer that died inside a chunk leaves behind: the chunk's opcode and
    // its placeholder length (u64::MAX). Both readers stop there and keep the rest.
    let mut broken = std::fs::read(&mcap).unwrap();
    broken.push(0x06);
    broken.extend_from_slice(&u64::MAX.to_le_bytes());
    broken.extend_from_slice(&[0u8; 64]);
    let broken_path = dir.path().join("broken.mcap");
    std::fs::write(&broken_path, &broken).unwrap();
    assert_eq!(read_topic(&broken_path, Some("/plan/step")).unwrap().len(), steps.len());
    if python_mcap() {
        for file in [&mcap, &broken_path] {
            let (ok, text) = read_mcap_py(file);
            assert!(ok, "{text}");
            assert!(text.contains(&format!("/plan/step: {} messages", steps.len())), "{text}");
        }
    } else {
        eprintln!("python3 mcap package missing (deploy/setup.sh installs it): read_mcap.py not checked");
    }
}

#[test]
fn the_readers_recover_every_complete_step_of_a_log_cut_anywhere() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("out");
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "cem",
        "--config",
        &s(&cfg),
        "--duration",
        "0.2",
        "--out",
        &s(&out),
    ]));
    assert!(st.success(), "{log}");
    let bytes = std::fs::read(out.join("plan.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    let mut previous = 0;
    let py = python_mcap();
    for k in 1..=24 {
        let len = bytes.len() * k / 24;
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let n = read_topic(&cut, Some("/plan/step")).map_err(|e| format!("cut at {len}: {e}")).unwrap().len();
        assert!(n >= previous, "cut at {len}: {n} steps, fewer than a shorter cut's {previous}");
        previous = n;
        if py {
            let (ok, text) = read_mcap_py(&cut);
            assert!(ok, "cut at {len}: {text}");
            if n > 0 {
                assert!(text.contains(&format!("/plan/step: {n} messages")), "cut at {len}: {text}");
            }
        }
    }
    assert_eq!(previous, 10, "the whole file holds every step");
}

// ---- defect 7: messages for bad inputs ----

#[test]
fn bad_objects_and_durations_are_refused_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = s(&dir.path().join("out"));
    let empty = dir.path().join("empty.xml");
    std::fs::write(&empty, "").unwrap();
    let text = dir.path().join("notes.xml");
    std::fs::write(&text, "hello, not XML\n").unwrap();
    let folder = dir.path().join("objects");
    std::fs::create_dir(&folder).unwrap();
    let missing = dir.path().join("missing.xml");
    for (object, needle) in [
        (&folder, "is a directory"),
        (&missing, "does not exist"),
        (&empty, "is empty"),
        (&text, "not valid XML"),
    ] {
        let (st, log) = run_to_end(episode(&[
            "--controller",
            "cem",
            "--object",
            &s(object),
            "--duration",
            "0.1",
            "--out",
            &out,
        ]));
        assert_eq!(st.code(), Some(1), "{log}");
        assert_one_error_line(&log, &[&s(object), needle]);
        assert!(!log.contains("scene.xml") && !log.contains("line 3"), "internal scene leaked: {log}");
    }
    let (st, log) = run_to_end(episode(&["--controller", "cem", "--duration", "0.001", "--out", &out]));
    assert_eq!(st.code(), Some(1), "{log}");
    assert_one_error_line(&log, &["episode.duration_s", "0.02"]);
}

#[test]
fn bad_config_and_policy_files_are_refused_with_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = s(&dir.path().join("out"));
    let typo = dir.path().join("typo.toml");
    std::fs::write(&typo, "[planner]\nn_sample = 96\n").unwrap();
    let junk = dir.path().join("junk.toml");
    std::fs::write(&junk, [0xff, 0x00, 0x13, 0x37]).unwrap();
    for cfg in [&typo, &junk] {
        let (st, log) = run_to_end(episode(&["--config", &s(cfg), "--duration", "0.1", "--out", &out]));
        assert_eq!(st.code(), Some(1), "{log}");
        assert_one_error_line(&log, &[&s(cfg)]);
    }
    let policy = dir.path().join("policy.safetensors");
    std::fs::write(&policy, b"not a safetensors file at all").unwrap();
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "pg-cem",
        "--policy",
        &s(&policy),
        "--duration",
        "0.1",
        "--out",
        &out,
    ]));
    assert_eq!(st.code(), Some(1), "{log}");
    assert_one_error_line(&log, &[&s(&policy)]);
}

/// The log (`plan.mcap`) of a 0.1 s episode of the prior alone, written under `dir`.
fn short_policy_episode_log(dir: &Path) -> PathBuf {
    let out = dir.join("out");
    let (status, log) =
        run_to_end(episode(&["--controller", "policy", "--duration", "0.1", "--out", &s(&out)]));
    assert!(status.success(), "{log}");
    out.join("plan.mcap")
}

#[test]
fn output_to_a_closed_pipe_ends_the_process_quietly() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let log = short_policy_episode_log(dir.path());
    // The reading end of its stdout is closed before it prints anything.
    let mut child = Command::new(bin("pgcem"))
        .arg("prior-spread")
        .arg(log)
        .arg("--out")
        .arg(dir.path().join("spread.png"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(output.status.signal(), Some(libc::SIGPIPE), "{stderr}");
}

#[test]
fn prior_spread_writes_its_figure_into_a_folder_it_creates() {
    let dir = tempfile::tempdir().unwrap();
    let log = short_policy_episode_log(dir.path());
    let figure = dir.path().join("not").join("yet").join("spread.png");
    let output =
        Command::new(bin("pgcem")).arg("prior-spread").arg(log).arg("--out").arg(&figure).output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("coefficient of variation"), "{stdout}");
    assert!(std::fs::metadata(&figure).unwrap().len() > 0, "no figure at {}", figure.display());
}

// ---- issue 43, defect 2: a signal while the planner waits for its workers ----

/// A planner of `run` with `transport_args` and no worker; once it waits for its
/// workers (`waiting` says when) one SIGTERM must end it at once: exit 1, one
/// `interrupted` line, no summary, no process and no shared-memory file left.
fn a_signal_while_waiting_for_workers_ends_the_planner(
    run: &RunId,
    transport_args: &[&str],
    waiting: impl Fn(&Running) -> bool,
) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("D");
    let mut args = vec!["--controller", "cem", "--run-id", run.as_str(), "--domains", "1"];
    args.extend(transport_args.iter().copied());
    let out_s = s(&out);
    args.extend(["--duration", "0.2", "--out", &out_s]);
    let planner = Running::start(episode(&args));
    let t0 = std::time::Instant::now();
    while !waiting(&planner) {
        if t0.elapsed() > LONG {
            fail_and_kill(
                &[planner.pid()],
                Some(run),
                format!("the planner never waited: {}", planner.log()),
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    signal("-TERM", planner.pid());
    // "At once": well before the 60 s ready timeout, however loaded the machine.
    if !wait_gone(&[planner.pid()], Duration::from_secs(15)).is_empty() {
        fail_and_kill(
            &[planner.pid()],
            Some(run),
            format!("the planner still waits for its workers 15 s after SIGTERM:\n{}", planner.log()),
        );
    }
    let (status, log) = planner.finish();
    assert_eq!(status.code(), Some(1), "{log}");
    let errors: Vec<&str> = log.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errors.len(), 1, "{log}");
    assert!(errors[0].contains("interrupted while waiting for the workers"), "{log}");
    assert!(!out.join("summary.json").exists(), "{log}");
    assert_no_run_files(run);
}

#[test]
fn sigterm_while_waiting_for_iceoryx2_workers_ends_the_planner_at_once_and_leaves_no_files() {
    let run = RunId::unique();
    let probe = run.clone();
    a_signal_while_waiting_for_workers_ends_the_planner(&run, &["--backend", "iceoryx2"], move |_| {
        !pgcem_protocol::ipc::run_files(&probe).is_empty()
    });
}

#[test]
fn sigterm_while_waiting_for_zenoh_workers_ends_the_planner_at_once() {
    let run = RunId::unique();
    let listen = format!("tcp/127.0.0.1:{}", free_tcp_port());
    a_signal_while_waiting_for_workers_ends_the_planner(
        &run,
        &["--backend", "zenoh", "--listen", &listen],
        |p| p.log().contains("zenoh planner session"),
    );
}

// ---- issue 43, defect 4: two runs into one --out folder ----

#[test]
fn a_second_run_on_a_folder_in_use_is_refused_and_the_first_run_keeps_its_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("same");
    let run = |seed: &str, duration: &str| {
        episode(&[
            "--controller",
            "cem",
            "--config",
            &s(&cfg),
            "--seed",
            seed,
            "--duration",
            duration,
            "--out",
            &s(&out),
        ])
    };
    let first = Running::start(run("1", "3"));
    wait_for_steps(&out.join("plan.mcap"), 3, LONG, &first);
    let (st, log) = run_to_end(run("2", "1"));
    let first_alive = is_running(first.pid());
    let (first_st, first_log) = first.finish();
    assert_eq!(st.code(), Some(1), "the second run must be refused: {log}");
    assert_one_error_line(&log, &[&s(&out), "in use by another run"]);
    assert!(first_alive, "the refusal came while the first run was still running: {first_log}");
    assert!(first_st.success(), "{first_log}");
    // The folder holds the first run's outputs only, complete.
    let summary = summary_json(&out);
    assert_eq!(summary["seed"], 1, "{summary}");
    assert_eq!(summary["plan_steps"], 150);
    assert_eq!(logged_steps(&out.join("plan.mcap")), 150, "the first run's log is whole");
    assert!(!out.join(pgcem_planner::out_dir::LOCK_FILE).exists(), "the lock is gone with its run");
    // Once no run holds it, a new run takes the folder over.
    let (st, log) = run_to_end(run("2", "0.1"));
    assert!(st.success(), "{log}");
    assert_eq!(summary_json(&out)["seed"], 2);
    assert_eq!(logged_steps(&out.join("plan.mcap")), 5);
}

// ---- issue 43, defect 7: messages that say what is wrong ----

#[test]
fn replay_of_a_file_that_is_not_a_log_or_a_step_past_its_end_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("out");
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "cem",
        "--config",
        &s(&cfg),
        "--duration",
        "0.1",
        "--out",
        &s(&out),
    ]));
    assert!(st.success(), "{log}");
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let replay = |file: &Path, step: &str| {
        let mut c = Command::new(bin("pgcem"));
        c.arg("replay").arg(file).args(["--step", step]);
        run_to_end(c)
    };
    for (file, why) in [(out.join("summary.json"), "not an MCAP file"), (empty.clone(), "empty")] {
        let (st, log) = replay(&file, "0");
        assert_eq!(st.code(), Some(1), "{log}");
        assert_one_error_line(&log, &[&s(&file), why]);
        assert!(!log.contains("lacks"), "{log}");
    }
    // 0.1 s: plan steps 0 to 4.
    let (st, log) = replay(&out.join("plan.mcap"), "5");
    assert_eq!(st.code(), Some(1), "{log}");
    assert_one_error_line(&log, &["has no plan step 5", "steps 0 to 4"]);
}

#[test]
fn a_horizon_beyond_the_memory_budget_is_blamed_on_the_horizon() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("long.toml");
    std::fs::write(&cfg, "[planner]\nhorizon_s = 10000\n").unwrap();
    let (st, log) = run_to_end(episode(&[
        "--controller",
        "cem",
        "--config",
        &s(&cfg),
        "--duration",
        "0.1",
        "--out",
        &s(&dir.path().join("out")),
    ]));
    assert_eq!(st.code(), Some(1), "{log}");
    assert_one_error_line(&log, &["planner.horizon_s = 10000", "bytes"]);
    assert!(!log.contains("planner.n_samples = "), "N is the default, not the problem: {log}");
}

// ---- issue 43, defects 3 and 1: Zenoh sockets and a paused planner ----

/// The TCP sockets process `pid` listens on, as `address:port` (from its
/// `/proc/PID/fd` socket inodes and `/proc/net/tcp{,6}`).
fn listening_tcp_sockets(pid: u32) -> Vec<String> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|fds| {
            fds.flatten()
                .filter_map(|fd| std::fs::read_link(fd.path()).ok())
                .filter_map(|l| {
                    let l = l.to_string_lossy().into_owned();
                    l.strip_prefix("socket:[").and_then(|r| r.strip_suffix(']')).map(str::to_owned)
                })
                .collect()
        })
        .unwrap_or_default();
    let mut out = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else { continue };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // local_address st ... inode: fields 1, 3 and 9; 0A is LISTEN.
            if f.len() > 9 && f[3] == "0A" && inodes.iter().any(|i| i == f[9]) {
                let (addr, port) = f[1].split_once(':').unwrap();
                let port = u16::from_str_radix(port, 16).unwrap();
                let addr = match addr.len() {
                    8 => {
                        let v = u32::from_str_radix(addr, 16).unwrap();
                        std::net::Ipv4Addr::from(v.to_le_bytes()).to_string()
                    }
                    _ => format!("[{addr}]"),
                };
                out.push(format!("{addr}:{port}"));
            }
        }
    }
    out
}

/// `pgcem-worker --transport zenoh --connect tcp/127.0.0.1:PORT --run-id R --domain D`.
fn zenoh_worker(run: &RunId, port: u16, domain: usize) -> Command {
    let mut c = Command::new(bin("pgcem-worker"));
    c.args(["--transport", "zenoh", "--connect", &format!("tcp/127.0.0.1:{port}")]).args([
        "--run-id",
        run.as_str(),
        "--domain",
        &domain.to_string(),
        "--threads",
        "1",
    ]);
    c
}

/// `pgcem episode --backend zenoh --listen tcp/127.0.0.1:PORT --run-id R --domains D <args>`.
fn zenoh_planner(run: &RunId, port: u16, domains: usize, args: &[String]) -> Command {
    let listen = format!("tcp/127.0.0.1:{port}");
    let d = domains.to_string();
    let mut all = vec!["--backend", "zenoh", "--listen", &listen, "--run-id", run.as_str(), "--domains", &d];
    all.extend(args.iter().map(String::as_str));
    episode(&all)
}

#[test]
fn a_zenoh_worker_listens_on_no_socket_and_the_planner_only_on_its_listen_endpoint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "");
    let out = dir.path().join("out");
    let (run, port) = (RunId::unique(), free_tcp_port());
    let planner = Running::start(zenoh_planner(&run, port, 1, &cem_args(&cfg, "30", &out)));
    let worker = Running::start(zenoh_worker(&run, port, 0));
    let pids = [planner.pid(), worker.pid()];
    wait_for_steps(&out.join("plan.mcap"), 3, LONG, &planner);
    let (worker_sockets, planner_sockets) =
        (listening_tcp_sockets(worker.pid()), listening_tcp_sockets(planner.pid()));
    signal("-TERM", planner.pid());
    let left = wait_gone(&pids, Duration::from_secs(30));
    if !left.is_empty() {
        fail_and_kill(&pids, None, format!("left running: {left:?}\n{}", planner.log()));
    }
    let (_, wlog) = worker.finish();
    let (_, plog) = planner.finish();
    assert_eq!(worker_sockets, Vec::<String>::new(), "the worker was given no --listen\n{wlog}");
    assert_eq!(planner_sockets, vec![format!("127.0.0.1:{port}")], "only --listen\n{plog}");
}

#[test]
fn a_zenoh_planner_paused_longer_than_the_lease_finishes_its_episode_as_in_process() {
    let dir = tempfile::tempdir().unwrap();
    // A deadline no loaded machine misses: any missed step would change the episode.
    let cfg = dir.path().join("pause.toml");
    std::fs::write(
        &cfg,
        "[planner]\nn_samples = 16\nn_elites = 4\nhorizon_s = 0.1\n\n[runtime]\nworker_deadline_ms = 5000\n",
    )
    .unwrap();
    let (zenoh_out, local_out) = (dir.path().join("zenoh"), dir.path().join("local"));
    let (run, port) = (RunId::unique(), free_tcp_port());
    let planner = Running::start(zenoh_planner(&run, port, 2, &cem_args(&cfg, "2", &zenoh_out)));
    let workers = [Running::start(zenoh_worker(&run, port, 0)), Running::start(zenoh_worker(&run, port, 1))];
    let mut pids = vec![planner.pid()];
    pids.extend(workers.iter().map(Running::pid));
    wait_for_steps(&zenoh_out.join("plan.mcap"), 3, LONG, &planner);
    // Longer than Zenoh's default session lease of 10 s.
    signal("-STOP", planner.pid());
    std::thread::sleep(Duration::from_secs(11));
    signal("-CONT", planner.pid());
    let left = wait_gone(&pids, Duration::from_secs(120));
    if !left.is_empty() {
        fail_and_kill(&pids, None, format!("left running: {left:?}\n{}", planner.log()));
    }
    let (status, log) = planner.finish();
    let worker_logs: Vec<String> = workers.into_iter().map(|w| w.finish().1).collect();
    assert_eq!(status.code(), Some(0), "{log}\nworkers:\n{worker_logs:?}");
    let zenoh = summary_json(&zenoh_out);
    assert_eq!(zenoh["lost_domains"], serde_json::json!([]), "{log}");
    assert_eq!(zenoh["missed_steps"], serde_json::json!([0, 0]), "{log}");

    let local_args = cem_args(&cfg, "2", &local_out);
    let mut local = strs(&local_args);
    local.extend(["--domains", "2", "--backend", "in-process", "--threads", "1"]);
    let (st, llog) = run_to_end(episode(&local));
    assert!(st.success(), "{llog}");
    let in_process = summary_json(&local_out);
    assert_eq!(zenoh["total_cost"], in_process["total_cost"], "{log}");
    assert_eq!(controls(&zenoh_out.join("plan.mcap")), controls(&local_out.join("plan.mcap")));
}

// ---- issue 43, smaller: binaries away from the checkout they were built in ----

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn binaries_copied_beside_an_assets_folder_run_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("pgcem");
    std::fs::create_dir_all(home.join("bin")).unwrap();
    for name in ["pgcem", "pgcem-worker"] {
        std::fs::copy(bin(name), home.join("bin").join(name)).unwrap();
    }
    copy_tree(&repo().join("assets"), &home.join("assets"));
    let cwd = dir.path().join("elsewhere");
    std::fs::create_dir(&cwd).unwrap();
    let episode_in = |extra_env: Option<&Path>| {
        let mut c = Command::new(home.join("bin/pgcem"));
        c.current_dir(&cwd).env_remove("PGCEM_ASSETS").env_remove("PGCEM_HOME").args([
            "episode",
            "--controller",
            "pg-cem",
            "--duration",
            "0.1",
            "--out",
            "out",
        ]);
        if let Some(h) = extra_env {
            c.env("PGCEM_HOME", h);
        }
        run_to_end(c)
    };
    // The copy's own assets (and prior) are found from the executable's location.
    let (st, log) = episode_in(None);
    assert!(st.success(), "{log}");
    assert_eq!(summary_json(&cwd.join("out"))["plan_steps"], 5, "{log}");
    // A PGCEM_HOME without assets: one line saying where they were looked for.
    let empty = dir.path().join("empty-home");
    std::fs::create_dir(&empty).unwrap();
    let (st, log) = episode_in(Some(&empty));
    assert_eq!(st.code(), Some(1), "{log}");
    assert_one_error_line(&log, &[&s(&empty.join("assets")), "PGCEM_HOME"]);
}
