//! What both episode runners share: the episode's definition ([`EpisodeSetup`]), its
//! seeded start, the progress a display gets, the prior's reading at a state and the
//! setting up ([`prepare`]) and writing out ([`write_summary`]) of a run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use pgcem_protocol::ipc::RunId;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::atomic_write::write_atomic;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::{EpisodeInit, PlantTask, Sim, TargetSampling};

use super::log::EpisodeLog;
use crate::backend::RolloutBackend;
use crate::condition::Condition;
use crate::config::PlannerConfig;
use crate::controller::{build_controller, Controller};
use crate::out_dir::OutDir;
use crate::summary::EpisodeSummary;
use pgcem_zenoh::ZenohOptions;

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
    /// Where a wall-clock episode's plant runs.
    pub plant: PlantSource,
}

/// Where a wall-clock episode's plant runs (`--plant`).
#[derive(Clone, Debug, Default)]
pub enum PlantSource {
    /// A thread of the planner, stepping the episode's simulated plant.
    #[default]
    Thread,
    /// Another process or host, over Zenoh ([`pgcem_protocol::plant`]), e.g. `deploy/plant.py`.
    Zenoh { options: ZenohOptions, run: RunId },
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
/// ([`super::run_episode_with_progress`]).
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

/// An episode ready to run: its controller, its plant at the start, its log.
pub(super) struct Prepared<T: PlantTask> {
    pub params: T::Params,
    pub controller: Box<dyn Controller>,
    pub plant: Sim<T>,
    pub init: EpisodeInit,
    pub log: Option<EpisodeLog<T>>,
    /// Control steps of the episode.
    pub steps: u64,
}

/// Builds the controller and the plant (the nominal scene perturbed by
/// `setup.condition`) at the episode's start, and opens the log.
pub(super) fn prepare<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<&dyn Prior>,
    backend: &dyn RolloutBackend,
) -> Result<Prepared<T>> {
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
    let log = match &setup.out_dir {
        Some(dir) => Some(EpisodeLog::open(dir.path(), setup, nominal, prior, backend)?),
        None => None,
    };
    let steps = (cfg.episode.duration_s / T::CONTROL_DT).round() as u64;
    Ok(Prepared { params, controller, plant, init, log, steps })
}

impl EpisodeSetup {
    /// Whether the episode was cancelled from outside ([`EpisodeSetup::cancel`]).
    pub(super) fn cancelled(&self) -> bool {
        self.cancel.as_ref().is_some_and(|c| c.load(Ordering::SeqCst))
    }
}

/// Closes the log with the summary and writes `summary.json` (when the run has a folder).
pub(super) fn write_summary<T: PlantTask>(
    setup: &EpisodeSetup,
    log: Option<EpisodeLog<T>>,
    summary: &EpisodeSummary,
) -> Result<()> {
    if let Some(log) = log {
        log.finish(summary)?;
    }
    if let Some(dir) = &setup.out_dir {
        let path = dir.path().join("summary.json");
        write_atomic(&path, (serde_json::to_string_pretty(summary)? + "\n").as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The prior at the plant's state x0: its action mu_pi(x0) and, for the log, its
/// standard deviations.
#[derive(Clone, Debug)]
pub(super) struct PriorReading {
    pub mean: Vec<f32>,
    /// sqrt(Sigma_pi(x0)) per action entry: the spread Eq. (12) weighs residuals with.
    pub std: Vec<f32>,
    /// The pre-squash Gaussian's standard deviation, if the prior is one.
    pub std_pre_squash: Option<Vec<f32>>,
}

/// `f32` values widened to `f64`, for the log.
pub(super) fn widen(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Observation buffer for [`PriorReading`]s.
pub(super) struct PriorInput {
    obs: Vec<f32>,
    action_dim: usize,
}

impl PriorInput {
    pub fn new(obs_dim: usize, action_dim: usize) -> Self {
        Self { obs: vec![0.0; obs_dim], action_dim }
    }

    pub fn read<T: PlantTask>(&mut self, prior: &dyn Prior, plant: &Sim<T>) -> PriorReading {
        plant.observe(&mut self.obs);
        let a = self.action_dim;
        let (mut mean, mut inv_var, mut pre) = (vec![0.0; a], vec![0.0; a], vec![0.0; a]);
        prior.eval_batch(&self.obs, 1, &mut mean, &mut inv_var);
        let std = inv_var.iter().map(|iv| (1.0 / iv).sqrt()).collect();
        let std_pre_squash = prior.pre_squash_std(&self.obs, 1, &mut pre).then_some(pre);
        PriorReading { mean, std, std_pre_squash }
    }
}
