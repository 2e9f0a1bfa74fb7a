use super::*;

#[test]
fn keys_name_the_slot_and_the_pid() {
    assert_eq!(parse_worker_key("pgcem/r1/alive/worker-12/4242"), Some((12, 4242)));
    assert_eq!(parse_worker_key("pgcem/r1/bye/worker-0/7"), Some((0, 7)));
    assert_eq!(parse_worker_key("pgcem/r1/alive/planner/7"), None);
    assert_eq!(parse_planner_key("pgcem/r1/alive/planner/7"), Some(7));
    assert_eq!(parse_planner_key("pgcem/r1/alive/worker-1/7"), None);
}

#[test]
fn a_wildcard_listen_endpoint_is_reached_on_loopback() {
    assert_eq!(on_loopback("tcp/0.0.0.0:7447"), "tcp/127.0.0.1:7447");
    assert_eq!(on_loopback("tcp/[::]:7000"), "tcp/[::1]:7000");
    assert_eq!(on_loopback("tcp/10.1.2.3:7447"), "tcp/10.1.2.3:7447");
}

#[test]
fn endpoints_must_name_their_protocol() {
    let bad = ZenohOptions { connect: vec!["10.0.0.5:7447".into()], ..Default::default() };
    let err = bad.config().unwrap_err().to_string();
    assert!(err.contains("tcp/192.168.1.5:7447"), "{err}");
    let good = ZenohOptions { listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() };
    let config = good.config().unwrap();
    assert_eq!(config.get_json("scouting/multicast/enabled").unwrap(), "false");
    assert!(config.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:0"));
}

#[test]
fn a_session_given_only_connect_endpoints_listens_on_none() {
    let worker = ZenohOptions { connect: vec!["tcp/127.0.0.1:7447".into()], ..Default::default() };
    let config = worker.config().unwrap();
    assert_eq!(config.get_json("listen/endpoints").unwrap().replace(' ', ""), "[]");
}

/// A TCP port on loopback that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

mod loopback {
    use std::time::{Duration, Instant};

    use pgcem_protocol::transport::{PlanMessage, PlannerTransport, Presence, Wake, WorkerTransport};
    use pgcem_protocol::wire::{PlanHeader, PlanKind, ResultHeader, ResultKind};

    use super::*;

    fn until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
        let start = Instant::now();
        loop {
            if let Some(v) = f() {
                return v;
            }
            assert!(start.elapsed() < Duration::from_secs(20), "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    #[test]
    fn a_plan_goes_out_and_a_result_comes_back_over_tcp() {
        let run = RunId::unique();
        let port = free_port();
        let listen = ZenohOptions { listen: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        let connect = ZenohOptions { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        // the worker first: it retries until the planner listens
        let worker = ZenohWorker::open(&run, 5, &connect, false).unwrap();
        let mut planner = ZenohPlanner::open(&run, &listen).unwrap();
        until("the worker's token", || {
            matches!(planner.presence(6).unwrap()[5], Presence::Alive { .. }).then_some(())
        });
        assert_eq!(planner.presence(6).unwrap()[0], Presence::Absent);
        until("the planner's token", || {
            matches!(worker.planner_presence().unwrap(), Presence::Alive { .. }).then_some(())
        });

        let header = PlanHeader {
            kind: PlanKind::Batch as u32,
            batch_id: 9,
            n_samples: 1,
            horizon: 2,
            ..Default::default()
        };
        let samples: Vec<f32> = (0..14).map(|i| i as f32 / 3.0).collect();
        // a subscription may take a moment to reach the planner: repeat like the Hello does
        let plan = until("a plan", || {
            planner.publish(&header, &samples).unwrap();
            match worker.wait(Duration::from_millis(200)).unwrap() {
                Wake::Notified => worker.receive_plan().unwrap(),
                _ => None,
            }
        });
        assert_eq!(plan.header().batch_id, 9);
        assert_eq!(plan.payload(), samples.as_slice());

        let reply =
            ResultHeader { kind: ResultKind::Result as u32, batch_id: 9, n_samples: 2, ..Default::default() };
        worker.publish(&reply, &[1.0, f64::INFINITY], &[0.5, 0.0]).unwrap();
        let mut got = Vec::new();
        until("the result", || {
            planner
                .wait_and_drain(Duration::from_millis(200), &mut |h, v| got.push((h.batch_id, v.to_vec())))
                .unwrap();
            (!got.is_empty()).then_some(())
        });
        assert_eq!(got, vec![(9, vec![1.0, f64::INFINITY, 0.5, 0.0])]);

        // a clean exit reads as an exit, not a death
        drop(worker);
        until("the worker's exit", || (planner.presence(6).unwrap()[5] == Presence::Absent).then_some(()));
    }

    #[test]
    fn a_worker_sees_its_planner_go() {
        let run = RunId::unique();
        let port = free_port();
        let listen = ZenohOptions { listen: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        let connect = ZenohOptions { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        let planner = ZenohPlanner::open(&run, &listen).unwrap();
        let worker = ZenohWorker::open(&run, 0, &connect, false).unwrap();
        until("the planner's token", || {
            matches!(worker.planner_presence().unwrap(), Presence::Alive { .. }).then_some(())
        });
        drop(planner);
        until("the planner's exit", || {
            matches!(worker.planner_presence().unwrap(), Presence::Dead { .. }).then_some(())
        });
    }

    #[test]
    fn two_runs_on_one_network_never_mix() {
        let (ours, theirs) = (RunId::unique(), RunId::unique());
        let port = free_port();
        let listen = ZenohOptions { listen: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        let connect = ZenohOptions { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
        let mut planner = ZenohPlanner::open(&ours, &listen).unwrap();
        let stranger = ZenohWorker::open(&theirs, 0, &connect, false).unwrap();
        let worker = ZenohWorker::open(&ours, 1, &connect, false).unwrap();
        until("our worker", || {
            matches!(planner.presence(2).unwrap()[1], Presence::Alive { .. }).then_some(())
        });
        assert_eq!(planner.presence(2).unwrap()[0], Presence::Absent, "the other run's worker 0 is not ours");
        let header = PlanHeader { kind: PlanKind::Hello as u32, ..Default::default() };
        until("a plan", || {
            planner.publish(&header, &[]).unwrap();
            (worker.wait(Duration::from_millis(200)).unwrap() == Wake::Notified).then_some(())
        });
        assert!(stranger.receive_plan().unwrap().is_none(), "the other run's worker got our plan");
    }
}
