//! In-process checks of the iceoryx2 endpoints (planner and worker in one process,
//! each with its own node, as in two processes).

use std::time::{Duration, Instant};

use iceoryx2::prelude::SignalHandlingMode;

use super::*;
use crate::transport::PlannerTransport;
use crate::wire::{PlanKind, ResultKind, WorkerIdentity};

fn wait_for_result(planner: &mut IceoryxPlanner, deadline: Duration) -> Vec<(ResultHeader, Vec<f64>)> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.is_empty() && start.elapsed() < deadline {
        planner.wait_and_drain(Duration::from_millis(50), &mut |h, p| got.push((*h, p.to_vec()))).unwrap();
    }
    got
}

#[test]
fn run_ids_are_validated() {
    assert!(RunId::parse("abc-12").is_ok());
    assert!(RunId::parse("").is_err());
    assert!(RunId::parse("a_b").is_err());
    assert!(RunId::parse("a/b").is_err());
    assert!(RunId::parse(&"x".repeat(MAX_RUN_ID_LEN + 1)).is_err());
    let a = RunId::unique();
    let b = RunId::unique();
    assert_ne!(a, b);
    assert!(RunId::parse(a.as_str()).is_ok());
}

#[test]
fn hello_ready_and_result_round_trip_and_files_vanish() {
    quiet_iceoryx2_logs();
    let run = RunId::unique();
    {
        let mut planner = IceoryxPlanner::open(&run, 64).unwrap();
        let worker = IceoryxWorker::open(&run, 1, SignalHandlingMode::Disabled).unwrap();
        assert!(!run_files(&run).is_empty());
        assert_eq!(worker.planner_presence().unwrap(), Presence::Alive { pid: std::process::id() });
        let presence = planner.presence(3).unwrap();
        assert_eq!(
            presence,
            vec![Presence::Absent, Presence::Alive { pid: std::process::id() }, Presence::Absent]
        );

        planner.publish(&PlanHeader::control(PlanKind::Hello, run.as_str(), 9), &[]).unwrap();
        assert_eq!(worker.wait(Duration::from_secs(2)).unwrap(), Wake::Notified);
        let hello = worker.receive_plan().unwrap().expect("hello arrives");
        assert_eq!(hello.user_header().plan_kind(), Ok(PlanKind::Hello));
        assert!(hello.payload().is_empty());
        let who =
            WorkerIdentity { domain: 1, pid: 7, state_len: 3, scene_hash: 0, policy_checksum: 0, shard: 0 };
        let ready = ResultHeader::ready(&who, hello.user_header());
        drop(hello);
        worker.publish(&ready, &[], &[]).unwrap();
        let got = wait_for_result(&mut planner, Duration::from_secs(2));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].0.result_kind(), Ok(ResultKind::Ready));
        assert_eq!((got[0].0.domain, got[0].0.worker_pid, got[0].0.run_nonce), (1, 7, 9));

        // a batch larger than the initial pool (64 floats) must still go through
        let plan = PlanHeader {
            kind: PlanKind::Batch as u32,
            batch_id: 5,
            n_samples: 10,
            horizon: 2,
            ..PlanHeader::default()
        };
        let samples: Vec<f32> = (0..140).map(|i| i as f32 * 0.5).collect();
        planner.publish(&plan, &samples).unwrap();
        assert_eq!(worker.wait(Duration::from_secs(2)).unwrap(), Wake::Notified);
        let batch = worker.receive_plan().unwrap().unwrap();
        assert_eq!(batch.user_header().batch_id, 5);
        assert_eq!(batch.payload(), &samples[..]);
        let header =
            ResultHeader::result(&who, batch.user_header(), batch.user_header().n_samples as usize, 1, 0.25);
        worker.publish(&header, &[1.0, 2.0], &[0.0, f64::INFINITY]).unwrap();
        let got = wait_for_result(&mut planner, Duration::from_secs(2));
        assert_eq!(got[0].0.batch_id, 5);
        assert_eq!(got[0].1, vec![1.0, 2.0, 0.0, f64::INFINITY]);

        // nothing pending: the wait times out
        assert_eq!(worker.wait(Duration::from_millis(20)).unwrap(), Wake::Timeout);
    }
    // the last endpoint to go removes every file of the run, iceoryx2's global one too
    assert!(run_files(&run).is_empty(), "left over: {:?}", run_files(&run));
}

#[test]
fn a_second_planner_or_worker_of_a_live_run_is_refused() {
    quiet_iceoryx2_logs();
    let run = RunId::unique();
    let planner = IceoryxPlanner::open(&run, 16).unwrap();
    let worker = IceoryxWorker::open(&run, 0, SignalHandlingMode::Disabled).unwrap();
    let in_use = |e: IpcError, node: &str| match e {
        IpcError::RunInUse { node: n, pid, .. } => {
            assert_eq!((n.as_str(), pid), (node, std::process::id()));
        }
        other => panic!("expected RunInUse, got {other}"),
    };
    in_use(IceoryxPlanner::open(&run, 16).err().expect("refused"), "planner");
    in_use(
        IceoryxWorker::open(&run, 0, SignalHandlingMode::Disabled).err().expect("refused"),
        "worker of domain 0",
    );
    let other_domain = IceoryxWorker::open(&run, 1, SignalHandlingMode::Disabled).unwrap();
    assert!(!run_files(&run).is_empty(), "the refusals removed nothing of the live run");
    drop((planner, worker, other_domain));
    assert!(run_files(&run).is_empty(), "left over: {:?}", run_files(&run));
}

#[test]
fn two_runs_do_not_see_each_other() {
    quiet_iceoryx2_logs();
    let (run_a, run_b) = (RunId::unique(), RunId::unique());
    let mut planner_a = IceoryxPlanner::open(&run_a, 16).unwrap();
    let worker_b = IceoryxWorker::open(&run_b, 0, SignalHandlingMode::Disabled).unwrap();
    assert_eq!(planner_a.presence(1).unwrap(), vec![Presence::Absent]);
    assert_eq!(worker_b.planner_presence().unwrap(), Presence::Absent);
    planner_a.publish(&PlanHeader::control(PlanKind::Hello, run_a.as_str(), 1), &[]).unwrap();
    assert_eq!(worker_b.wait(Duration::from_millis(50)).unwrap(), Wake::Timeout);
    assert!(worker_b.receive_plan().unwrap().is_none());
    drop((planner_a, worker_b));
    assert!(run_files(&run_a).is_empty() && run_files(&run_b).is_empty());
}
