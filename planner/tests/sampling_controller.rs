//! The sampling controller's bookkeeping, through a backend whose answers are known:
//! exploration samples (`planner.explore_fraction`: the last floor(fraction x N)
//! candidates of every iteration are drawn at sigma_start, the others at the current
//! sigma) and the rollout times (per domain, and the backend's) over the iterations.

use pgcem_planner::backend::{BackendError, Batch, BatchResult, DomainResult, RolloutBackend};
use pgcem_planner::config::{ControllerKind, PlannerConfig};
use pgcem_planner::controller::{build_controller, PlanContext, WarmStart};
use pgcem_worker::task::push::ACTION_DIM;

/// Every sample costs 0 and violates nothing: only the sampling is looked at.
/// Every domain reports `compute_s` seconds of rollouts per batch; each batch takes
/// at least `wait` of wall time.
struct Flat {
    compute_s: f64,
    wait: std::time::Duration,
}

impl RolloutBackend for Flat {
    fn name(&self) -> &'static str {
        "flat"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        std::thread::sleep(self.wait);
        let n = batch.n_samples;
        let domains = (0..batch.domains.len())
            .map(|d| DomainResult {
                domain: d,
                costs: vec![0.0; n],
                violations: vec![0.0; n],
                compute_s: self.compute_s * (d + 1) as f64,
                ..Default::default()
            })
            .collect();
        Ok(BatchResult { domains, lost: vec![] })
    }
}

#[test]
fn the_last_explore_fraction_of_the_samples_is_drawn_at_sigma_start() {
    let mut cfg = PlannerConfig::default();
    cfg.planner.controller = ControllerKind::Cem;
    cfg.planner.n_samples = 20;
    cfg.planner.n_elites = 4;
    cfg.planner.iterations = 1;
    cfg.planner.sigma_start = 0.5;
    cfg.planner.explore_fraction = 0.25; // the last 5 of 20
    cfg.validate().unwrap();
    let mut controller = build_controller(&cfg, &cfg.task_spec::<pgcem_worker::task::push::PushModel>(), 3);
    controller.reset(3);
    // A sigma that has all but vanished: samples at it stay at the mean (0).
    let len = controller.warm_start().unwrap().mean.len();
    let warm = WarmStart { mean: vec![0.0; len], std: vec![1e-12; len], last_step: None };
    controller.restore_warm_start(&warm).unwrap();
    controller
        .plan(
            &PlanContext { step: 0, x0: &[0.0; 4], prior_action: None },
            &mut Flat { compute_s: 0.0, wait: Default::default() },
        )
        .unwrap();
    let batch = controller.last_batch().unwrap();
    let per_sample = batch.horizon * ACTION_DIM;
    let spread = |i: usize| {
        batch.samples[i * per_sample..(i + 1) * per_sample].iter().fold(0.0f32, |m, v| m.max(v.abs()))
    };
    for i in 0..15 {
        assert!(spread(i) < 1e-9, "sample {i} is not at the current sigma: {}", spread(i));
    }
    for i in 15..20 {
        // 175 draws at sigma 0.5: the largest is far above 0.1.
        assert!(spread(i) > 0.1, "sample {i} is not at sigma_start: {}", spread(i));
    }
}

#[test]
fn each_domains_rollout_time_is_summed_over_the_iterations() {
    let mut cfg = PlannerConfig::default();
    cfg.planner.controller = ControllerKind::Cem;
    cfg.planner.n_samples = 8;
    cfg.planner.n_elites = 2;
    cfg.planner.iterations = 3;
    cfg.randomization.domains = 2;
    cfg.randomization.risk = pgcem_planner::config::RiskKind::Average;
    cfg.validate().unwrap();
    let mut controller = build_controller(&cfg, &cfg.task_spec::<pgcem_worker::task::push::PushModel>(), 1);
    controller.reset(1);
    let out = controller
        .plan(
            &PlanContext { step: 0, x0: &[0.0; 4], prior_action: None },
            &mut Flat { compute_s: 0.25, wait: std::time::Duration::from_millis(20) },
        )
        .unwrap();
    // Domain d reports 0.25 (d + 1) s per batch, three batches.
    let times: Vec<f64> = out.stats.domains.iter().map(|d| d.compute_s).collect();
    assert_eq!(times, [0.75, 1.5]);
    // The backend's wall time is summed too: three batches of at least 20 ms each
    // (a lower bound only: a slow machine takes longer, never less).
    assert!(out.stats.backend_s >= 0.06, "backend_s = {}", out.stats.backend_s);
}
