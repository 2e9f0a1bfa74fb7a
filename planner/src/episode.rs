//! One closed-loop episode of a task: at each control step (0.02 s for the push
//! task) take x0 from the plant, plan with the chosen controller on a rollout
//! backend, apply u0, step the plant; record the paper's metrics, log every plan
//! step to MCAP.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::stats::quantile_sorted;
use pgcem_worker::task::plant::Sim;
use pgcem_worker::task::plant::{EpisodeInit, PlantTask, TargetSampling};
use pgcem_worker::task::pose::{orientation_error, position_error, PoseState};

use crate::backend::RolloutBackend;
use crate::condition::Condition;
use crate::config::PlannerConfig;
use crate::controller::{build_controller, EvaluatedBatch, PlanContext, PlanStats};
use crate::foxglove::SceneDrawer;
use crate::mcap_log::{McapLogger, ReplayRecord, SamplesRecord, SetupRecord, StepRecord};
use crate::out_dir::OutDir;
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
    /// Folder for `summary.json` and `plan.mcap`, locked for this run
    /// ([`OutDir::lock`]); `None` writes nothing.
    pub out_dir: Option<Arc<OutDir>>,
    pub log_samples: bool,
    /// Raised from outside (a signal handler): the episode ends at its next
    /// control step with an error and no summary.
    pub cancel: Option<Arc<AtomicBool>>,
}

/// Seconds between trace samples in the summary.
pub const TRACE_DT: f64 = 0.1;

/// The poses an episode of task `T` starts from: a function of the seed alone, so
/// every controller faces the same initial and target poses.
pub fn episode_init<T: PlantTask>(seed: u64, sampling: &TargetSampling) -> EpisodeInit {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    T::sample_episode(&mut rng, sampling)
}

/// Where an episode stands after one control step, for a live display
/// ([`run_episode_with_progress`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepProgress {
    /// Control steps done (1 after the first).
    pub done: u64,
    /// Control steps of the whole episode.
    pub steps: u64,
    /// Plant time (s).
    pub t_s: f64,
    /// Position error of the object now (m).
    pub pos_err_m: f64,
    /// Orientation error of the object now (deg).
    pub ori_err_deg: f64,
    /// The time of the first success, if there was one.
    pub first_success_s: Option<f64>,
}

/// Runs one episode on `backend`. `nominal` is the planner's scene; the plant is
/// a copy perturbed by `setup.condition`.
pub fn run_episode<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
) -> Result<EpisodeSummary> {
    run_episode_with_progress(setup, nominal, prior, backend, &mut |_| {})
}

/// [`run_episode`], calling `progress` after every control step.
pub fn run_episode_with_progress<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
    progress: &mut dyn FnMut(&StepProgress),
) -> Result<EpisodeSummary> {
    let cfg = &setup.config;
    let task = cfg.task_spec::<T>();
    let params = T::decode_params(&task.params).map_err(anyhow::Error::msg).context("the task parameters")?;
    let mut controller = build_controller(cfg, &task, setup.seed);
    controller.reset(setup.seed);
    if controller.uses_prior() && prior.is_none() {
        bail!("controller '{}' needs a policy (--policy FILE)", cfg.planner.controller);
    }
    let plant_model =
        Arc::new(nominal.with_domain(&setup.condition.params::<T>()).context("building the plant model")?);
    let mut plant = Sim::new(plant_model);
    let init = episode_init::<T>(setup.seed, &setup.target_sampling);
    plant.reset(&init);
    let mut log = match &setup.out_dir {
        Some(dir) => Some(EpisodeLog::open(dir.path(), setup, nominal, prior.as_deref(), backend)?),
        None => None,
    };

    let steps = (cfg.episode.duration_s / T::CONTROL_DT).round() as u64;
    let wall0 = Instant::now();
    let mut metrics = EpisodeMetrics::<T>::new(cfg.randomization.domains);
    let mut prior_input = PriorInput::new(nominal.obs_dim(), nominal.action_dim());
    let cancelled = || setup.cancel.as_ref().is_some_and(|c| c.load(Ordering::SeqCst));
    for step in 0..steps {
        if cancelled() {
            bail!("interrupted at control step {step} of {steps}");
        }
        metrics.trace(step, &plant.poses());
        let x0 = plant.state();
        let prior_reading = prior.as_deref().map(|pr| prior_input.read(pr, &plant));
        let prior_action = prior_reading.as_ref().map(|r| &r.mean[..]);
        let warm_start = controller.warm_start();
        let t0 = Instant::now();
        let out = match controller.plan(&PlanContext { step, x0: &x0, prior_action }, backend) {
            Ok(out) => out,
            // The signal may have ended the workers too (e.g. workers in this process group):
            // their loss is then the interruption.
            Err(e) if cancelled() => bail!("interrupted at control step {step} of {steps} ({e})"),
            Err(e) => return Err(e).with_context(|| format!("plan step {step}")),
        };
        let timing = StepTiming::of(&out.stats, t0.elapsed().as_secs_f64(), backend.concurrent_domains());
        if let Some(log) = log.as_mut() {
            log.planned(plant.time(), step, &x0, controller.last_batch(), prior.as_deref())?;
        }
        metrics.planned(step, &timing, &out.stats.lost_domains);
        let action: Vec<f64> = out.action.iter().map(|&a| f64::from(a)).collect();
        if !plant.step(&action) {
            bail!("the plant simulation diverged at t = {:.2} s", plant.time());
        }
        let poses = plant.poses();
        let violation = metrics.stepped(&plant, &params);
        progress(&StepProgress {
            done: step + 1,
            steps,
            t_s: plant.time(),
            pos_err_m: position_error(&poses),
            ori_err_deg: orientation_error(&poses.obj_quat, &poses.target_quat).to_degrees(),
            first_success_s: metrics.first_success,
        });
        if let Some(log) = log.as_mut() {
            let replay = ReplayRecord {
                step,
                x0,
                prior_action: prior_reading.as_ref().map(|r| widen(&r.mean)),
                warm_start,
                sample_seed: setup.seed,
                domain_seed: cfg.randomization.seed.unwrap_or(setup.seed),
                missing_domains: out.stats.lost_domains.clone(),
                action: action.clone(),
            };
            let outcome =
                StepOutcome { action, prior: prior_reading, violation, uses_prior: controller.uses_prior() };
            log.stepped(&plant, &replay, step_record(&plant, step, &outcome, &out.stats, &timing))?;
        }
    }
    let summary = metrics.summary(setup, backend.name(), &plant, &init, steps, wall0.elapsed().as_secs_f64());
    if let Some(log) = log {
        log.finish(&summary)?;
    }
    if let Some(dir) = &setup.out_dir {
        let path = dir.path().join("summary.json");
        write_atomic(&path, (serde_json::to_string_pretty(&summary)? + "\n").as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(summary)
}

/// The prior at the plant's state x0: its action mu_pi(x0) and, for the log, its
/// standard deviations.
#[derive(Clone, Debug)]
struct PriorReading {
    mean: Vec<f32>,
    /// sqrt(Sigma_pi(x0)) per action entry: the spread Eq. (12) weighs residuals with.
    std: Vec<f32>,
    /// The pre-squash Gaussian's standard deviation, if the prior is one.
    std_pre_squash: Option<Vec<f32>>,
}

/// `f32` values widened to `f64`, for the log.
fn widen(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Observation buffer for [`PriorReading`]s.
struct PriorInput {
    obs: Vec<f32>,
    action_dim: usize,
}

impl PriorInput {
    fn new(obs_dim: usize, action_dim: usize) -> Self {
        Self { obs: vec![0.0; obs_dim], action_dim }
    }

    fn read<T: PlantTask>(&mut self, prior: &dyn Prior, plant: &Sim<T>) -> PriorReading {
        plant.observe(&mut self.obs);
        let a = self.action_dim;
        let (mut mean, mut inv_var, mut pre) = (vec![0.0; a], vec![0.0; a], vec![0.0; a]);
        prior.eval_batch(&self.obs, 1, &mut mean, &mut inv_var);
        let std = inv_var.iter().map(|iv| (1.0 / iv).sqrt()).collect();
        let std_pre_squash = prior.pre_squash_std(&self.obs, 1, &mut pre).then_some(pre);
        PriorReading { mean, std, std_pre_squash }
    }
}

/// Where the time of one plan step went.
struct StepTiming {
    /// Wall time of the plan step (s).
    plan_s: f64,
    /// Per domain: wall time of its rollouts where they ran (s).
    compute_s: Vec<f64>,
    /// Time inside the backend not spent in rollouts: transport and waiting (s).
    overhead_s: f64,
}

impl StepTiming {
    /// `concurrent`: the domains ran side by side, so the busy time is the longest
    /// domain's, else their sum.
    fn of(stats: &PlanStats, plan_s: f64, concurrent: bool) -> Self {
        let compute_s: Vec<f64> = stats.domains.iter().map(|d| d.compute_s).collect();
        let busy =
            if concurrent { compute_s.iter().cloned().fold(0.0, f64::max) } else { compute_s.iter().sum() };
        Self { plan_s, compute_s, overhead_s: (stats.backend_s - busy).max(0.0) }
    }
}

/// What the applied step did, besides the plan's statistics.
struct StepOutcome {
    action: Vec<f64>,
    prior: Option<PriorReading>,
    /// c(x) > 0 after the step (Eq. (20)).
    violation: bool,
    uses_prior: bool,
}

/// The `/plan/step` record of a step, taken after the plant moved.
fn step_record<T: PlantTask>(
    plant: &Sim<T>,
    step: u64,
    outcome: &StepOutcome,
    st: &PlanStats,
    timing: &StepTiming,
) -> StepRecord {
    let p = plant.poses();
    StepRecord {
        t_s: plant.time(),
        step,
        object_pos: p.obj_pos,
        object_quat: p.obj_quat,
        target_pos: p.target_pos,
        target_quat: p.target_quat,
        gripper_pos: p.grip_pos,
        control: outcome.action.clone(),
        policy_mean: outcome.prior.as_ref().map(|p| widen(&p.mean)),
        policy_std: outcome.prior.as_ref().map(|p| widen(&p.std)),
        policy_std_pre_squash: outcome.prior.as_ref().and_then(|p| p.std_pre_squash.as_deref()).map(widen),
        robot_touches_object: plant.robot_touches_object(),
        mean_residual: if outcome.uses_prior && st.iterations > 0 {
            Some(st.mean_u0.iter().map(|&m| m as f64).collect())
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
        domain_compute_ms: timing.compute_s.iter().map(|c| c * 1e3).collect(),
        domain_worker_pid: st.domains.iter().map(|d| d.worker_pid).collect(),
        ipc_ms: timing.overhead_s * 1e3,
        plan_ms: timing.plan_s * 1e3,
        pos_err_m: position_error(&p),
        ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
        violation: outcome.violation,
        missing_domains: st.lost_domains.clone(),
    }
}

/// The episode's `plan.mcap`, with the scene drawer for `/scene/entities`.
struct EpisodeLog<T: PlantTask> {
    log: McapLogger,
    drawer: SceneDrawer<T>,
    /// The object path predicted by the last plan, drawn with the next scene.
    planned_path: Vec<[f64; 3]>,
}

impl<T: PlantTask> EpisodeLog<T> {
    /// Creates `dir` and its `plan.mcap` (removing an earlier run's outputs) and
    /// writes the `/episode/setup` record.
    fn open(
        dir: &Path,
        setup: &EpisodeSetup,
        nominal: &Arc<T>,
        prior: Option<&dyn Prior>,
        backend: &dyn RolloutBackend,
    ) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        remove_stale_outputs(dir)?;
        let opts = crate::mcap_log::LogOptions { log_samples: setup.log_samples };
        let mut log = McapLogger::create_with(dir.join("plan.mcap"), opts).context("creating plan.mcap")?;
        log.log_setup(&setup_record(setup, &**nominal, prior, backend)).context("writing plan.mcap")?;
        Ok(Self { log, drawer: SceneDrawer::new(nominal.clone()), planned_path: Vec::new() })
    }

    /// After planning from `x0` at time `t_s`: predicts the object path of the
    /// plan's mean and writes the last iteration's samples (`--log-samples`).
    fn planned(
        &mut self,
        t_s: f64,
        step: u64,
        x0: &[f64],
        batch: Option<EvaluatedBatch<'_>>,
        prior: Option<&dyn Prior>,
    ) -> Result<()> {
        let Some(b) = batch else {
            self.planned_path.clear();
            return Ok(());
        };
        self.planned_path = self.drawer.planned_object_path(x0, b.mean, b.residual, prior);
        if self.log.logs_samples() {
            let record = SamplesRecord {
                t_s,
                step,
                iteration: b.iteration,
                n_samples: b.n_samples,
                horizon: b.horizon,
                action_dim: self.drawer.action_dim(),
                residual: b.residual,
                samples: b.samples,
                costs: b.costs,
                violations: b.violations,
            };
            self.log.log_samples(&record).context("writing plan.mcap")?;
        }
        Ok(())
    }

    /// After the plant stepped: the replay record, the scene and the step record.
    fn stepped(&mut self, plant: &Sim<T>, replay: &ReplayRecord, record: StepRecord) -> Result<()> {
        self.log.log_replay(plant.time(), replay).context("writing plan.mcap")?;
        let scene = self.drawer.scene(plant, &self.planned_path);
        self.log.log_scene(record.t_s, &scene).context("writing plan.mcap")?;
        self.log.log_step(&record).context("writing plan.mcap")
    }

    /// Writes the summary and closes the file.
    fn finish(mut self, summary: &EpisodeSummary) -> Result<()> {
        self.log.log_summary(summary).context("writing plan.mcap")?;
        self.log.finish().context("finishing plan.mcap")
    }
}

/// The episode's running metrics, summed step by step into the [`EpisodeSummary`].
struct EpisodeMetrics<T> {
    total_cost: f64,
    violations: u64,
    first_success: Option<f64>,
    plan_ms: Vec<f64>,
    plan_s_sum: f64,
    overhead_s: f64,
    pos_trace: Vec<f64>,
    ori_trace: Vec<f64>,
    missing: MissingDomains,
    task: std::marker::PhantomData<T>,
}

impl<T: PlantTask> EpisodeMetrics<T> {
    fn new(domains: usize) -> Self {
        Self {
            total_cost: 0.0,
            violations: 0,
            first_success: None,
            plan_ms: Vec::new(),
            plan_s_sum: 0.0,
            overhead_s: 0.0,
            pos_trace: Vec::new(),
            ori_trace: Vec::new(),
            missing: MissingDomains::new(domains),
            task: std::marker::PhantomData,
        }
    }

    /// Samples the error traces every [`TRACE_DT`] at the start of a step.
    fn trace(&mut self, step: u64, p: &PoseState) {
        if step.is_multiple_of((TRACE_DT / T::CONTROL_DT).round() as u64) {
            self.pos_trace.push(position_error(p));
            self.ori_trace.push(orientation_error(&p.obj_quat, &p.target_quat).to_degrees());
        }
    }

    /// Records a plan step's timing and the domains it missed.
    fn planned(&mut self, step: u64, timing: &StepTiming, lost_domains: &[usize]) {
        self.plan_ms.push(timing.plan_s * 1e3);
        self.plan_s_sum += timing.plan_s;
        self.overhead_s += timing.overhead_s;
        self.missing.record(step, lost_domains);
    }

    /// Records the plant's state after a step: the task's stage cost l(x) (Eq. (19) for
    /// the push task), its constraint (Eq. (20); returns whether it is violated) and the
    /// first success.
    fn stepped(&mut self, plant: &Sim<T>, params: &T::Params) -> bool {
        let terms = plant.pm.running(&plant.data, params);
        self.total_cost += terms.cost;
        let violation = terms.violation > 0.0;
        self.violations += violation as u64;
        if self.first_success.is_none() && T::TOLERANCE.met_by(&plant.poses()) {
            self.first_success = Some(plant.time());
        }
        violation
    }

    fn summary(
        self,
        setup: &EpisodeSetup,
        backend: &str,
        plant: &Sim<T>,
        init: &EpisodeInit,
        steps: u64,
        wall_s: f64,
    ) -> EpisodeSummary {
        let cfg = &setup.config;
        let p = plant.poses();
        let mut sorted = self.plan_ms;
        sorted.sort_by(|a, b| a.total_cmp(b));
        EpisodeSummary {
            controller: cfg.planner.controller,
            object: setup.object.clone(),
            condition: setup.condition,
            domains: cfg.randomization.domains,
            risk: cfg.randomization.risk,
            backend: backend.into(),
            engine: pgcem_worker::engine_of(plant.pm.physics()),
            seed: setup.seed,
            success: T::TOLERANCE.met_by(&p),
            final_pos_err_m: position_error(&p),
            final_ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
            total_cost: self.total_cost,
            time_to_success_s: self.first_success,
            violation_pct: crate::summary::violation_pct(self.violations, steps),
            plan_steps: steps,
            plan_ms_median: quantile_sorted(&sorted, 0.5).unwrap_or(0.0),
            plan_ms_p99: quantile_sorted(&sorted, 0.99).unwrap_or(0.0),
            ipc_overhead_pct: if self.plan_s_sum > 0.0 {
                100.0 * self.overhead_s / self.plan_s_sum
            } else {
                0.0
            },
            duration_s: plant.time(),
            lost_domains: self.missing.lost(),
            missed_steps: self.missing.missed.clone(),
            pos_err_trace: self.pos_trace,
            ori_err_trace: self.ori_trace,
            trace_dt_s: TRACE_DT,
            initial_pose: init.object,
            target_pose: init.target,
            wall_s,
        }
    }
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
fn setup_record<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &T,
    prior: Option<&dyn Prior>,
    backend: &dyn RolloutBackend,
) -> SetupRecord {
    let config_toml = setup.config.to_toml_string();
    SetupRecord {
        engine: crate::replay::engine_version(),
        config_checksum: crate::replay::checksum_hex(config_toml.as_bytes()),
        config_toml,
        seed: setup.seed,
        task: T::NAME.into(),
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
