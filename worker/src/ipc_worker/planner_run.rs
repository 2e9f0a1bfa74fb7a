//! The real worker's [`DomainServer`]: it takes its run from the planner.
//!
//! A worker needs no task, object or prior of its own: the planner's `Hello` names
//! them ([`RunDescription`]), and the worker loads them from there, for any
//! registered task ([`crate::task::registry`]). `--task`, `--object` and `--policy`
//! on the worker restrict or override them for a host that serves one task or keeps
//! its files elsewhere; the object and the prior are loaded at start (a typo fails
//! at once) and must still give the model and the prior the planner has: the task
//! and its parameter layout, the compiled model's content hash and the prior's
//! weights checksum are compared, and a mismatch refuses the run with one line that
//! names what differs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pgcem_protocol::wire::RunDescription;
use pgcem_protocol::{Batch, DomainResult};

use super::{DomainServer, WorkerSetup};
use crate::assets::ObjectSpec;
use crate::domain_rollouts::{ComputeError, DomainRollouts, SetupError};
use crate::policy::{load_policy, Prior};
use crate::rollout::RolloutEngine;
use crate::task::plant::PlantTask;
use crate::task::prior::load_task_prior;
use crate::task::registry::check_task_name;
use crate::task::Task;
use crate::with_task;

/// A prior and the file it came from.
#[derive(Clone)]
struct LoadedPrior {
    prior: Arc<dyn Prior>,
    path: PathBuf,
}

/// One domain's rollouts of whichever task the run is.
trait DomainCompute: Send {
    fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError>;
}

impl<T: Task> DomainCompute for DomainRollouts<T> {
    fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError> {
        DomainRollouts::compute(self, batch, domain, out)
    }
}

/// Sets a worker up from its planner's run description; see the module documentation.
pub struct PlannerRun {
    threads: usize,
    /// `--task`: the one task this worker serves; `None`: the planner's.
    task: Option<String>,
    /// `--object`, checked at start.
    object: Option<ObjectSpec>,
    /// `--policy`, loaded at start.
    prior: Option<LoadedPrior>,
    rollouts: Option<Box<dyn DomainCompute>>,
}

impl PlannerRun {
    /// A worker with `threads` rollout threads (0: all cores), optionally restricted to
    /// `task`, with optional overrides of the planner's object (loaded now with `task`,
    /// or the push task when none is named) and prior (loaded now).
    pub fn new(
        task: Option<&str>,
        object: Option<&ObjectSpec>,
        policy: Option<&Path>,
        threads: usize,
    ) -> Result<Self, SetupError> {
        if let Some(name) = task {
            check_task_name(name).map_err(|e| SetupError::Task(e.to_string()))?;
        }
        if let Some(o) = object {
            let name = task.unwrap_or("push");
            with_task!(name, T => T::load(o).map(|_| ()))
                .map_err(|e| SetupError::Task(e.to_string()))?
                .map_err(|source| SetupError::Scene { object: o.label(), source })?;
        }
        let prior = policy
            .map(|p| {
                // Any prior file: its task's shape is checked against the run's task.
                Ok::<_, SetupError>(LoadedPrior { prior: Arc::new(load_policy(p)?.0), path: p.to_path_buf() })
            })
            .transpose()?;
        Ok(Self { threads, task: task.map(str::to_owned), object: object.cloned(), prior, rollouts: None })
    }

    /// The model to simulate: the override, else the planner's object.
    fn model<T: PlantTask>(&self, run: &RunDescription) -> Result<Arc<T>, String> {
        let planners: ObjectSpec = run.object.parse().unwrap_or_else(|never| match never {});
        let (object, whose) = match &self.object {
            Some(o) => (o, "this worker's --object"),
            None => (&planners, "the planner's object"),
        };
        T::load(object).map(Arc::new).map_err(|e| format!("cannot load {whose} {}: {e}", object.label()))
    }

    /// The prior to use: none when the planner plans without one, else the override
    /// or the planner's file, of task `T`'s observation and action.
    fn prior<T: PlantTask>(&self, run: &RunDescription) -> Result<Option<LoadedPrior>, String> {
        if run.policy_checksum == 0 {
            return Ok(None);
        }
        if let Some(p) = &self.prior {
            return Ok(Some(p.clone()));
        }
        if run.policy_path.is_empty() {
            return Err("the planner plans with a prior but did not say where it is".into());
        }
        let path = PathBuf::from(&run.policy_path);
        let prior = load_task_prior::<T>(&path).map_err(|e| {
            format!(
                "cannot load the planner's prior {}: {e} (on another host, give the worker --policy FILE)",
                path.display()
            )
        })?;
        Ok(Some(LoadedPrior { prior: Arc::new(prior), path }))
    }

    /// [`DomainServer::prepare`] for the run's task `T`.
    fn prepare_task<T: PlantTask>(
        &self,
        run: &RunDescription,
    ) -> Result<(WorkerSetup, Box<dyn DomainCompute>), String> {
        check_task::<T>(run)?;
        let model = self.model::<T>(run)?;
        let scene_hash = model.model().content_hash();
        let prior = self.prior::<T>(run)?;
        check_match(run, model.object(), scene_hash, prior.as_ref())?;
        let setup = WorkerSetup {
            state_len: model.state_len(),
            scene_hash,
            policy_checksum: prior.as_ref().map(|p| p.prior.checksum()),
        };
        let value = terminal_value::<T>(run)?;
        let engine =
            RolloutEngine::new(self.threads).map_err(|e| format!("cannot start the rollout threads: {e}"))?;
        let rollouts = DomainRollouts::from_parts(model, prior.map(|p| p.prior), engine).with_value(value);
        Ok((setup, Box::new(rollouts)))
    }
}

/// The planner's learned terminal value, if it plans with one: loaded from the path its
/// `Hello` names, for task `T`'s observation, with the planner's checksum.
fn terminal_value<T: PlantTask>(
    run: &RunDescription,
) -> Result<Option<std::sync::Arc<dyn crate::value::TerminalValue>>, String> {
    if run.value_checksum == 0 {
        return Ok(None);
    }
    let (value, meta) = crate::value::load_value(std::path::Path::new(&run.value_path))
        .map_err(|e| format!("cannot load the planner's terminal value {}: {e}", run.value_path))?;
    if meta.observation_layout != T::OBS_LAYOUT || meta.obs_dim != T::OBS_DIM {
        return Err(format!(
            "the planner's terminal value {} reads {} observations of layout {:?}, the {} task gives {}",
            run.value_path,
            meta.obs_dim,
            meta.observation_layout,
            T::NAME,
            T::OBS_DIM
        ));
    }
    let ours = crate::value::TerminalValue::checksum(&value);
    if ours != run.value_checksum {
        return Err(format!(
            "terminal value mismatch: the planner's {} has checksum {:016x}, this worker read {:016x}",
            run.value_path, run.value_checksum, ours
        ));
    }
    Ok(Some(std::sync::Arc::new(value)))
}

/// The run is refused unless it is of this worker's task with its parameter layouts.
fn check_task<T: Task>(run: &RunDescription) -> Result<(), String> {
    if run.task != T::NAME {
        return Err(format!(
            "task mismatch: the planner runs task {:?}, this worker serves {:?}",
            run.task,
            T::NAME
        ));
    }
    let ours = T::layout();
    if run.task_layout != ours {
        return Err(format!(
            "task parameters differ: the planner's are `{}`, this worker's `{ours}` (rebuild both from the same sources)",
            run.task_layout
        ));
    }
    Ok(())
}

/// The run is refused unless the model and the prior are the planner's.
fn check_match(
    run: &RunDescription,
    object: &ObjectSpec,
    scene_hash: u64,
    prior: Option<&LoadedPrior>,
) -> Result<(), String> {
    if scene_hash != run.scene_hash {
        return Err(format!(
            "model mismatch: the planner compiled object {} to a model with hash {:016x}, this worker compiled \
             object {} to {:016x} (another object file, other assets or another physics mode)",
            run.object,
            run.scene_hash,
            object.label(),
            scene_hash
        ));
    }
    if let Some(p) = prior {
        if p.prior.checksum() != run.policy_checksum {
            return Err(format!(
                "prior mismatch: the planner's prior {} has checksum {:016x}, this worker's {} has {:016x}",
                run.policy_path,
                run.policy_checksum,
                p.path.display(),
                p.prior.checksum()
            ));
        }
    }
    Ok(())
}

impl DomainServer for PlannerRun {
    fn prepare(&mut self, run: &RunDescription) -> Result<WorkerSetup, String> {
        if let Some(ours) = &self.task {
            if *ours != run.task {
                return Err(format!(
                    "task mismatch: the planner runs task {:?}, this worker serves {ours:?} (--task)",
                    run.task
                ));
            }
        }
        let (setup, rollouts) = with_task!(&run.task, T => self.prepare_task::<T>(run))
            .map_err(|e| format!("the planner runs {e}"))??;
        self.rollouts = Some(rollouts);
        Ok(setup)
    }

    fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError> {
        match &mut self.rollouts {
            Some(r) => r.compute(batch, domain, out),
            None => {
                Err(ComputeError::Protocol("a batch before the handshake: this worker has no run yet".into()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::push::PushModel;

    fn run_of(task: &str, layout: String) -> RunDescription {
        RunDescription { task: task.into(), task_layout: layout, ..RunDescription::default() }
    }

    #[test]
    fn the_planners_terminal_value_is_loaded_only_with_its_checksum() {
        use crate::policy::{features::Features, gaussian::ObsNormaliser, mlp::Mlp};
        use crate::value::{save_value, TerminalValue, ValueInfo, ValueNet};
        let obs = crate::task::push::observation::OBS_DIM;
        let mlp = Mlp::from_params(&[obs, 1], vec![0.25; obs + 1]).unwrap();
        let v = ValueNet::new(
            mlp,
            ObsNormaliser::identity(obs),
            Features::None,
            obs,
            1.0,
            2.0,
            PushModel::OBS_LAYOUT,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.safetensors");
        save_value(&v, &ValueInfo::default(), &path).unwrap();
        let mut run = run_of("push", PushModel::layout());
        assert!(terminal_value::<PushModel>(&run).unwrap().is_none(), "no value without a checksum");
        run.value_path = path.display().to_string();
        run.value_checksum = v.checksum();
        let loaded = terminal_value::<PushModel>(&run).unwrap().unwrap();
        assert_eq!(loaded.checksum(), v.checksum());
        run.value_checksum ^= 1;
        let err = terminal_value::<PushModel>(&run).err().unwrap();
        assert!(err.starts_with("terminal value mismatch") && !err.contains('\n'), "{err}");
        run.value_path = dir.path().join("missing.safetensors").display().to_string();
        assert!(terminal_value::<PushModel>(&run)
            .err()
            .unwrap()
            .contains("cannot load the planner's terminal value"));
    }

    #[test]
    fn a_run_of_another_task_or_other_task_parameters_is_refused_naming_both() {
        assert_eq!(check_task::<PushModel>(&run_of("push", PushModel::layout())), Ok(()));
        let err = check_task::<PushModel>(&run_of("pusht", PushModel::layout())).unwrap_err();
        assert!(err.contains("\"pusht\"") && err.contains("\"push\"") && !err.contains('\n'), "{err}");
        let other = PushModel::layout().replace("w_grip", "w_pusher");
        let err = check_task::<PushModel>(&run_of("push", other.clone())).unwrap_err();
        assert!(err.contains(&other) && err.contains(&PushModel::layout()), "{err}");
        assert!(err.starts_with("task parameters differ"), "{err}");
    }

    #[test]
    fn a_worker_of_one_task_refuses_a_planner_of_another_and_no_worker_serves_an_unknown_task() {
        let mut push_only = PlannerRun::new(Some("push"), None, None, 1).unwrap();
        let err = push_only.prepare(&run_of("pusht", PushModel::layout())).err().unwrap();
        assert_eq!(
            err,
            "task mismatch: the planner runs task \"pusht\", this worker serves \"push\" (--task)"
        );
        let mut any = PlannerRun::new(None, None, None, 1).unwrap();
        let err = any.prepare(&run_of("stack-blocks", String::new())).err().unwrap();
        assert!(err.starts_with("the planner runs unknown task 'stack-blocks' (known: push"), "{err}");
        assert!(!err.contains('\n'), "{err}");
        assert!(matches!(PlannerRun::new(Some("stack-blocks"), None, None, 1), Err(SetupError::Task(_))));
    }
}
