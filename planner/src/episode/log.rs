//! The episode's `plan.mcap`: its setup record, each plan step's records (replay,
//! scene, `/plan/step`) and the summary at the end.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result};

use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::{PlantTask, Sim};
use pgcem_worker::task::pose::{orientation_error, position_error};

use super::parts::{widen, EpisodeSetup, PriorReading};
use crate::backend::RolloutBackend;
use crate::controller::{EvaluatedBatch, PlanStats};
use crate::foxglove::SceneDrawer;
use crate::mcap_log::{McapLogger, ReplayRecord, SamplesRecord, SetupRecord, StepRecord};
use crate::summary::EpisodeSummary;

/// Where the time of one plan step went.
pub(super) struct StepTiming {
    /// Wall time of the plan step (s).
    pub plan_s: f64,
    /// Per domain: wall time of its rollouts where they ran (s).
    pub compute_s: Vec<f64>,
    /// Time inside the backend not spent in rollouts: transport and waiting (s).
    pub overhead_s: f64,
}

impl StepTiming {
    /// `concurrent`: the domains ran side by side, so the busy time is the longest
    /// domain's, else their sum.
    pub fn of(stats: &PlanStats, plan_s: f64, concurrent: bool) -> Self {
        let compute_s: Vec<f64> = stats.domains.iter().map(|d| d.compute_s).collect();
        let busy =
            if concurrent { compute_s.iter().cloned().fold(0.0, f64::max) } else { compute_s.iter().sum() };
        Self { plan_s, compute_s, overhead_s: (stats.backend_s - busy).max(0.0) }
    }
}

/// What the applied step did, besides the plan's statistics.
pub(super) struct StepOutcome {
    pub action: Vec<f64>,
    pub prior: Option<PriorReading>,
    /// c(x) > 0 after the step (Eq. (20)).
    pub violation: bool,
    pub uses_prior: bool,
}

/// The `/plan/step` record of a step, taken after the plant moved.
pub(super) fn step_record<T: PlantTask>(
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
        realtime: None,
    }
}

/// The episode's `plan.mcap`, with the scene drawer for `/scene/entities`.
pub(super) struct EpisodeLog<T: PlantTask> {
    log: McapLogger,
    drawer: SceneDrawer<T>,
    /// The object path predicted by the last plan, drawn with the next scene.
    planned_path: Vec<[f64; 3]>,
}

impl<T: PlantTask> EpisodeLog<T> {
    /// Creates `dir` and its `plan.mcap` (removing an earlier run's outputs) and
    /// writes the `/episode/setup` record.
    pub fn open(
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
    pub fn planned(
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
    pub fn stepped(&mut self, plant: &Sim<T>, replay: &ReplayRecord, record: StepRecord) -> Result<()> {
        self.log.log_replay(plant.time(), replay).context("writing plan.mcap")?;
        let scene = self.drawer.scene(plant, &self.planned_path);
        self.log.log_scene(record.t_s, &scene).context("writing plan.mcap")?;
        self.log.log_step(&record).context("writing plan.mcap")
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self, summary: &EpisodeSummary) -> Result<()> {
        self.log.log_summary(summary).context("writing plan.mcap")?;
        self.log.finish().context("finishing plan.mcap")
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
