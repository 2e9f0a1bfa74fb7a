//! The controllers on a toy problem with a known optimum: a 1-D point mass that
//! must come to rest at a target. The test double below is a `RolloutBackend`
//! that reads the first action coordinate as a force and ignores the others in
//! the dynamics; like the real rollout it applies u = clip(mu_pi(x_t) + du_t) for
//! residual batches and adds eta * du^T Sigma_pi^-1 du (Eq. (12), known
//! Sigma_pi = SIGMA_PI^2 I) to J, and reports C of Eq. (13) for a wall at
//! `wall`: c(x) = pos - wall.

use pgcem_planner::backend::{BackendError, Batch, BatchResult, DomainResult, RolloutBackend};
use pgcem_planner::config::{ControllerKind, PlannerConfig, RiskKind, WorkerLossPolicy};
use pgcem_planner::controller::{build_controller, Controller, PlanContext, PlanStats};
use pgcem_protocol::DomainParams;
use pgcem_worker::task::push::params::{CostParams, DomainScales};
use pgcem_worker::task::push::ACTION_DIM;

const DT: f64 = 0.02;
const FORCE: f64 = 2.0; // N at |u| = 1
const DAMPING: f64 = 0.5; // 1/s, scaled by the domain's friction
const SIGMA_PI: f64 = 0.5;
const TARGET: f64 = 0.5;

type Prior = fn(&[f64; 2]) -> [f32; ACTION_DIM];

/// Point-mass plant and rollout model.
#[derive(Clone, Copy)]
struct Toy {
    wall: f64,
    /// Samples whose first force exceeds this diverge (J = C = +inf).
    diverge_above: f32,
}

impl Toy {
    fn new() -> Self {
        Self { wall: f64::INFINITY, diverge_above: f32::INFINITY }
    }

    /// One control step of x = [pos, vel] under force command u in [-1, 1].
    fn step(&self, x: &mut [f64; 2], u: f64, d: DomainParams) {
        let d = DomainScales::decode(&d).expect("the push task's domain parameters");
        let acc = FORCE * u / d.mass_scale - DAMPING * d.friction_scale * x[1];
        x[1] += acc * DT;
        x[0] += x[1] * DT;
    }

    fn state_cost(x: &[f64; 2]) -> f64 {
        (x[0] - TARGET).powi(2) + 0.1 * x[1].powi(2)
    }
}

/// A `RolloutBackend` over the toy, recording what it was asked.
struct ToyBackend {
    toy: Toy,
    prior: Prior,
    calls: usize,
    seen_domains: Vec<Vec<DomainParams>>,
    /// (step, domain) pairs to report as lost.
    lose: Vec<(u64, usize)>,
    /// J of every sample in every domain that answered the last batch.
    last_costs: Vec<Vec<f64>>,
}

impl ToyBackend {
    fn new(toy: Toy, prior: Prior) -> Self {
        Self { toy, prior, calls: 0, seen_domains: Vec::new(), lose: Vec::new(), last_costs: Vec::new() }
    }

    /// J and C of one sample in one domain.
    fn rollout(&self, batch: &Batch<'_>, seq: &[f32], d: DomainParams) -> (f64, f64) {
        if seq[0] > self.toy.diverge_above {
            return (f64::INFINITY, f64::INFINITY);
        }
        let cost = CostParams::decode(&batch.task_params).expect("the push task's parameters");
        let mut x = [batch.x0[0], batch.x0[1]];
        let (mut j, mut c) = (0.0, 0.0);
        for du in seq.chunks_exact(ACTION_DIM) {
            let u0 = if batch.residual {
                let prior = (self.prior)(&x);
                // Eq. (12): eta * du^T Sigma_pi^-1 du, Sigma_pi = SIGMA_PI^2 I.
                let kl: f64 = du.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / (SIGMA_PI * SIGMA_PI);
                j += batch.kl_weight * kl;
                (f64::from(prior[0]) + f64::from(du[0])).clamp(-1.0, 1.0)
            } else {
                f64::from(du[0]).clamp(-1.0, 1.0)
            };
            j += cost.w_pos * Toy::state_cost(&x);
            c += (x[0] - self.toy.wall).max(0.0);
            self.toy.step(&mut x, u0, d);
        }
        j += cost.terminal_weight * cost.w_pos * Toy::state_cost(&x);
        c += (x[0] - self.toy.wall).max(0.0);
        (j, c)
    }
}

impl RolloutBackend for ToyBackend {
    fn name(&self) -> &'static str {
        "toy"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        self.calls += 1;
        self.seen_domains.push(batch.domains.to_vec());
        let len = batch.horizon * ACTION_DIM;
        assert_eq!(batch.samples.len(), batch.n_samples * len);
        let mut result = BatchResult::default();
        self.last_costs.clear();
        for (k, &d) in batch.domains.iter().enumerate() {
            if self.lose.contains(&(batch.step, k)) {
                result.lost.push(k);
                continue;
            }
            let (costs, violations): (Vec<f64>, Vec<f64>) =
                batch.samples.chunks_exact(len).map(|seq| self.rollout(batch, seq, d)).unzip();
            self.last_costs.push(costs.clone());
            result.domains.push(DomainResult {
                domain: k,
                diverged: costs.iter().filter(|c| c.is_infinite()).count() as u32,
                costs,
                violations,
                compute_s: 0.001,
                worker_pid: 4242,
            });
        }
        if result.domains.is_empty() {
            return Err(BackendError::AllDomainsLost { step: batch.step, iteration: batch.iteration });
        }
        Ok(result)
    }
}

fn prior_zero(_: &[f64; 2]) -> [f32; ACTION_DIM] {
    [0.0; ACTION_DIM]
}

/// A prior that pushes the wrong way, with other coordinates non-zero.
fn prior_away(_: &[f64; 2]) -> [f32; ACTION_DIM] {
    [-0.4, 0.2, -0.1, 0.3, 0.0, -0.2, 0.1]
}

/// A decent PD prior towards the target (it ignores any wall).
fn prior_pd(x: &[f64; 2]) -> [f32; ACTION_DIM] {
    let mut u = [0.0; ACTION_DIM];
    u[0] = (4.0 * (TARGET - x[0]) - 2.0 * x[1]).clamp(-1.0, 1.0) as f32;
    u
}

/// The nominal domain of the push task's parameters.
fn nominal() -> DomainParams {
    DomainScales::NOMINAL.encode()
}

fn config(controller: ControllerKind) -> PlannerConfig {
    let mut cfg = PlannerConfig::default();
    cfg.planner.controller = controller;
    cfg.validate().unwrap();
    cfg
}

struct Trace {
    actions: Vec<[f32; ACTION_DIM]>,
    priors: Vec<[f32; ACTION_DIM]>,
    states: Vec<[f64; 2]>,
    stats: Vec<PlanStats>,
}

/// Closed loop: plan, apply the action to the nominal plant, repeat.
fn run(cfg: &PlannerConfig, seed: u64, backend: &mut ToyBackend, steps: u64) -> Result<Trace, BackendError> {
    let mut controller: Box<dyn Controller> =
        build_controller(cfg, &cfg.task_spec::<pgcem_worker::task::push::PushModel>(), seed);
    controller.reset(seed);
    let mut x = [0.0, 0.0];
    let mut trace = Trace { actions: vec![], priors: vec![], states: vec![x], stats: vec![] };
    for step in 0..steps {
        let prior = (backend.prior)(&x);
        let ctx = PlanContext { step, x0: &x, prior_action: Some(&prior) };
        let out = controller.plan(&ctx, backend)?;
        for &v in &out.action {
            assert!(v.is_finite() && (-1.0..=1.0).contains(&v), "action {:?}", out.action);
        }
        backend.toy.step(&mut x, f64::from(out.action[0]), nominal());
        trace.actions.push(out.action.try_into().expect("a 7-D action"));
        trace.priors.push(prior);
        trace.states.push(x);
        trace.stats.push(out.stats);
    }
    Ok(trace)
}

#[test]
fn cem_reaches_the_target_and_stays() {
    let cfg = config(ControllerKind::Cem);
    let mut backend = ToyBackend::new(Toy::new(), prior_zero);
    let t = run(&cfg, 1, &mut backend, 250).unwrap();
    assert_eq!(backend.calls, 250, "K = 1: one batch per control step");
    let last = t.states.last().unwrap();
    assert!((last[0] - TARGET).abs() < 0.03, "final position {last:?}");
    assert!(last[1].abs() < 0.05, "final velocity {last:?}");
    // It got there early and stayed: the last 2 s all within 5 cm.
    for x in &t.states[150..] {
        assert!((x[0] - TARGET).abs() < 0.05, "{x:?}");
    }
    // The plan's best cost fell by orders of magnitude from the start.
    let (first, end) = (t.stats[0].best_cost, t.stats[249].best_cost);
    assert!(end < 0.01 * first, "best cost {first} -> {end}");
}

/// A PD prior that aims 15 cm short of the target: alone it comes to rest at 0.35.
fn prior_pd_short(x: &[f64; 2]) -> [f32; ACTION_DIM] {
    let mut u = [0.0; ACTION_DIM];
    u[0] = (4.0 * (TARGET - 0.15 - x[0]) - 2.0 * x[1]).clamp(-1.0, 1.0) as f32;
    u
}

#[test]
fn pg_cem_with_small_eta_corrects_a_prior_that_fails_alone() {
    // The prior alone (the policy controller) stops 15 cm short of the target...
    let mut backend = ToyBackend::new(Toy::new(), prior_pd_short);
    let alone = run(&config(ControllerKind::Policy), 2, &mut backend, 200).unwrap();
    let end = alone.states.last().unwrap()[0];
    assert!((end - (TARGET - 0.15)).abs() < 0.01, "the prior alone ends at {end}");
    // ...PG-CEM at Table I's eta = 0.01 reaches it: only its residuals can get it there
    // (at rest at the target the prior pushes back with -0.6, the residual holds +0.6).
    let t = run(&config(ControllerKind::PgCem), 2, &mut backend, 200).unwrap();
    let last = t.states.last().unwrap();
    assert!((last[0] - TARGET).abs() < 0.03, "final position {last:?}");
    let (_, _, force) = deviation_from_prior(&t);
    assert!(force > 0.3, "mean force residual {force}: PG-CEM did not push beyond its prior");
}

/// Over steps 20..: (largest |u - mu_pi| of any coordinate, mean |u - mu_pi| over
/// all coordinates, mean signed u_0 - mu_pi,0 of the force coordinate).
fn deviation_from_prior(t: &Trace) -> (f32, f32, f32) {
    let pairs = || t.actions.iter().zip(&t.priors).skip(20);
    let devs: Vec<f32> =
        pairs().flat_map(|(a, p)| a.iter().zip(p).map(|(x, y)| (x - y).abs()).collect::<Vec<_>>()).collect();
    let max = devs.iter().copied().fold(0.0, f32::max);
    let mean = devs.iter().sum::<f32>() / devs.len() as f32;
    let force = pairs().map(|(a, p)| a[0] - p[0]).sum::<f32>() / pairs().count() as f32;
    (max, mean, force)
}

#[test]
fn pg_cem_with_huge_eta_returns_the_prior_action() {
    let mut cfg = config(ControllerKind::PgCem);
    cfg.planner.sigma_min = 0.01;
    cfg.cost.eta = 1e6;
    let mut backend = ToyBackend::new(Toy::new(), prior_away);
    let (max, mean, force) = deviation_from_prior(&run(&cfg, 3, &mut backend, 60).unwrap());
    // The residual mean is only the noise of 8-elite estimates (about
    // sigma / sqrt(8) per update): small, and without a drift.
    assert!(
        max < 0.15 && mean < 0.035 && force.abs() < 0.03,
        "huge eta: max {max} mean {mean} force {force}"
    );

    // Control: without the KL term the planner overrides the bad prior
    // (it pushes towards the target, opposite to the prior).
    cfg.cost.eta = 0.0;
    let mut backend = ToyBackend::new(Toy::new(), prior_away);
    let (max, _, force) = deviation_from_prior(&run(&cfg, 3, &mut backend, 60).unwrap());
    assert!(force > 0.15 && max > 0.5, "eta = 0 kept the prior: max {max} force {force}");
}

#[test]
fn pg_ccem_keeps_elites_feasible_and_respects_the_wall() {
    // The cost pulls the mass to 0.5, through a wall at 0.3; the prior is neutral.
    let wall = 0.3;
    let toy = Toy { wall, ..Toy::new() };
    let cfg = config(ControllerKind::PgCcem);
    assert!(cfg.constraint_scoring());
    let mut backend = ToyBackend::new(toy, prior_zero);
    let t = run(&cfg, 4, &mut backend, 150).unwrap();
    let mut steps_with_feasible = 0;
    for (k, s) in t.stats.iter().enumerate() {
        if s.feasible > 0 {
            steps_with_feasible += 1;
            assert_eq!(
                s.elite_feasible,
                s.feasible.min(s.n_elites),
                "step {k}: an infeasible elite was chosen"
            );
            assert_eq!(s.best_score, s.best_cost, "step {k}: the best sample is feasible, so S = J");
        }
    }
    assert!(steps_with_feasible >= 140, "only {steps_with_feasible} steps had a feasible sample");
    let max_pos = t.states.iter().map(|x| x[0]).fold(f64::MIN, f64::max);
    assert!(max_pos <= wall + 0.005, "pg-ccem crossed the wall: {max_pos}");
    assert!(max_pos > wall - 0.02, "pg-ccem should push up to the wall: {max_pos}");

    // The same problem ranked by J alone goes through the wall to the target,
    // choosing infeasible elites on the way.
    let cfg = config(ControllerKind::PgCem);
    let mut backend = ToyBackend::new(toy, prior_zero);
    let t = run(&cfg, 4, &mut backend, 150).unwrap();
    let max_pos = t.states.iter().map(|x| x[0]).fold(f64::MIN, f64::max);
    assert!(max_pos > wall + 0.1, "pg-cem without constraints stayed behind the wall: {max_pos}");
    assert!(t.stats.iter().any(|s| s.elite_feasible < s.feasible.min(s.n_elites)));
}

#[test]
fn constraint_switch_works_for_cem_too() {
    let wall = 0.3;
    let toy = Toy { wall, ..Toy::new() };
    let mut cfg = config(ControllerKind::Cem);
    cfg.constraints.enabled = true;
    let mut backend = ToyBackend::new(toy, prior_zero);
    let t = run(&cfg, 5, &mut backend, 150).unwrap();
    let max_pos = t.states.iter().map(|x| x[0]).fold(f64::MIN, f64::max);
    assert!(max_pos <= wall + 0.005, "constrained cem crossed the wall: {max_pos}");
}

fn randomized(controller: ControllerKind, risk: RiskKind) -> PlannerConfig {
    let mut cfg = config(controller);
    cfg.randomization.domains = 4;
    cfg.randomization.risk = risk;
    cfg.validate().unwrap();
    cfg
}

#[test]
fn same_seed_same_actions_other_seed_other_actions() {
    for cfg in [
        config(ControllerKind::Cem),
        config(ControllerKind::PgCem),
        randomized(ControllerKind::PgCcem, RiskKind::Cvar),
        randomized(ControllerKind::PgCem, RiskKind::ExpWeight),
    ] {
        let actions = |seed| {
            let mut backend = ToyBackend::new(Toy { wall: 0.4, ..Toy::new() }, prior_pd);
            let t = run(&cfg, seed, &mut backend, 30).unwrap();
            (t.actions, backend.seen_domains)
        };
        let (a, da) = actions(9);
        let (b, db) = actions(9);
        assert_eq!(a, b, "{}: same seed, different actions", cfg.planner.controller);
        assert_eq!(da, db);
        let (c, dc) = actions(10);
        assert_ne!(a, c, "{}: the seed has no effect", cfg.planner.controller);
        if cfg.randomization.domains > 1 {
            assert_ne!(da, dc);
        }
    }
}

#[test]
fn reset_replays_the_episode() {
    let cfg = randomized(ControllerKind::PgCem, RiskKind::Average);
    let mut controller = build_controller(&cfg, &cfg.task_spec::<pgcem_worker::task::push::PushModel>(), 5);
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    let mut episode = |c: &mut Box<dyn Controller>| {
        c.reset(5);
        (0..10u64)
            .map(|step| {
                let x = [0.01 * step as f64, 0.0];
                let ctx = PlanContext { step, x0: &x, prior_action: Some(&prior_pd(&x)) };
                c.plan(&ctx, &mut backend).unwrap().action
            })
            .collect::<Vec<_>>()
    };
    let first = episode(&mut controller);
    let second = episode(&mut controller);
    assert_eq!(first, second);
}

/// A(Y) of Section III-D for D = 4 equally likely domains, written out for the
/// default beta = 0.5 and alpha = 1 (independent of `pgcem_planner::risk`).
fn aggregate_by_hand(risk: RiskKind, y: &[f64]) -> f64 {
    assert_eq!(y.len(), 4);
    let mut sorted = y.to_vec();
    sorted.sort_by(f64::total_cmp);
    match risk {
        RiskKind::Average => y.iter().sum::<f64>() / 4.0,
        RiskKind::WorstCase => sorted[3],
        // CVaR_0.5 of 4 values: the mean of the worst two.
        RiskKind::Cvar => 0.5 * (sorted[2] + sorted[3]),
        RiskKind::ExpWeight => {
            let w: Vec<f64> = y.iter().map(|v| v.exp()).collect();
            y.iter().zip(&w).map(|(v, w)| v * w).sum::<f64>() / w.iter().sum::<f64>()
        }
        RiskKind::Nominal => unreachable!("one domain"),
    }
}

#[test]
fn randomized_domains_reach_the_backend() {
    let mut cfg = randomized(ControllerKind::PgCem, RiskKind::WorstCase);
    cfg.planner.iterations = 2;
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    let t = run(&cfg, 6, &mut backend, 5).unwrap();
    assert_eq!(backend.calls, 10, "K = 2 batches per step");
    for doms in &backend.seen_domains {
        assert_eq!(doms.len(), 4);
        for d in doms {
            let d = DomainScales::decode(d).unwrap();
            assert!((0.5..=2.0).contains(&d.mass_scale) && (0.3..=2.0).contains(&d.friction_scale), "{d:?}");
        }
    }
    assert_ne!(backend.seen_domains[0], backend.seen_domains[1], "resampled every iteration");
    let s = &t.stats[4];
    assert_eq!(s.iterations, 2);
    assert_eq!(s.domains.len(), 4);
    for (k, d) in s.domains.iter().enumerate() {
        assert_eq!(d.domain, k);
        let theta = DomainScales::decode(&backend.seen_domains[9][k]).unwrap();
        assert_eq!(
            (d.params.get("mass_scale"), d.params.get("friction_scale")),
            (Some(theta.mass_scale), Some(theta.friction_scale)),
            "stats carry the last iteration's theta"
        );
        assert!((d.compute_s - 0.002).abs() < 1e-12, "compute_s sums the 2 iterations");
        assert_eq!(d.worker_pid, 4242);
        let costs = &backend.last_costs[k];
        assert_eq!(d.cost_min, costs.iter().copied().fold(f64::INFINITY, f64::min));
        assert_eq!(d.cost_mean, costs.iter().sum::<f64>() / costs.len() as f64);
    }

    // Each aggregator: the best sample is the one of lowest A(J_1..J_4) (plain CEM
    // scoring, S = J), and best_cost is that aggregated value. Taking, say, the
    // first domain's J or the mean under worst-case fails here (checked once by
    // hand: returning `y[0]` from `RiskAggregator::WorstCase` fails this test).
    for risk in [RiskKind::WorstCase, RiskKind::Average, RiskKind::Cvar, RiskKind::ExpWeight] {
        let cfg = randomized(ControllerKind::PgCem, risk);
        let mut backend = ToyBackend::new(Toy::new(), prior_pd);
        let t = run(&cfg, 6, &mut backend, 3).unwrap();
        let n = backend.last_costs[0].len();
        let expected = (0..n)
            .map(|i| {
                let y: Vec<f64> = backend.last_costs.iter().map(|c| c[i]).collect();
                aggregate_by_hand(risk, &y)
            })
            .fold(f64::INFINITY, f64::min);
        let best = t.stats[2].best_cost;
        assert!(
            (best - expected).abs() <= 1e-9 * expected.abs(),
            "{risk:?}: best_cost {best}, by hand {expected}"
        );
    }

    // Nominal planning sends exactly the nominal domain.
    let cfg = config(ControllerKind::PgCem);
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    run(&cfg, 6, &mut backend, 3).unwrap();
    assert!(backend.seen_domains.iter().all(|d| d == &[nominal()]));
}

#[test]
fn diverged_samples_stay_out_of_the_elite_fit() {
    // Samples whose first force exceeds -0.2 diverge: at sigma_start = 0.1 around a
    // zero mean only a few of the 96 stay finite, fewer than the 8 elites. Before
    // the fix the diverged ones filled the elite set and pulled the fitted mean
    // towards 0; fitted on the finite ones only, the step-0 mean of the force
    // coordinate is the mean of values that are all <= -0.2.
    let cfg = config(ControllerKind::Cem);
    let toy = Toy { diverge_above: -0.2, ..Toy::new() };
    let mut backend = ToyBackend::new(toy, prior_zero);
    let t = run(&cfg, 11, &mut backend, 1).unwrap();
    let s = &t.stats[0];
    assert!(s.feasible > 0 && s.feasible < s.n_elites, "want 0 < finite < n_elites, got {}", s.feasible);
    assert!(s.mean_u0[0] <= -0.2, "diverged controls entered the fit: mean u0 {}", s.mean_u0[0]);
}

#[test]
fn lost_domains_continue_or_stop_by_configuration() {
    let mut cfg = randomized(ControllerKind::PgCem, RiskKind::Average);
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    backend.lose = vec![(3, 1), (3, 2)];
    let t = run(&cfg, 7, &mut backend, 6).unwrap();
    assert_eq!(t.stats[3].lost_domains, [1, 2]);
    assert_eq!(t.stats[3].domains.iter().map(|d| d.domain).collect::<Vec<_>>(), [0, 3]);
    assert!(t.stats[4].lost_domains.is_empty());

    cfg.runtime.on_worker_loss = WorkerLossPolicy::Stop;
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    backend.lose = vec![(3, 2)];
    match run(&cfg, 7, &mut backend, 6) {
        Err(BackendError::WorkerLost { domain: 2, .. }) => {}
        other => panic!("expected WorkerLost for domain 2, got {:?}", other.err()),
    }

    cfg.runtime.on_worker_loss = WorkerLossPolicy::Continue;
    let mut backend = ToyBackend::new(Toy::new(), prior_pd);
    backend.lose = (0..4).map(|d| (2, d)).collect();
    assert!(matches!(run(&cfg, 7, &mut backend, 6), Err(BackendError::AllDomainsLost { step: 2, .. })));
}

#[test]
fn diverged_samples_never_produce_nan() {
    for controller in [ControllerKind::Cem, ControllerKind::PgCcem] {
        let mut cfg = randomized(controller, RiskKind::ExpWeight);
        cfg.randomization.exp_alpha = 5.0;
        // Every sample whose first value exceeds -0.05 diverges: most of them.
        let toy = Toy { wall: 0.2, diverge_above: -0.05 };
        let mut backend = ToyBackend::new(toy, prior_pd);
        let t = run(&cfg, 8, &mut backend, 40).unwrap();
        for s in &t.stats {
            for v in [s.mean_sigma, s.best_cost, s.elite_mean_cost, s.median_cost, s.best_score] {
                assert!(!v.is_nan(), "{controller}: NaN in {s:?}");
            }
            assert!(s.mean_u0.iter().all(|v| v.is_finite()));
        }
        assert!(
            t.stats.iter().any(|s| s.median_cost == f64::INFINITY),
            "the test should produce divergences"
        );
        assert!(t
            .stats
            .iter()
            .all(|s| s.domains.iter().all(|d| d.cost_mean.is_finite() || d.diverged == 96)));
    }
    // Every sample diverges: the distribution is kept and actions stay finite.
    let cfg = config(ControllerKind::Cem);
    let toy = Toy { diverge_above: -2.0, ..Toy::new() };
    let mut backend = ToyBackend::new(toy, prior_zero);
    let t = run(&cfg, 8, &mut backend, 5).unwrap();
    assert!(t.actions.iter().all(|a| a.iter().all(|v| *v == 0.0)), "{:?}", t.actions);
    assert!(t.stats.iter().all(|s| s.best_cost == f64::INFINITY && s.feasible == 0));
}

#[test]
fn policy_controller_applies_the_prior_without_rollouts() {
    let cfg = config(ControllerKind::Policy);
    let mut backend = ToyBackend::new(Toy::new(), prior_away);
    let t = run(&cfg, 0, &mut backend, 5).unwrap();
    assert_eq!(backend.calls, 0);
    assert!(t.actions.iter().all(|a| *a == prior_away(&[0.0; 2])));
    assert!(t.stats.iter().all(|s| s.iterations == 0));
}

#[test]
fn prior_guided_controllers_need_the_prior() {
    for kind in [ControllerKind::Policy, ControllerKind::PgCem, ControllerKind::PgCcem] {
        let mut c = build_controller(
            &config(kind),
            &config(kind).task_spec::<pgcem_worker::task::push::PushModel>(),
            0,
        );
        assert_eq!(c.kind(), kind);
        assert!(c.uses_prior());
        let mut backend = ToyBackend::new(Toy::new(), prior_zero);
        let ctx = PlanContext { step: 0, x0: &[0.0, 0.0], prior_action: None };
        let err = c.plan(&ctx, &mut backend).unwrap_err();
        assert!(err.to_string().contains(kind.as_str()), "{err}");
    }
    let c = build_controller(
        &config(ControllerKind::Cem),
        &config(ControllerKind::Cem).task_spec::<pgcem_worker::task::push::PushModel>(),
        0,
    );
    assert!(!c.uses_prior());
}

#[test]
fn stats_serialize_to_json() {
    let cfg = randomized(ControllerKind::PgCcem, RiskKind::Cvar);
    let mut backend = ToyBackend::new(Toy { wall: 0.3, ..Toy::new() }, prior_pd);
    let t = run(&cfg, 1, &mut backend, 2).unwrap();
    let s = &t.stats[1];
    let v: serde_json::Value = serde_json::from_str(&serde_json::to_string(s).unwrap()).unwrap();
    let f = |key: &str| v[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number in {v}"));
    let u = |key: &str| v[key].as_u64().unwrap_or_else(|| panic!("{key} missing or not an integer in {v}"));
    let mean_u0: Vec<f32> = serde_json::from_value(v["mean_u0"].clone()).unwrap();
    assert_eq!(mean_u0, s.mean_u0);
    for (key, value) in [
        ("mean_sigma", s.mean_sigma),
        ("best_cost", s.best_cost),
        ("elite_mean_cost", s.elite_mean_cost),
        ("median_cost", s.median_cost),
        ("best_score", s.best_score),
        ("backend_s", s.backend_s),
    ] {
        assert!(value.is_finite(), "{key} = {value}: pick a run where it is finite");
        assert_eq!(f(key), value, "{key}");
    }
    assert_eq!(u("feasible"), s.feasible as u64);
    assert_eq!(u("elite_feasible"), s.elite_feasible as u64);
    assert_eq!(u("n_samples"), 96);
    assert_eq!(u("n_elites"), 8);
    assert_eq!(u("iterations"), 1);
    let lost: Vec<usize> = serde_json::from_value(v["lost_domains"].clone()).unwrap();
    assert_eq!(lost, s.lost_domains);
    let domains = v["domains"].as_array().unwrap();
    assert_eq!(domains.len(), 4);
    for (j, d) in domains.iter().zip(&s.domains) {
        assert_eq!(j["domain"].as_u64(), Some(d.domain as u64));
        let params = j["params"].as_object().unwrap();
        assert_eq!(params.len(), 2, "{params:?}");
        assert_eq!(params["mass_scale"].as_f64(), d.params.get("mass_scale"));
        assert_eq!(params["friction_scale"].as_f64(), d.params.get("friction_scale"));
        assert_eq!(j["cost_mean"].as_f64(), Some(d.cost_mean));
        assert_eq!(j["cost_min"].as_f64(), Some(d.cost_min));
        assert_eq!(j["diverged"].as_u64(), Some(u64::from(d.diverged)));
        assert_eq!(j["compute_s"].as_f64(), Some(d.compute_s));
        assert_eq!(j["worker_pid"].as_u64(), Some(u64::from(d.worker_pid)));
    }
}
