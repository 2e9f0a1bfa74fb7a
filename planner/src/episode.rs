//! One closed-loop push episode: at each 0.02 s control step take x0 from the
//! plant, plan with the chosen controller on a rollout backend, apply u0, step
//! the plant; record the paper's metrics, log every plan step to MCAP.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use pgcem_protocol::{CostParams, ACTION_DIM};
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::stats::quantile_sorted;
use pgcem_worker::task::cost::{constraint, is_success, orientation_error, position_error, stage_cost};
use pgcem_worker::task::observation::OBS_DIM;
use pgcem_worker::task::sampling::{sample_episode, EpisodeInit, TargetSampling};
use pgcem_worker::task::sim::PushSim;
use pgcem_worker::task::{PushModel, CONTROL_DT};

use crate::backend::RolloutBackend;
use crate::condition::Condition;
use crate::config::PlannerConfig;
use crate::controller::{build_controller, PlanContext};
use crate::foxglove::SceneDrawer;
use crate::mcap_log::{McapLogger, ReplayRecord, SamplesRecord, SetupRecord, StepRecord};
use crate::summary::EpisodeSummary;
use pgcem_worker::atomic_write::write_atomic;

/// Everything that defines one episode besides the backend.
#[derive(Clone, Debug)]
pub struct EpisodeSetup {
    pub config: PlannerConfig,
    pub object: ObjectSpec,
    pub condition: Condition,
    pub seed: u64,
    pub target_sampling: TargetSampling,
    /// Folder for `summary.json` and `plan.mcap`; `None` writes nothing.
    pub out_dir: Option<PathBuf>,
    pub log_samples: bool,
    /// Raised from outside (a signal handler): the episode ends at its next
    /// control step with an error and no summary.
    pub cancel: Option<Arc<AtomicBool>>,
}

/// Seconds between trace samples in the summary.
pub const TRACE_DT: f64 = 0.1;

/// The poses an episode starts from: a function of the seed alone, so every
/// controller faces the same initial and target poses.
pub fn episode_init(seed: u64, sampling: &TargetSampling) -> EpisodeInit {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    sample_episode(&mut rng, sampling)
}

/// Runs one episode on `backend`. `nominal` is the planner's scene; the plant is
/// a copy perturbed by `setup.condition`.
pub fn run_episode(
    setup: &EpisodeSetup,
    nominal: &Arc<PushModel>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
) -> Result<EpisodeSummary> {
    let cfg = &setup.config;
    let cost: CostParams = cfg.cost_params();
    let mut controller = build_controller(cfg, setup.seed);
    controller.reset(setup.seed);
    if controller.uses_prior() && prior.is_none() {
        bail!("controller '{}' needs a policy (--policy FILE)", cfg.planner.controller);
    }
    let plant_model =
        Arc::new(nominal.with_domain(&setup.condition.params()).context("building the plant model")?);
    let mut plant = PushSim::new(plant_model);
    let init = episode_init(setup.seed, &setup.target_sampling);
    plant.reset(&init);

    let mut logger = match &setup.out_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            remove_stale_outputs(dir)?;
            let opts = crate::mcap_log::LogOptions { log_samples: setup.log_samples };
            let mut log =
                McapLogger::create_with(dir.join("plan.mcap"), opts).context("creating plan.mcap")?;
            log.log_setup(&setup_record(setup, nominal, prior.as_deref(), backend))
                .context("writing plan.mcap")?;
            Some(log)
        }
        None => None,
    };
    let mut drawer = logger.as_ref().map(|_| SceneDrawer::new(nominal.clone()));

    let steps = (cfg.episode.duration_s / CONTROL_DT).round() as u64;
    let trace_every = (TRACE_DT / CONTROL_DT).round() as u64;
    let wall0 = Instant::now();
    let (mut total_cost, mut violations, mut first_success) = (0.0, 0u64, None);
    let (mut plan_ms, mut overhead_s, mut plan_s_sum) = (Vec::new(), 0.0, 0.0);
    let (mut pos_trace, mut ori_trace) = (Vec::new(), Vec::new());
    let domain_count = cfg.randomization.domains;
    let mut missing = MissingDomains::new(domain_count);
    let domain_seed = cfg.randomization.seed.unwrap_or(setup.seed);
    let mut obs = [0f32; OBS_DIM];
    let (mut mean, mut inv_var) = ([0f32; ACTION_DIM], [0f32; ACTION_DIM]);
    for step in 0..steps {
        if setup.cancel.as_ref().is_some_and(|c| c.load(Ordering::SeqCst)) {
            bail!("interrupted at control step {step} of {steps}");
        }
        let p = plant.poses();
        if step % trace_every == 0 {
            pos_trace.push(position_error(&p));
            ori_trace.push(orientation_error(&p.obj_quat, &p.target_quat).to_degrees());
        }
        let x0 = plant.state();
        let prior_action = prior.as_ref().map(|pr| {
            plant.observe(&mut obs);
            pr.eval_batch(&obs, 1, &mut mean, &mut inv_var);
            mean
        });
        let warm_start = controller.warm_start();
        let t0 = Instant::now();
        let out = controller
            .plan(&PlanContext { step, x0: &x0, prior_action }, backend)
            .with_context(|| format!("plan step {step}"))?;
        let dt = t0.elapsed().as_secs_f64();
        let t_start = plant.time();
        let planned_path = match (drawer.as_mut(), controller.last_batch()) {
            (Some(d), Some(b)) => d.planned_object_path(&x0, b.mean, b.residual, prior.as_deref()),
            _ => Vec::new(),
        };
        if let (Some(log), Some(b)) = (logger.as_mut(), controller.last_batch()) {
            if log.logs_samples() {
                log.log_samples(&SamplesRecord {
                    t_s: t_start,
                    step,
                    iteration: b.iteration,
                    n_samples: b.n_samples,
                    horizon: b.horizon,
                    action_dim: ACTION_DIM,
                    residual: b.residual,
                    samples: b.samples,
                    costs: b.costs,
                    violations: b.violations,
                })
                .context("writing plan.mcap")?;
            }
        }
        plan_ms.push(dt * 1e3);
        plan_s_sum += dt;
        let st = &out.stats;
        let compute: Vec<f64> = st.domains.iter().map(|d| d.compute_s).collect();
        let busy = if backend.concurrent_domains() {
            compute.iter().cloned().fold(0.0, f64::max)
        } else {
            compute.iter().sum()
        };
        let step_overhead = (st.backend_s - busy).max(0.0);
        overhead_s += step_overhead;
        missing.record(step, &st.lost_domains);
        let action: [f64; ACTION_DIM] = std::array::from_fn(|k| out.action[k] as f64);
        if !plant.step(&action) {
            bail!("the plant simulation diverged at t = {:.2} s", plant.time());
        }
        let p = plant.poses();
        total_cost += stage_cost(&p, &cost);
        let viol = constraint(&p, &cost.workspace) > 0.0;
        violations += viol as u64;
        if first_success.is_none() && is_success(&p) {
            first_success = Some(plant.time());
        }
        if let Some(log) = logger.as_mut() {
            let replay = ReplayRecord {
                step,
                x0: x0.clone(),
                prior_action: prior_action.map(|m| m.map(f64::from)),
                warm_start,
                sample_seed: setup.seed,
                domain_seed,
                missing_domains: st.lost_domains.clone(),
                action: out.action.map(f64::from),
            };
            log.log_replay(plant.time(), &replay).context("writing plan.mcap")?;
            let rec = StepRecord {
                t_s: plant.time(),
                step,
                object_pos: p.obj_pos,
                object_quat: p.obj_quat,
                target_pos: p.target_pos,
                target_quat: p.target_quat,
                gripper_pos: p.grip_pos,
                control: action,
                policy_mean: prior_action.map(|m| m.map(|v| v as f64)),
                mean_residual: if controller.uses_prior() && st.iterations > 0 {
                    Some(st.mean_u0.map(|v| v as f64))
                } else {
                    None
                },
                mean_sigma: st.mean_sigma,
                elite_mean_cost: st.elite_mean_cost,
                best_cost: st.best_cost,
                median_cost: st.median_cost,
                domain_cost_mean: st.domains.iter().map(|d| d.cost_mean).collect(),
                domain_cost_min: st.domains.iter().map(|d| d.cost_min).collect(),
                feasible_count: st.feasible as u32,
                sample_count: st.n_samples as u32,
                domain_compute_ms: compute.iter().map(|c| c * 1e3).collect(),
                domain_worker_pid: st.domains.iter().map(|d| d.worker_pid).collect(),
                ipc_ms: step_overhead * 1e3,
                plan_ms: dt * 1e3,
                pos_err_m: position_error(&p),
                ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
                violation: viol,
                missing_domains: st.lost_domains.clone(),
            };
            if let Some(d) = drawer.as_ref() {
                log.log_scene(rec.t_s, &d.scene(&plant, &planned_path)).context("writing plan.mcap")?;
            }
            log.log_step(&rec).context("writing plan.mcap")?;
        }
    }
    let p = plant.poses();
    let mut sorted = plan_ms.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let summary = EpisodeSummary {
        controller: cfg.planner.controller,
        object: setup.object.clone(),
        condition: setup.condition,
        domains: cfg.randomization.domains,
        risk: cfg.randomization.risk,
        backend: backend.name().into(),
        engine: pgcem_worker::engine_of(plant.pm.physics),
        seed: setup.seed,
        success: is_success(&p),
        final_pos_err_m: position_error(&p),
        final_ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
        total_cost,
        time_to_success_s: first_success,
        violation_pct: crate::summary::violation_pct(violations, steps),
        plan_steps: steps,
        plan_ms_median: quantile_sorted(&sorted, 0.5).unwrap_or(0.0),
        plan_ms_p99: quantile_sorted(&sorted, 0.99).unwrap_or(0.0),
        ipc_overhead_pct: if plan_s_sum > 0.0 { 100.0 * overhead_s / plan_s_sum } else { 0.0 },
        duration_s: plant.time(),
        lost_domains: missing.lost(),
        missed_steps: missing.missed.clone(),
        pos_err_trace: pos_trace,
        ori_err_trace: ori_trace,
        trace_dt_s: TRACE_DT,
        initial_pose: init.object,
        target_pose: init.target,
        wall_s: wall0.elapsed().as_secs_f64(),
    };
    if let Some(log) = logger.as_mut() {
        log.log_summary(&summary).context("writing plan.mcap")?;
        log.finish().context("finishing plan.mcap")?;
    }
    if let Some(dir) = &setup.out_dir {
        let path = dir.join("summary.json");
        write_atomic(&path, (serde_json::to_string_pretty(&summary)? + "\n").as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(summary)
}

/// The outputs of an earlier run into the same folder: removed when a run starts,
/// so an interrupted rerun never leaves an old `summary.json` next to its own log
/// (`plan.mcap` is truncated when it is created; `errors.png` is the plot
/// `pgcem episode` draws from the summary).
pub const OUTPUT_FILES: [&str; 3] = ["summary.json", "plan.mcap", "errors.png"];

fn remove_stale_outputs(dir: &Path) -> Result<()> {
    for name in OUTPUT_FILES {
        let path = dir.join(name);
        match std::fs::remove_file(&path) {
            Ok(()) => tracing::info!("removed {} of an earlier run", path.display()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing the old {}", path.display())),
        }
    }
    Ok(())
}

/// What replay needs once, for `/episode/setup`.
fn setup_record(
    setup: &EpisodeSetup,
    nominal: &PushModel,
    prior: Option<&dyn Prior>,
    backend: &dyn RolloutBackend,
) -> SetupRecord {
    let config_toml = setup.config.to_toml_string();
    SetupRecord {
        engine: crate::replay::engine_version(),
        config_checksum: crate::replay::checksum_hex(config_toml.as_bytes()),
        config_toml,
        seed: setup.seed,
        object: setup.object.label(),
        condition: setup.condition.as_str().into(),
        backend: backend.name().into(),
        domains: setup.config.randomization.domains,
        state_len: nominal.state_len(),
        policy_checksum: prior.map(|p| format!("{:016x}", p.checksum())),
    }
}

/// Per domain: the plan steps it missed, and since when it is missing. A domain
/// that answers again is back (its missed steps stay counted); one still missing
/// at the end is lost.
struct MissingDomains {
    missed: Vec<u64>,
    since: Vec<Option<u64>>,
}

impl MissingDomains {
    fn new(domains: usize) -> Self {
        Self { missed: vec![0; domains], since: vec![None; domains] }
    }

    /// Step `step` had no result from the domains in `missing`.
    fn record(&mut self, step: u64, missing: &[usize]) {
        for d in 0..self.missed.len() {
            if missing.contains(&d) {
                self.missed[d] += 1;
                if self.since[d].is_none() {
                    tracing::warn!(
                        "domain {d} gave no result at plan step {step}; planning with the other domains until it answers again"
                    );
                    self.since[d] = Some(step);
                }
            } else if let Some(since) = self.since[d].take() {
                tracing::info!(
                    "domain {d} is back at plan step {step} after missing {} plan steps",
                    step - since
                );
            }
        }
    }

    /// Domains still missing at the end, with a warning each.
    fn lost(&self) -> Vec<usize> {
        let lost: Vec<usize> = (0..self.since.len()).filter(|&d| self.since[d].is_some()).collect();
        for &d in &lost {
            tracing::warn!(
                "domain {d} lost: no result since plan step {} ({} plan steps missed)",
                self.since[d].unwrap_or(0),
                self.missed[d]
            );
        }
        lost
    }
}
