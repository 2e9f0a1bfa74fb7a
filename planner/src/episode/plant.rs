//! The plant as the wall-clock planner sees it: a source of measured states and a
//! sink of plans, in a thread of this process ([`super::thread_plant`]) or in another
//! process over Zenoh ([`super::zenoh_plant`]).

use std::time::{Duration, Instant};

use anyhow::Result;

use pgcem_worker::task::plant::{PlantTask, Sim};

use super::metrics::PlantMetrics;
use super::plan_queue::{Applied, TimedPlan};

/// The plant's state at a control step, as the planner receives it.
#[derive(Clone, Debug)]
pub(super) struct Measured {
    /// Control steps the plant has made (the state is x_step).
    pub step: u64,
    /// Plant time (s).
    pub t_s: f64,
    /// The flat state x.
    pub x: Vec<f64>,
    /// The action the plant applies from this state on (picked when it was
    /// measured); `None` for the state after the last step.
    pub action: Option<Vec<f64>>,
    /// When it was measured (over Zenoh: when it arrived).
    pub at: Instant,
}

/// What the planner gets when it asks for the plant's state.
pub(super) enum PlantEvent {
    State(Measured),
    /// The plant has made its last control step.
    Finished,
}

/// What a plant hands back at the end.
pub(super) struct PlantRun<T: PlantTask> {
    /// The plant's simulation at its last state (over Zenoh: the planner's copy of it).
    pub sim: Sim<T>,
    pub metrics: PlantMetrics<T>,
    /// Per control step: how late it started against its deadline (ms).
    pub late_ms: Vec<f64>,
    /// Applied actions by source: fresh, older, hold.
    pub fresh: u64,
    pub older: u64,
    pub hold: u64,
    /// The plant time where the simulation diverged, if it did.
    pub diverged_at: Option<f64>,
}

/// A plant on the wall clock.
pub(super) trait Plant<T: PlantTask> {
    /// The newest state after step `after` (any state when `None`), waiting up to
    /// `timeout` for one; [`PlantEvent::Finished`] once the plant has made its last step.
    fn newest(&mut self, after: Option<u64>, timeout: Duration) -> Result<PlantEvent>;

    /// Hands a plan to the plant.
    fn send(&mut self, plan: TimedPlan) -> Result<()>;

    /// The actions the plant applied since the last call, oldest first.
    fn drain_applied(&mut self) -> Vec<Applied>;

    /// Waits for the plant's last step and hands its final state and figures back.
    fn finish(self: Box<Self>) -> Result<PlantRun<T>>;
}
