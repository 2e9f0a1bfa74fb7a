//! One closed-loop episode of a task: take x0 from the plant, plan with the chosen
//! controller on a rollout backend, apply the plan, step the plant; record the
//! paper's metrics and log every plan step to MCAP.
//!
//! Two clocks (`[episode] clock`): [`lock_step`] (the default: the plant waits for
//! every plan, so the seed fixes the episode bit for bit) and [`wall_clock`] (the
//! plant steps at the control period in its own thread, the planner plans from its
//! newest state and predicts over its own latency).
//!
//! | file | what |
//! |---|---|
//! | `parts.rs` | the episode's definition, its start, progress, the prior's reading, set-up and write-out |
//! | `lock_step.rs` | the lock-step loop |
//! | `wall_clock.rs` | the wall-clock loop: prediction over the latency, timed plans |
//! | `plant.rs` | the plant as the wall-clock loop sees it: states in, plans out |
//! | `thread_plant.rs` | the plant thread of the wall clock |
//! | `zenoh_plant.rs` | a plant in another process over Zenoh (`--plant zenoh`) |
//! | `plan_queue.rs` | which plan's action the plant applies at a step |
//! | `metrics.rs` | the plant's and the planner's running metrics, the summary |
//! | `log.rs` | `plan.mcap`: setup, per-step records, summary |

mod lock_step;
mod log;
mod metrics;
mod parts;
pub mod plan_queue;
mod plant;
mod thread_plant;
mod wall_clock;
mod zenoh_plant;

use std::sync::Arc;

use anyhow::Result;

use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;

use crate::backend::RolloutBackend;
use crate::config::Clock;
use crate::summary::EpisodeSummary;

pub use log::OUTPUT_FILES;
pub use parts::{episode_init, EpisodeSetup, PlantSource, StepProgress, TRACE_DT};
pub use wall_clock::PLANT_TIMEOUT;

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

/// [`run_episode`], calling `progress` after every control step (lock-step) or
/// every plan step (wall clock).
pub fn run_episode_with_progress<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
    progress: &mut dyn FnMut(&StepProgress),
) -> Result<EpisodeSummary> {
    match setup.config.episode.clock {
        Clock::LockStep if !matches!(setup.plant, PlantSource::Thread) => {
            anyhow::bail!("a plant in another process runs on the wall clock: add --clock wall")
        }
        Clock::LockStep => lock_step::run_lock_step(setup, nominal, prior, backend, progress),
        Clock::Wall => wall_clock::run_wall_clock(setup, nominal, prior, backend, progress),
    }
}
