//! The MCAP episode log: round trip through the mcap crate, and recovery of a
//! file whose writer never finished (process killed).

use std::collections::BTreeSet;
use std::path::Path;
use std::time::{Duration, Instant};

use pgcem_planner::condition::Condition;
use pgcem_planner::config::{ControllerKind, RiskKind};
use pgcem_planner::mcap_log::{
    json_schema, read_topic, ActionSource, Applied, LogOptions, McapLogger, RealtimeStep, SamplesRecord,
    StepRecord, TOPIC_POSES, TOPIC_SAMPLES, TOPIC_STEP, TOPIC_SUMMARY,
};
use pgcem_planner::summary::EpisodeSummary;
use pgcem_worker::assets::ObjectSpec;

fn step(i: u64) -> StepRecord {
    let f = i as f64;
    StepRecord {
        t_s: 0.02 * f,
        step: i,
        object_pos: [0.5 + 0.01 * f, -0.02, 0.05],
        object_quat: [0.9, 0.0, 0.0, 0.43589],
        target_pos: [0.6, 0.01, 0.05],
        target_quat: [1.0, 0.0, 0.0, 0.0],
        gripper_pos: [0.4, 0.0, 0.1 + 0.001 * f],
        control: vec![0.1 * f, -0.2, 0.3, 0.0, 0.0, 0.5, -1.0],
        policy_mean: Some(vec![0.05 * f; 7]),
        policy_std: Some(vec![0.3 - 0.01 * f; 7]),
        policy_std_pre_squash: Some(vec![0.3; 7]),
        robot_touches_object: i > 2,
        mean_residual: i.is_multiple_of(2).then_some(vec![0.01; 7]),
        mean_sigma: 0.1 - 0.001 * f,
        elite_mean_cost: 12.0 + f,
        best_cost: 10.0 + f,
        median_cost: 20.0 + f,
        domain_cost_mean: vec![20.0 + f, 21.0 + f],
        domain_cost_min: vec![10.0 + f, 11.0 + f],
        feasible_count: 90,
        sample_count: 96,
        domain_compute_ms: vec![30.0, 31.5],
        domain_worker_pid: vec![4242, 4243],
        ipc_ms: 0.05,
        plan_ms: 35.0,
        pos_err_m: 0.1 - 0.001 * f,
        ori_err_deg: 30.0 - f,
        violation: i == 3,
        missing_domains: vec![],
        // Step 1 is a wall-clock plan step: the optional block round-trips too.
        realtime: (i == 1).then(|| RealtimeStep {
            state_step: 0,
            state_t_s: 0.0,
            lead_steps: 1,
            steps_elapsed: 0,
            latency_ms: 12.5,
            prediction_err_m: None,
            applied: vec![Applied { step: 0, source: ActionSource::Hold, plan: None, index: None }],
        }),
    }
}

fn summary() -> EpisodeSummary {
    EpisodeSummary {
        controller: ControllerKind::PgCem,
        object: ObjectSpec::Prism,
        condition: Condition::Nominal,
        domains: 2,
        risk: RiskKind::Average,
        backend: "in-process".into(),
        engine: "MuJoCo 2.2.2 (euler-bias)".into(),
        seed: 7,
        success: true,
        final_pos_err_m: 0.02,
        final_ori_err_deg: 3.0,
        total_cost: 250.0,
        time_to_success_s: None,
        violation_pct: 20.0,
        plan_steps: 5,
        plan_ms_median: 35.0,
        plan_ms_p99: 40.0,
        ipc_overhead_pct: 0.1,
        duration_s: 0.1,
        lost_domains: vec![],
        missed_steps: vec![],
        pos_err_trace: vec![0.1, 0.05],
        ori_err_trace: vec![30.0, 10.0],
        trace_dt_s: 0.05,
        initial_pose: [0.5, -0.02, 0.3],
        target_pose: [0.6, 0.01, 0.9],
        wall_s: 1.5,
        realtime: None,
    }
}

fn steps_of(path: &Path) -> Vec<StepRecord> {
    read_topic(path, Some(TOPIC_STEP))
        .unwrap()
        .into_iter()
        .map(|m| serde_json::from_value(m.json).unwrap())
        .collect()
}

#[test]
fn mcap_log_round_trips_through_the_mcap_crate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode.mcap");
    let mut log = McapLogger::create(&path).unwrap();
    let mut with_nan = step(4);
    with_nan.best_cost = f64::INFINITY; // every sample diverged
    with_nan.domain_cost_min = vec![f64::NAN, 11.0];
    for i in 0..4 {
        log.log_step(&step(i)).unwrap();
    }
    log.log_step(&with_nan).unwrap();
    log.log_summary(&summary()).unwrap();
    log.finish().unwrap();
    log.finish().unwrap(); // idempotent

    let bytes = std::fs::read(&path).unwrap();
    let stats = mcap::Summary::read(&bytes).unwrap().expect("finished file has a summary").stats.unwrap();
    assert_eq!(stats.message_count, 11); // 5 steps + 5 pose messages + 1 summary
    assert_eq!(stats.message_end_time, 80_000_000); // t = 0.08 s in ns

    let mut steps = Vec::new();
    let mut topics = BTreeSet::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(message.channel.message_encoding, "json");
        topics.insert(message.channel.topic.clone());
        match message.channel.topic.as_str() {
            TOPIC_STEP => {
                assert_eq!(schema.name, "pgcem.StepRecord");
                let record: StepRecord = serde_json::from_slice(&message.data).unwrap();
                assert_eq!(message.log_time, (record.t_s * 1e9).round() as u64);
                steps.push(record);
            }
            TOPIC_POSES => {
                assert_eq!(schema.name, "foxglove.FrameTransforms");
                let v: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
                let frames = v["transforms"].as_array().unwrap();
                let names: Vec<&str> = frames.iter().map(|f| f["child_frame_id"].as_str().unwrap()).collect();
                assert_eq!(names, ["object", "target", "gripper"]);
                assert!(frames.iter().all(|f| f["parent_frame_id"] == "world"));
                // MuJoCo's w x y z becomes Foxglove's {x, y, z, w}.
                assert_eq!(frames[0]["rotation"]["w"], 0.9);
                assert_eq!(frames[0]["rotation"]["z"], 0.43589);
                let ns = message.log_time;
                assert_eq!(
                    frames[0]["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                        + frames[0]["timestamp"]["nsec"].as_u64().unwrap(),
                    ns
                );
            }
            TOPIC_SUMMARY => {
                let s: EpisodeSummary = serde_json::from_slice(&message.data).unwrap();
                assert_eq!(s, summary());
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(topics.into_iter().collect::<Vec<_>>(), [TOPIC_SUMMARY, TOPIC_STEP, TOPIC_POSES]); // sorted
    assert_eq!(steps.len(), 5);
    for (i, s) in steps[..4].iter().enumerate() {
        assert_eq!(s, &step(i as u64));
    }
    // Non-finite costs travel as null and come back as NaN.
    assert!(steps[4].best_cost.is_nan());
    assert!(steps[4].domain_cost_min[0].is_nan() && steps[4].domain_cost_min[1] == 11.0);
}

#[test]
fn mcap_step_schema_lists_exactly_the_record_fields() {
    let schema = json_schema::<StepRecord>();
    let schema_keys: BTreeSet<String> = schema["properties"].as_object().unwrap().keys().cloned().collect();
    // Step 1 has every optional block (a lock-step record leaves `realtime` out).
    let record = serde_json::to_value(step(1)).unwrap();
    let record_keys: BTreeSet<String> = record.as_object().unwrap().keys().cloned().collect();
    assert_eq!(schema_keys, record_keys);
    // Costs that may be non-finite are written as null: the schema must allow it.
    let types = |key: &str| schema["properties"][key]["type"].to_string();
    assert!(types("best_cost").contains("null"), "{}", types("best_cost"));
    assert!(schema["properties"]["domain_cost_min"]["items"]["type"].to_string().contains("null"));
    assert!(!types("plan_ms").contains("null"));
}

#[test]
fn mcap_samples_only_with_the_option() {
    let dir = tempfile::tempdir().unwrap();
    let samples = [0.5f32; 2 * 3 * 7];
    let costs = [1.0, 2.0];
    let violations = [0.0, 1.0];
    let record = SamplesRecord {
        t_s: 0.0,
        step: 0,
        iteration: 0,
        n_samples: 2,
        horizon: 3,
        action_dim: 7,
        residual: true,
        samples: &samples,
        costs: &costs,
        violations: &violations,
    };
    let mut plain = McapLogger::create(dir.path().join("a.mcap")).unwrap();
    assert!(!plain.logs_samples());
    assert!(plain.log_samples(&record).unwrap_err().to_string().contains("--log-samples"));

    let path = dir.path().join("b.mcap");
    let mut log = McapLogger::create_with(&path, LogOptions { log_samples: true }).unwrap();
    log.log_samples(&record).unwrap();
    log.finish().unwrap();
    let got = read_topic(&path, Some(TOPIC_SAMPLES)).unwrap();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].json["samples"].as_array().unwrap().len(), 42);
    assert_eq!(got[0].json["violations"][1], 1.0);
}

#[test]
fn mcap_unfinished_file_keeps_flushed_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("forgotten.mcap");
    let mut log = McapLogger::create(&path).unwrap();
    for i in 0..3 {
        log.log_step(&step(i)).unwrap();
    }
    // Neither finish() nor Drop runs: no summary, no footer.
    std::mem::forget(log);
    let bytes = std::fs::read(&path).unwrap();
    assert!(mcap::Summary::read(&bytes).is_err() || mcap::Summary::read(&bytes).unwrap().is_none());
    assert_eq!(steps_of(&path), (0..3).map(step).collect::<Vec<_>>());
    assert_eq!(read_topic(&path, Some(TOPIC_POSES)).unwrap().len(), 3);
}

#[test]
fn mcap_file_cut_mid_record_yields_the_intact_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    let mut log = McapLogger::create(&path).unwrap();
    let mut ends = Vec::new();
    for i in 0..6 {
        log.log_step(&step(i)).unwrap();
        ends.push(std::fs::metadata(&path).unwrap().len());
    }
    log.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Cut inside the chunk of step 4: steps 0..=3 are whole.
    let cut = path.with_file_name("cut.mcap");
    std::fs::write(&cut, &bytes[..(ends[3] + ends[4]) as usize / 2]).unwrap();
    assert_eq!(steps_of(&cut), (0..4).map(step).collect::<Vec<_>>());
}

const CHILD_ENV: &str = "PGCEM_MCAP_CRASH_CHILD";

/// Runs only as the child of `mcap_killed_writer_keeps_flushed_steps`.
#[test]
#[ignore = "child process of mcap_killed_writer_keeps_flushed_steps"]
fn mcap_crash_child() {
    let Ok(path) = std::env::var(CHILD_ENV) else { return };
    let mut log = McapLogger::create(&path).unwrap();
    for i in 0..4 {
        log.log_step(&step(i)).unwrap();
    }
    std::fs::write(format!("{path}.ready"), b"").unwrap();
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn mcap_killed_writer_keeps_flushed_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let ready = dir.path().join("killed.mcap.ready");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["mcap_crash_child", "--exact", "--ignored", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ready.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("child exited early: {status}");
        }
        assert!(Instant::now() < deadline, "child never got ready");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL: no destructor runs
    child.wait().unwrap();
    assert_eq!(steps_of(&path), (0..4).map(step).collect::<Vec<_>>());
}
