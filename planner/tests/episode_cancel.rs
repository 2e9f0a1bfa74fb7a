//! A cancelled episode ends with "interrupted", also when the signal that
//! cancelled it took the workers down first (a terminal's Ctrl-C reaches the
//! whole process group): the failed batch is the interruption, not an error of
//! its own.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::backend::{BackendError, Batch, BatchResult, RolloutBackend};
use pgcem_planner::condition::Condition;
use pgcem_planner::config::PlannerConfig;
use pgcem_planner::episode::{run_episode, EpisodeSetup, PlantSource};
use pgcem_planner::out_dir::OutDir;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::task::push::sampling::TargetSampling;
use pgcem_worker::task::push::PushModel;

/// Rollouts in process until plan step `fail_at`, where it raises `cancel` (the
/// signal) and loses every domain (the workers it also ended).
struct SignalledAt {
    inner: InProcessBackend<PushModel>,
    fail_at: u64,
    cancel: Option<Arc<AtomicBool>>,
}

impl RolloutBackend for SignalledAt {
    fn name(&self) -> &'static str {
        "signalled"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        if batch.step == self.fail_at {
            if let Some(c) = &self.cancel {
                c.store(true, Ordering::SeqCst);
            }
            return Err(BackendError::AllDomainsLost { step: batch.step, iteration: batch.iteration });
        }
        self.inner.evaluate(batch)
    }
}

fn episode(cancel: Option<Arc<AtomicBool>>) -> String {
    let nominal = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let config = PlannerConfig::from_toml_str(
        "[planner]\ncontroller = \"cem\"\nn_samples = 8\nn_elites = 2\n[episode]\nduration_s = 0.2\n",
    )
    .unwrap();
    config.validate().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let setup = EpisodeSetup {
        config,
        object: ObjectSpec::Prism,
        condition: Condition::Nominal,
        seed: 4,
        target_sampling: TargetSampling::Standard,
        out_dir: Some(Arc::new(OutDir::lock(dir.path()).unwrap())),
        log_samples: false,
        cancel: cancel.clone(),
        plant: PlantSource::Thread,
    };
    let inner = InProcessBackend::new(nominal.clone(), None, 1).unwrap();
    let mut backend = SignalledAt { inner, fail_at: 3, cancel };
    let err = run_episode(&setup, &nominal, None, &mut backend).unwrap_err();
    assert!(!dir.path().join("summary.json").exists());
    format!("{err:#}")
}

#[test]
fn workers_lost_to_the_cancelling_signal_read_as_an_interruption() {
    let text = episode(Some(Arc::new(AtomicBool::new(false))));
    assert!(text.starts_with("interrupted at control step 3 of 10"), "{text}");
}

#[test]
fn workers_lost_without_a_signal_stay_an_error_of_the_plan_step() {
    let text = episode(None);
    assert!(text.starts_with("plan step 3: no domain answered"), "{text}");
}
