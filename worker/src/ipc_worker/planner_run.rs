//! The real worker's [`DomainServer`]: it takes its run from the planner.
//!
//! A worker needs no object and no prior of its own: the planner's `Hello` names
//! both ([`RunDescription`]), and the worker loads them from there. `--object` and
//! `--policy` on the worker are overrides for a host that keeps its files elsewhere;
//! they are loaded at start (a typo fails at once) and must still give the model
//! and the prior the planner has: the compiled model's content hash and the prior's
//! weights checksum are compared, and a mismatch refuses the run with one line that
//! names what differs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pgcem_protocol::wire::RunDescription;
use pgcem_protocol::{Batch, DomainResult};

use super::{DomainServer, WorkerSetup};
use crate::assets::ObjectSpec;
use crate::domain_rollouts::{ComputeError, DomainRollouts, SetupError};
use crate::policy::{load_prior, Prior};
use crate::rollout::RolloutEngine;
use crate::task::push::PushModel;
use crate::task::Task;

/// A prior and the file it came from.
#[derive(Clone)]
struct LoadedPrior {
    prior: Arc<dyn Prior>,
    path: PathBuf,
}

/// Sets a worker up from its planner's run description; see the module documentation.
pub struct PlannerRun {
    threads: usize,
    /// `--object`, loaded at start.
    object: Option<Arc<PushModel>>,
    /// `--policy`, loaded at start.
    prior: Option<LoadedPrior>,
    rollouts: Option<DomainRollouts<PushModel>>,
}

impl PlannerRun {
    /// A worker with `threads` rollout threads (0: all cores) and optional overrides
    /// of the planner's object and prior, loaded now.
    pub fn new(
        object: Option<&ObjectSpec>,
        policy: Option<&Path>,
        threads: usize,
    ) -> Result<Self, SetupError> {
        let object = object
            .map(|o| PushModel::load(o).map_err(|source| SetupError::Scene { object: o.label(), source }))
            .transpose()?
            .map(Arc::new);
        let prior = policy
            .map(|p| {
                Ok::<_, SetupError>(LoadedPrior { prior: Arc::new(load_prior(p)?), path: p.to_path_buf() })
            })
            .transpose()?;
        Ok(Self { threads, object, prior, rollouts: None })
    }

    /// The model to simulate: the override, else the planner's object.
    fn model(&self, run: &RunDescription) -> Result<Arc<PushModel>, String> {
        if let Some(m) = &self.object {
            return Ok(m.clone());
        }
        let object: ObjectSpec = run.object.parse().unwrap_or_else(|never| match never {});
        PushModel::load(&object)
            .map(Arc::new)
            .map_err(|e| format!("cannot load the planner's object {}: {e}", run.object))
    }

    /// The prior to use: none when the planner plans without one, else the override
    /// or the planner's file.
    fn prior(&self, run: &RunDescription) -> Result<Option<LoadedPrior>, String> {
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
        let prior = load_prior(&path).map_err(|e| {
            format!(
                "cannot load the planner's prior {}: {e} (on another host, give the worker --policy FILE)",
                path.display()
            )
        })?;
        Ok(Some(LoadedPrior { prior: Arc::new(prior), path }))
    }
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
    model: &PushModel,
    scene_hash: u64,
    prior: Option<&LoadedPrior>,
) -> Result<(), String> {
    if scene_hash != run.scene_hash {
        return Err(format!(
            "model mismatch: the planner compiled object {} to a model with hash {:016x}, this worker compiled \
             object {} to {:016x} (another object file, other assets or another physics mode)",
            run.object,
            run.scene_hash,
            model.object.label(),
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
        check_task::<PushModel>(run)?;
        let model = self.model(run)?;
        let scene_hash = model.model.content_hash();
        let prior = self.prior(run)?;
        check_match(run, &model, scene_hash, prior.as_ref())?;
        let setup = WorkerSetup {
            state_len: model.state_len(),
            scene_hash,
            policy_checksum: prior.as_ref().map(|p| p.prior.checksum()),
        };
        let engine =
            RolloutEngine::new(self.threads).map_err(|e| format!("cannot start the rollout threads: {e}"))?;
        self.rollouts = Some(DomainRollouts::from_parts(model, prior.map(|p| p.prior), engine));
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

    fn run_of(task: &str, layout: String) -> RunDescription {
        RunDescription { task: task.into(), task_layout: layout, ..RunDescription::default() }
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
}
