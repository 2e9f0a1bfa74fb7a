//! The iceoryx2 backend end to end with real worker processes running the fake
//! computation (J_i = mass_scale (x0[0] + sum of sample i), C_i = friction_scale i).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::SignalHandlingMode;
use pgcem_e2e::BatchData;
use pgcem_planner::backend::ipc::{IpcBackend, IpcOptions, RunId};
use pgcem_planner::backend::{BackendError, RolloutBackend};
use pgcem_planner::config::WorkerLossPolicy;
use pgcem_protocol::ipc::{run_files, IceoryxPlanner, IceoryxWorker, Wake};
use pgcem_protocol::transport::PlannerTransport;
use pgcem_protocol::wire::{PlanHeader, PlanKind, ResultHeader};
use pgcem_protocol::PROTOCOL_VERSION;

const FAKE_WORKER: &str = env!("CARGO_BIN_EXE_pgcem-fake-worker");

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn options(deadline_s: f64, on_worker_loss: WorkerLossPolicy) -> IpcOptions {
    IpcOptions {
        deadline_s,
        ready_timeout_s: 20.0,
        liveness_poll_s: 0.1,
        on_worker_loss,
        ..IpcOptions::default()
    }
}

fn sigkill(pid: u32) {
    let status = Command::new("kill").arg("-9").arg(pid.to_string()).status().expect("kill runs");
    assert!(status.success(), "kill -9 {pid} failed");
}

fn assert_no_run_files(run: &RunId) {
    let left = run_files(run);
    assert!(left.is_empty(), "shared-memory files of run {run} left behind: {left:?}");
}

#[test]
fn batch_round_trip_gives_the_hand_computed_costs_and_cleans_up() {
    // x0[0] = 1, sample i: 2 steps x 7 controls all equal to i -> sum = 14 i.
    let data = BatchData::constant(1.0, 4, 2, 2, |i| i as f32);
    let mut backend =
        IpcBackend::spawn_workers(Path::new(FAKE_WORKER), &[], 2, &options(5.0, WorkerLossPolicy::Stop))
            .unwrap();
    let run = backend.run_id().clone();
    let result = backend.evaluate(&data.batch(0, 0, false)).unwrap();
    assert!(result.lost.is_empty());
    assert_eq!(result.domains.len(), 2);
    let d0 = &result.domains[0];
    let d1 = &result.domains[1];
    // domain 0: mass 1, friction 0.5; domain 1: mass 2, friction 1
    assert_eq!(d0.costs, vec![1.0, 15.0, 29.0, 43.0]);
    assert_eq!(d0.violations, vec![0.0, 0.5, 1.0, 1.5]);
    assert_eq!(d1.costs, vec![2.0, 30.0, 58.0, 86.0]);
    assert_eq!(d1.violations, vec![0.0, 1.0, 2.0, 3.0]);
    assert_eq!((d0.domain, d1.domain), (0, 1));
    assert_eq!(vec![d0.worker_pid, d1.worker_pid], backend.worker_pids());
    assert_ne!(d0.worker_pid, std::process::id());
    assert_eq!(backend.timing().batches, 1);
    assert!(backend.concurrent_domains());
    drop(backend);
    assert_no_run_files(&run);
}

#[test]
fn a_late_result_is_dropped_as_stale_and_the_next_batch_is_complete() {
    // Domain 1 needs 6 s for its first batch only; with a 2 s deadline it misses
    // batch 1 but stays alive, and its late answer must not count for batch 2.
    let first = BatchData::constant(1.0, 3, 1, 2, |_| 1.0);
    let second = BatchData::constant(100.0, 3, 1, 2, |_| 0.0);
    let worker_args = args(&["--slow-domain", "1", "--slow-ms", "6000", "--slow-batches", "1"]);
    let mut backend = IpcBackend::spawn_workers(
        Path::new(FAKE_WORKER),
        &worker_args,
        2,
        &options(2.0, WorkerLossPolicy::Continue),
    )
    .unwrap();
    let r1 = backend.evaluate(&first.batch(0, 0, false)).unwrap();
    assert_eq!(r1.lost, vec![1]);
    assert_eq!(r1.domains.len(), 1);
    assert_eq!(r1.domains[0].costs, vec![8.0; 3]); // mass 1 x (1 + 7 x 1)
    assert!(backend.lost_domains().is_empty(), "a late worker is not gone for good");
    assert_eq!(backend.lost_reason(1), None);
    // Let the slow worker publish its stale answer (2 x 8 = 16) before batch 2 goes out.
    std::thread::sleep(Duration::from_millis(5000));
    let r2 = backend.evaluate(&second.batch(1, 0, false)).unwrap();
    assert!(r2.lost.is_empty(), "{r2:?}");
    assert_eq!(r2.domains[0].costs, vec![100.0; 3]);
    assert_eq!(r2.domains[1].costs, vec![200.0; 3]);
}

#[test]
fn a_sigkilled_worker_is_found_by_the_liveness_poll_and_the_batch_completes() {
    let data = BatchData::constant(1.0, 4, 2, 2, |i| i as f32);
    let worker_args = args(&["--compute-ms", "20", "--slow-domain", "1", "--slow-ms", "600"]);
    // A deadline far beyond the test's bounds: a batch can end early only through
    // the liveness poll (every 0.1 s) finding the dead worker.
    let deadline = 120.0;
    let mut backend = IpcBackend::spawn_workers(
        Path::new(FAKE_WORKER),
        &worker_args,
        2,
        &options(deadline, WorkerLossPolicy::Continue),
    )
    .unwrap();
    let run = backend.run_id().clone();
    assert_eq!(backend.evaluate(&data.batch(0, 0, false)).unwrap().domains.len(), 2);

    // Kill domain 1 while it computes the next batch.
    let victim = backend.worker_pids()[1];
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(150));
        sigkill(victim);
    });
    let start = Instant::now();
    let r = backend.evaluate(&data.batch(1, 0, false)).unwrap();
    let took = start.elapsed();
    killer.join().unwrap();
    assert_eq!(r.lost, vec![1]);
    assert_eq!(r.domains.len(), 1);
    assert_eq!(r.domains[0].costs, vec![1.0, 15.0, 29.0, 43.0]);
    assert!(took < Duration::from_secs(60), "the loss waited for the deadline: {took:?}");
    assert_eq!(backend.lost_domains(), vec![1]);
    let reason = backend.lost_reason(1).unwrap();
    assert!(reason.contains("died") || reason.contains("exited"), "{reason}");

    // Later batches do not wait for the dead worker.
    let start = Instant::now();
    let r = backend.evaluate(&data.batch(2, 0, false)).unwrap();
    assert_eq!(r.lost, vec![1]);
    assert!(
        start.elapsed() < Duration::from_secs(60),
        "waited {:?} for a known-dead worker",
        start.elapsed()
    );
    drop(backend);
    assert_no_run_files(&run);
}

#[test]
fn with_on_worker_loss_stop_a_dead_worker_fails_the_batch() {
    let data = BatchData::constant(1.0, 2, 1, 2, |_| 0.0);
    let mut backend =
        IpcBackend::spawn_workers(Path::new(FAKE_WORKER), &[], 2, &options(120.0, WorkerLossPolicy::Stop))
            .unwrap();
    backend.evaluate(&data.batch(0, 0, false)).unwrap();
    sigkill(backend.worker_pids()[0]);
    let start = Instant::now();
    match backend.evaluate(&data.batch(1, 0, false)) {
        Err(BackendError::WorkerLost { domain, reason }) => {
            assert_eq!(domain, 0);
            assert!(reason.contains("died") || reason.contains("exited"), "{reason}");
        }
        other => panic!("expected WorkerLost, got {other:?}"),
    }
    assert!(start.elapsed() < Duration::from_secs(60), "the loss waited for the 120 s deadline");
    // and it keeps refusing
    assert!(matches!(
        backend.evaluate(&data.batch(2, 0, false)),
        Err(BackendError::WorkerLost { domain: 0, .. })
    ));
}

#[test]
fn all_workers_lost_is_an_error() {
    let data = BatchData::constant(1.0, 2, 1, 1, |_| 0.0);
    let mut backend =
        IpcBackend::spawn_workers(Path::new(FAKE_WORKER), &[], 1, &options(2.0, WorkerLossPolicy::Continue))
            .unwrap();
    sigkill(backend.worker_pids()[0]);
    assert!(matches!(
        backend.evaluate(&data.batch(4, 1, false)),
        Err(BackendError::AllDomainsLost { step: 4, iteration: 1 })
    ));
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let run_one = |x0: f64| {
        std::thread::spawn(move || {
            let data = BatchData::constant(x0, 5, 3, 1, |i| 0.5 * i as f32);
            let mut backend = IpcBackend::spawn_workers(
                Path::new(FAKE_WORKER),
                &[],
                1,
                &options(5.0, WorkerLossPolicy::Stop),
            )
            .unwrap();
            for step in 0..30 {
                let r = backend.evaluate(&data.batch(step, 0, false)).unwrap();
                // sample i: 3 x 7 controls of 0.5 i -> sum 10.5 i; domain 0 has mass 1
                let expected: Vec<f64> = (0..5).map(|i| x0 + 10.5 * i as f64).collect();
                assert_eq!(r.domains[0].costs, expected, "run with x0 {x0} saw foreign results");
            }
            backend.run_id().clone()
        })
    };
    let (a, b) = (run_one(1.0), run_one(-1000.0));
    let (run_a, run_b) = (a.join().unwrap(), b.join().unwrap());
    assert_ne!(run_a, run_b);
    assert_no_run_files(&run_a);
    assert_no_run_files(&run_b);
}

#[test]
fn workers_that_never_come_give_a_clear_error() {
    let run = RunId::unique();
    let opts = IpcOptions { ready_timeout_s: 0.3, ..IpcOptions::default() };
    let err = IpcBackend::connect(&run, 2, &opts).err().expect("no workers, no backend");
    let text = err.to_string();
    assert!(text.contains("[0, 1]") && text.contains(run.as_str()) && text.contains("ready"), "{text}");
    let _ = pgcem_protocol::ipc::remove_run_files(&run);
}

#[test]
fn a_worker_that_exits_early_is_reported_during_the_handshake() {
    let err = IpcBackend::spawn_workers(
        Path::new(FAKE_WORKER),
        &args(&["--no-such-flag"]),
        1,
        &options(1.0, WorkerLossPolicy::Stop),
    )
    .err()
    .expect("the worker cannot start");
    assert!(matches!(err, BackendError::WorkerLost { domain: 0, .. }), "{err}");
}

#[test]
fn the_planner_refuses_a_worker_of_another_protocol_version() {
    let run = RunId::unique();
    let forger_run = run.clone();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop_forger = stop.clone();
    // A worker that answers every Hello with a Ready of protocol version + 1.
    let forger = std::thread::spawn(move || {
        let worker = IceoryxWorker::open(&forger_run, 0, SignalHandlingMode::Disabled).unwrap();
        let who = pgcem_e2e::harness::forged_worker_identity();
        while !stop_forger.load(std::sync::atomic::Ordering::Relaxed) {
            if worker.wait(Duration::from_millis(20)).unwrap() == Wake::Notified {
                while let Some(plan) = worker.receive_plan().unwrap() {
                    let ready = ResultHeader {
                        version: PROTOCOL_VERSION + 1,
                        ..ResultHeader::ready(&who, plan.user_header())
                    };
                    worker.publish(&ready, &[], &[]).unwrap();
                }
            }
        }
    });
    let err = IpcBackend::connect(&run, 1, &IpcOptions { ready_timeout_s: 5.0, ..IpcOptions::default() })
        .err()
        .expect("refused");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    forger.join().unwrap();
    match err {
        BackendError::Protocol(text) => {
            assert!(
                text.contains(&format!("v{}", PROTOCOL_VERSION + 1)) && text.contains("version"),
                "{text}"
            )
        }
        other => panic!("expected a protocol error, got {other}"),
    }
    let _ = pgcem_protocol::ipc::remove_run_files(&run);
}

/// Sends `forged(run)` as the Hello of a planner to a fake worker until it answers;
/// returns the worker's refusal, its exit code and its stderr.
fn refusal_of(forged: impl Fn(&RunId) -> PlanHeader) -> (ResultHeader, Option<i32>, String) {
    let run = RunId::unique();
    let mut planner = IceoryxPlanner::open(&run, 16).unwrap();
    let child = Command::new(FAKE_WORKER)
        .args(["--run-id", run.as_str(), "--domain", "0"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let forged = forged(&run);
    // Repeat until the worker has subscribed and answered with its refusal.
    let start = Instant::now();
    let mut refusal = None;
    while refusal.is_none() && start.elapsed() < Duration::from_secs(10) {
        planner.publish(&forged, &[]).unwrap();
        planner.wait_and_drain(Duration::from_millis(50), &mut |h, _| refusal = Some(*h)).unwrap();
    }
    let Some(refusal) = refusal else {
        let mut child = child;
        let _ = child.kill();
        let out = child.wait_with_output().unwrap();
        panic!("the worker did not answer; its stderr: {}", String::from_utf8_lossy(&out.stderr));
    };
    let output = child.wait_with_output().unwrap();
    drop(planner);
    let _ = pgcem_protocol::ipc::remove_run_files(&run);
    (refusal, output.status.code(), String::from_utf8_lossy(&output.stderr).into_owned())
}

#[test]
fn a_worker_refuses_a_planner_of_another_protocol_version_and_exits_non_zero() {
    let (refusal, code, stderr) = refusal_of(|run| PlanHeader {
        version: PROTOCOL_VERSION + 7,
        ..PlanHeader::control(PlanKind::Hello, run.as_str(), 1).with_engine(&pgcem_worker::engine())
    });
    assert_eq!(refusal.version, PROTOCOL_VERSION, "the refusal carries the worker's own version");
    assert!(refusal.message().contains(&format!("v{}", PROTOCOL_VERSION + 7)), "{}", refusal.message());
    assert_eq!(code, Some(2), "stderr: {stderr}");
    assert!(stderr.contains("protocol version mismatch"), "{stderr}");
}

#[test]
fn a_worker_refuses_a_planner_of_another_engine_and_exits_non_zero() {
    let (refusal, code, stderr) = refusal_of(|run| {
        PlanHeader::control(PlanKind::Hello, run.as_str(), 1).with_engine("MuJoCo 0.0.1 (euler-bias)")
    });
    assert!(refusal.message().contains("engine mismatch"), "{}", refusal.message());
    assert!(refusal.message().contains("MuJoCo 0.0.1"), "{}", refusal.message());
    assert_eq!(code, Some(2), "stderr: {stderr}");
    assert!(stderr.contains(&pgcem_worker::engine()), "{stderr}");
}

#[test]
fn a_worker_exits_by_itself_when_its_planner_is_gone() {
    let run = RunId::unique();
    let planner = IceoryxPlanner::open(&run, 16).unwrap();
    let mut child = Command::new(FAKE_WORKER)
        .args(["--run-id", run.as_str(), "--domain", "0", "--heartbeat", "0.05"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Let it see the planner, then vanish without a Shutdown.
    std::thread::sleep(Duration::from_millis(500));
    drop(planner);
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "worker still running without a planner");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("exiting (planner is gone)"), "{stderr}");
    pgcem_protocol::ipc::remove_run_files(&run).unwrap();
    assert_no_run_files(&run);
}

#[test]
fn sigterm_stops_a_worker_cleanly() {
    let run = RunId::unique();
    let dir = tempfile::tempdir().unwrap();
    let ready = dir.path().join("ready");
    let child = Command::new(FAKE_WORKER)
        .args(["--run-id", run.as_str(), "--domain", "3", "--ready-file"])
        .arg(&ready)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !ready.exists() {
        assert!(start.elapsed() < Duration::from_secs(10), "worker never became ready");
        std::thread::sleep(Duration::from_millis(10));
    }
    let text = std::fs::read_to_string(&ready).unwrap();
    assert!(text.contains(&format!("\"pid\":{}", child.id())) && text.contains("\"domain\":3"), "{text}");
    let status = Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap();
    assert!(status.success());
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("exiting (termination signal)"), "{stderr}");
    // the worker removed its own resources; only the prefix's management file may remain
    let left: Vec<_> =
        run_files(&run).into_iter().filter(|p| !p.to_string_lossy().contains("global_mgmt")).collect();
    assert!(left.is_empty(), "{left:?}");
    pgcem_protocol::ipc::remove_run_files(&run).unwrap();
}

#[test]
fn workers_exit_by_themselves_when_their_planner_is_sigkilled() {
    const FAKE_PLANNER: &str = env!("CARGO_BIN_EXE_pgcem-fake-planner");
    let run = RunId::unique();
    let mut workers: Vec<_> = (0..2)
        .map(|d| {
            Command::new(FAKE_WORKER)
                .args(["--run-id", run.as_str(), "--domain", &d.to_string(), "--heartbeat", "0.05"])
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut planner = Command::new(FAKE_PLANNER)
        .args(["episode", "--backend", "iceoryx2", "--run-id", run.as_str(), "--domains", "2"])
        .args(["--batches", "100000", "--pause-ms", "5"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(planner.stdout.take().unwrap()), &mut line)
        .unwrap();
    assert!(line.starts_with("connected"), "{line}");
    sigkill(planner.id());
    planner.wait().unwrap();
    let start = Instant::now();
    for worker in &mut workers {
        let status = loop {
            if let Some(status) = worker.try_wait().unwrap() {
                break status;
            }
            assert!(start.elapsed() < Duration::from_secs(30), "a worker outlived its killed planner");
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut stderr = String::new();
        std::io::Read::read_to_string(worker.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        assert!(status.success() && stderr.contains("exiting (planner is gone)"), "{status}: {stderr}");
    }
    // the workers cleaned up after the dead planner; only the prefix's management file remains
    let left: Vec<_> =
        run_files(&run).into_iter().filter(|p| !p.to_string_lossy().contains("global_mgmt")).collect();
    assert!(left.is_empty(), "{left:?}");
    pgcem_protocol::ipc::remove_run_files(&run).unwrap();
    assert_no_run_files(&run);
}
