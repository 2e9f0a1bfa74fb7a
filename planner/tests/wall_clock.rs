//! The wall clock: the plant steps at the control period whatever the planner does.
//! A planner slower than the plant (an injected delay of several periods) leaves the
//! plant on time, applying later actions of older plans, and the episode ends on
//! time; a planner faster than the plant acts with fresh plans.

use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::condition::Condition;
use pgcem_planner::config::PlannerConfig;
use pgcem_planner::episode::{run_episode, EpisodeSetup, PlantSource};
use pgcem_planner::mcap_log::{read_topic, StepRecord, TOPIC_STEP};
use pgcem_planner::out_dir::OutDir;
use pgcem_planner::summary::EpisodeSummary;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::task::push::sampling::TargetSampling;
use pgcem_worker::task::push::PushModel;

/// One second (50 control steps) of CEM with N = 8 on the wall clock, each plan
/// delayed by `delay_ms`; fails if it has not ended within 60 s (a hang).
fn wall_episode(delay_ms: f64, horizon_s: f64) -> (EpisodeSummary, Vec<StepRecord>) {
    let toml = format!(
        "[planner]\ncontroller = \"cem\"\nn_samples = 8\nn_elites = 2\nhorizon_s = {horizon_s}\n\
         [episode]\nduration_s = 1.0\nclock = \"wall\"\nplan_delay_ms = {delay_ms}\n"
    );
    let config = PlannerConfig::from_toml_str(&toml).unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let dir = tempfile::tempdir().unwrap();
        let nominal = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
        let setup = EpisodeSetup {
            config,
            object: ObjectSpec::Prism,
            condition: Condition::Nominal,
            seed: 4,
            target_sampling: TargetSampling::Standard,
            out_dir: Some(Arc::new(OutDir::lock(dir.path()).unwrap())),
            log_samples: false,
            cancel: None,
            plant: PlantSource::Thread,
        };
        let mut backend = InProcessBackend::new(nominal.clone(), None, 1).unwrap();
        let summary = run_episode(&setup, &nominal, None, &mut backend).unwrap();
        let records = read_topic(dir.path().join("plan.mcap"), Some(TOPIC_STEP))
            .unwrap()
            .into_iter()
            .map(|m| serde_json::from_value(m.json).unwrap())
            .collect();
        let _ = tx.send((summary, records));
    });
    rx.recv_timeout(Duration::from_secs(60)).expect("the wall-clock episode ended (no hang)")
}

#[test]
fn a_planner_slower_than_the_plant_leaves_it_on_time_applying_older_actions() {
    let (s, records) = wall_episode(60.0, 0.5);
    let rt = s.realtime.as_ref().expect("a wall-clock summary");
    // The plant made all its steps, on the wall clock, without waiting for plans.
    assert_eq!(s.plan_steps, 50);
    assert!((s.duration_s - 1.0).abs() < 1e-9, "{}", s.duration_s);
    assert!(s.wall_s >= 1.0 && s.wall_s < 2.0, "wall time {} s", s.wall_s);
    assert!(rt.plant_overruns <= 2, "{rt:?}");
    // Every plan took more than three periods: at most one in three actions was fresh.
    assert!(rt.plans >= 3 && rt.plans <= 17, "{rt:?}");
    assert!(rt.latency_ms_p50 >= 60.0, "{rt:?}");
    assert!(rt.stale_pct >= 60.0, "{rt:?}");
    assert!(rt.lead_steps_mean >= 3.0, "predicted over its latency: {rt:?}");
    assert_eq!(records.len() as u64, rt.plans, "one /plan/step record per plan");
    let mut applied_steps = Vec::new();
    for r in &records {
        let t = r.realtime.as_ref().expect("wall-clock records say when and how");
        assert!(t.latency_ms >= 60.0 && t.lead_steps >= 1, "{t:?}");
        assert_eq!(r.step, t.state_step + t.lead_steps, "a plan starts where its state was predicted to");
        applied_steps.extend(t.applied.iter().map(|a| a.step));
    }
    let sources: Vec<_> =
        records.iter().flat_map(|r| &r.realtime.as_ref().unwrap().applied).map(|a| a.source).collect();
    use pgcem_planner::mcap_log::ActionSource::*;
    assert!(sources.contains(&Older) && sources.contains(&Fresh), "{sources:?}");
    assert!(applied_steps.windows(2).all(|w| w[1] == w[0] + 1), "every applied step logged once, in order");
    assert_eq!(applied_steps.first(), Some(&0));
    // The plant is the nominal model: where the plan in force reached the plant in
    // time (the lead covers the latency, so most do once the latencies are known),
    // the object is where that plan predicted it; a plan that came after its first
    // step was played from a later index, and its prediction is off.
    let mut errs: Vec<f64> =
        records.iter().filter_map(|r| r.realtime.as_ref().unwrap().prediction_err_m).collect();
    assert!(errs.len() + 2 >= records.len(), "every state after the first plans is covered: {errs:?}");
    errs.sort_by(f64::total_cmp);
    assert!(errs[errs.len() / 2] < 1e-9, "most predictions exact: {errs:?}");
}

#[test]
fn a_planner_faster_than_the_plant_acts_mostly_on_fresh_plans() {
    let (s, _) = wall_episode(0.0, 0.1);
    let rt = s.realtime.as_ref().unwrap();
    assert!(rt.latency_ms_p50 < 20.0, "a plan within one period: {rt:?}");
    assert!(rt.stale_pct < 50.0, "{rt:?}");
    assert!(rt.plans >= 25, "{rt:?}");
}
