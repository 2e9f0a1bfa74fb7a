//! The scripted push expert against the paper's success test, compared with doing
//! nothing on the same seeded episodes.

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::stats::median;
use pgcem_worker::task::push::cost::position_error;
use pgcem_worker::task::push::expert::{
    run_episode, yaw_error, yaw_of, EpisodeOutcome as Outcome, ExpertConfig, PushExpert,
};
use pgcem_worker::task::push::sampling::{sample_episode, yaw_quat, EpisodeInit, TargetSampling};
use pgcem_worker::task::push::sim::PushSim;
use pgcem_worker::task::push::PushModel;

/// Control steps of one episode (10 s at 50 Hz).
const STEPS: usize = 500;

fn episode(pm: &Arc<PushModel>, init: &EpisodeInit, expert: Option<ExpertConfig>) -> Outcome {
    run_episode(pm, init, expert, STEPS)
}

fn inits(n: usize, seed: u64) -> Vec<EpisodeInit> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| sample_episode(&mut rng, &TargetSampling::Standard)).collect()
}

/// `EXPERT_SLOW_DOWN="m,deg"` sets the expert's push slow-down (for the ignored reports).
fn with_env_slow_down(mut cfg: ExpertConfig) -> ExpertConfig {
    if let Ok(v) = std::env::var("EXPERT_SLOW_DOWN") {
        let (m, deg) = v.split_once(',').expect("EXPERT_SLOW_DOWN=m,deg");
        cfg.slow_down_pos = m.parse().unwrap();
        cfg.slow_down_yaw = deg.parse::<f64>().unwrap().to_radians();
    }
    cfg
}

/// Which controller an evaluation runs.
#[derive(Clone, Copy, PartialEq)]
enum Driver {
    Idle,
    Expert,
    /// The expert in reactive (Markov) mode.
    Reactive,
}

fn evaluate(object: ObjectSpec, n: usize, seed: u64, driver: Driver) -> Vec<Outcome> {
    let pm = Arc::new(PushModel::load(&object).expect("scene loads"));
    let reactive = driver == Driver::Reactive;
    let cfg = (driver != Driver::Idle)
        .then(|| with_env_slow_down(ExpertConfig { reactive, ..ExpertConfig::for_object(&object) }));
    inits(n, seed).par_iter().map(|init| episode(&pm, init, cfg)).collect()
}

fn summary(label: &str, out: &[Outcome]) -> f64 {
    let rate = out.iter().filter(|o| o.success).count() as f64 / out.len() as f64;
    eprintln!(
        "{label}: success {:.0}% of {}, median position error {:.4} m, median orientation error {:.2} deg",
        100.0 * rate,
        out.len(),
        median(&out.iter().map(|o| o.pos_err).collect::<Vec<_>>()),
        median(&out.iter().map(|o| o.ori_err_deg).collect::<Vec<_>>()),
    );
    rate
}

#[test]
fn yaw_helpers_match_hand_values() {
    assert!((yaw_of(&yaw_quat(0.7)) - 0.7).abs() < 1e-12);
    assert!((yaw_of(&yaw_quat(-2.0)) + 2.0).abs() < 1e-12);
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let mut sim = PushSim::new(pm);
    // target 350 deg vs object 10 deg: the short way is -20 deg
    sim.reset(&EpisodeInit {
        object: [0.56, 0.0, 10f64.to_radians()],
        target: [0.56, 0.0, 350f64.to_radians()],
    });
    let e = yaw_error(&sim.poses()).to_degrees();
    assert!((e + 20.0).abs() < 1e-6, "yaw error {e}");
}

#[test]
fn expert_solves_most_prism_episodes_and_beats_doing_nothing() {
    let n = 20;
    let idle = summary("do nothing (prism)", &evaluate(ObjectSpec::Prism, n, 11, Driver::Idle));
    for (label, driver) in [("expert (prism)", Driver::Expert), ("reactive expert (prism)", Driver::Reactive)]
    {
        let expert = summary(label, &evaluate(ObjectSpec::Prism, n, 11, driver));
        assert!(expert > 0.5, "{label} solved only {:.0}% of {n} episodes", 100.0 * expert);
        assert!(expert >= idle + 0.3, "{label} {expert} is not clearly better than doing nothing {idle}");
    }
}

/// The reactive expert's action depends on the state alone: a fresh expert, which
/// has seen nothing of the episode, gives the same action as the one that drove it.
#[test]
fn reactive_expert_is_a_function_of_the_state() {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let cfg = ExpertConfig { reactive: true, ..ExpertConfig::for_object(&ObjectSpec::Prism) };
    let init = inits(3, 5)[2];
    let mut sim = PushSim::new(pm);
    sim.reset(&init);
    let mut driver = PushExpert::new(cfg);
    let mut phases = std::collections::BTreeSet::new();
    for i in 0..STEPS {
        let a = driver.action(&mut sim);
        phases.insert(driver.phase_name());
        if i % 7 == 0 {
            assert_eq!(PushExpert::new(cfg).action(&mut sim), a, "step {i} ({})", driver.phase_name());
        }
        sim.step(&a);
    }
    // and the episode went through the phases of a push
    for phase in ["approach", "descend", "push"] {
        assert!(phases.contains(phase), "phase {phase} never seen: {phases:?}");
    }
    // the phase-based expert is not: its memory changes the action
    let mut sim2 = PushSim::new(Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap()));
    sim2.reset(&init);
    let mut stateful = PushExpert::new(ExpertConfig::for_object(&ObjectSpec::Prism));
    let differs = (0..STEPS).any(|_| {
        let a = stateful.action(&mut sim2);
        let fresh = PushExpert::new(stateful.cfg).action(&mut sim2);
        sim2.step(&a);
        fresh != a
    });
    assert!(differs, "the phase-based expert never used its memory in this episode");
}

// The success-rate figures (README: 85 % on 100 prism episodes) come from
// `cargo run --release -p pgcem-worker --example expert_report`, not from a test.

/// Per-episode trace for tuning: `EXPERT_SEED=k cargo test ... expert_trace -- --ignored --nocapture`.
#[test]
#[ignore]
fn expert_trace() {
    let k: usize = std::env::var("EXPERT_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let object: ObjectSpec = std::env::var("EXPERT_OBJECT").unwrap_or("prism".into()).parse().unwrap();
    let init = inits(k + 1, 2024)[k];
    let pm = Arc::new(PushModel::load(&object).unwrap());
    let mut sim = PushSim::new(pm);
    sim.reset(&init);
    let reactive = std::env::var("EXPERT_REACTIVE").is_ok();
    let mut ex = PushExpert::new(ExpertConfig { reactive, ..ExpertConfig::for_object(&object) });
    eprintln!("init {init:?}");
    for i in 0..STEPS {
        let a = ex.action(&mut sim);
        sim.step(&a);
        if i % 5 == 0 {
            let p = sim.poses();
            let s = sim.pm.grip_site;
            let m = &sim.data.site_xmat()[9 * s..9 * s + 9];
            eprintln!(
                "zaxis [{:.2} {:.2} {:.2}] t {:.2} grip {:.3?} obj {:.3?} yaw {:.1} pos {:.3} yaw_err {:.1} {}",
                m[2], m[5], m[8], sim.time(), p.grip_pos, p.obj_pos, yaw_of(&p.obj_quat).to_degrees(), position_error(&p), yaw_error(&p).to_degrees(), ex.phase_name()
            );
        }
    }
}
