//! A plant in another process or on another host, over Zenoh (`--plant zenoh`):
//! the messages of [`pgcem_protocol::plant`]. The planner sends the episode's setup
//! until the plant's first state comes, then reads every state the plant publishes
//! (its own copy of the trajectory, for the summary's cost, success and traces) and
//! sends each plan's time-indexed actions. `deploy/plant.py` is such a plant.
//!
//! The plant's punctuality is seen from here: a state's lateness is how much later
//! than its plant time (after the first state's arrival) it arrived, transport
//! included.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Result};

use pgcem_protocol::ipc::RunId;
use pgcem_protocol::plant::{PlantPlan, PlantSetup, PlantState};
use pgcem_worker::task::plant::{clip_action, PlantTask, Sim};
use pgcem_zenoh::plant::{PlantEvent as LinkEvent, ZenohPlantLink};
use pgcem_zenoh::ZenohOptions;

use super::metrics::PlantMetrics;
use super::plan_queue::{ActionSource, Applied, TimedPlan};
use super::plant::{Measured, Plant, PlantEvent, PlantRun};

/// How long the planner waits for a plant's first state (the plant may start after it).
pub const PLANT_START_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the setup is sent again until the plant answers.
const SETUP_EVERY: Duration = Duration::from_millis(100);
/// Plans remembered to tell which action a state says the plant applies.
const PLANS_KEPT: usize = 64;

/// The planner's copy of a plant over Zenoh.
pub(super) struct ZenohPlant<T: PlantTask> {
    link: ZenohPlantLink,
    setup: Vec<u8>,
    last_setup: Option<Instant>,
    sim: Sim<T>,
    params: T::Params,
    steps: u64,
    metrics: PlantMetrics<T>,
    sent: VecDeque<TimedPlan>,
    newest: Option<Measured>,
    /// The action the plant applied last (the state's last action).
    previous: Vec<f64>,
    applied: Vec<Applied>,
    counts: [u64; 3],
    late_ms: Vec<f64>,
    first_arrival: Option<Instant>,
    /// States that never came (Zenoh delivers in order but may drop under congestion).
    missed: u64,
    finished: bool,
}

impl<T: PlantTask> ZenohPlant<T> {
    /// Opens the link; `sim` is the episode's plant at its start, whose state the
    /// setup carries.
    pub fn start(
        options: &ZenohOptions,
        run: &RunId,
        sim: Sim<T>,
        params: T::Params,
        steps: u64,
    ) -> Result<Self> {
        let link = ZenohPlantLink::open(run, options).map_err(|e| anyhow!("the plant link: {e}"))?;
        let poses = sim.poses();
        let setup = PlantSetup {
            task: T::NAME.to_owned(),
            steps,
            control_dt: T::CONTROL_DT,
            qpos: sim.data.qpos().to_vec(),
            qvel: sim.data.qvel().to_vec(),
            target_pos: poses.target_pos,
            target_quat: poses.target_quat,
        }
        .encode();
        let a = sim.pm.action_dim();
        Ok(Self {
            link,
            setup,
            last_setup: None,
            sim,
            params,
            steps,
            metrics: PlantMetrics::new(),
            sent: VecDeque::new(),
            newest: None,
            previous: vec![0.0; a],
            applied: Vec::new(),
            counts: [0; 3],
            late_ms: Vec::new(),
            first_arrival: None,
            missed: 0,
            finished: false,
        })
    }

    /// The action of plan `id`'s row `row`, as sent; zeros for a hold or a plan no
    /// longer remembered.
    fn action_of(&self, applied: Option<(u64, u32)>) -> (Vec<f64>, ActionSource) {
        let a = self.sim.pm.action_dim();
        let Some((id, row)) = applied else { return (vec![0.0; a], ActionSource::Hold) };
        let source = if row == 0 { ActionSource::Fresh } else { ActionSource::Older };
        let action = self
            .sent
            .iter()
            .find(|p| p.id == id)
            .and_then(|p| p.actions.get(row as usize * a..(row as usize + 1) * a))
            .map(<[f64]>::to_vec)
            .unwrap_or_else(|| vec![0.0; a]);
        (action, source)
    }

    fn gone(&self) -> String {
        let last = self.newest.as_ref().map_or("none".into(), |m| m.step.to_string());
        format!("the plant left (its liveliness token went); its last state: step {last} of {}", self.steps)
    }

    /// Takes one state message into the planner's copy of the trajectory.
    fn take(&mut self, bytes: &[u8], arrived: Instant) -> Result<()> {
        let s = PlantState::decode(bytes).map_err(|e| anyhow!("the plant sent a bad state: {e}"))?;
        let (nq, nv) = (self.sim.pm.model().nq(), self.sim.pm.model().nv());
        if s.qpos.len() != nq || s.qvel.len() != nv {
            bail!(
                "the plant's state has nq {}, nv {}; the task's model has nq {nq}, nv {nv}: a plant of another scene",
                s.qpos.len(),
                s.qvel.len()
            );
        }
        let last = self.newest.as_ref().map(|m| m.step);
        if last.is_some_and(|l| s.step <= l) || s.step > self.steps {
            return Ok(()); // a repeat, or not of this episode
        }
        self.missed += s.step - last.map_or(0, |l| l + 1);
        let first = *self.first_arrival.get_or_insert(arrived);
        let late = arrived.saturating_duration_since(first).as_secs_f64() - s.t_s;
        self.late_ms.push(1e3 * late.max(0.0));
        self.sim.set_measured(s.t_s, &s.qpos, &s.qvel, &self.previous);
        if s.step >= 1 {
            self.metrics.stepped(&self.sim, &self.params);
        }
        let action = if s.step < self.steps {
            self.metrics.trace(s.step, &self.sim.poses());
            let (action, source) = self.action_of(s.applied);
            self.counts[match source {
                ActionSource::Fresh => 0,
                ActionSource::Older => 1,
                ActionSource::Hold => 2,
            }] += 1;
            let (plan, index) = s.applied.map_or((None, None), |(p, r)| (Some(p), Some(r as usize)));
            self.applied.push(Applied { step: s.step, source, plan, index });
            // The plant applies it clipped, as the thread plant's simulation does.
            self.previous.copy_from_slice(&action);
            clip_action(&mut self.previous);
            Some(action)
        } else {
            self.finished = true;
            None
        };
        self.newest = Some(Measured { step: s.step, t_s: s.t_s, x: self.sim.state(), action, at: arrived });
        Ok(())
    }
}

impl<T: PlantTask> Plant<T> for ZenohPlant<T> {
    fn newest(&mut self, after: Option<u64>, timeout: Duration) -> Result<PlantEvent> {
        let timeout = if self.newest.is_none() { PLANT_START_TIMEOUT } else { timeout };
        let deadline = Instant::now() + timeout;
        loop {
            if self.newest.is_none() && self.last_setup.is_none_or(|t| t.elapsed() >= SETUP_EVERY) {
                self.link.send_setup(self.setup.clone()).map_err(|e| anyhow!("{e}"))?;
                self.last_setup = Some(Instant::now());
            }
            let wait = deadline.saturating_duration_since(Instant::now()).min(SETUP_EVERY);
            match self.link.next(wait) {
                LinkEvent::State(at, bytes) => {
                    self.take(&bytes, at)?;
                    // Every state already here: the planner plans from the newest.
                    while let Some((at, bytes)) = self.link.try_next() {
                        self.take(&bytes, at)?;
                    }
                }
                LinkEvent::Gone => bail!("{}", self.gone()),
                LinkEvent::Silent => {}
            }
            if self.finished {
                return Ok(PlantEvent::Finished);
            }
            if let Some(m) = self.newest.as_ref().filter(|m| after.is_none_or(|a| m.step > a)) {
                return Ok(PlantEvent::State(m.clone()));
            }
            if Instant::now() >= deadline {
                match &self.newest {
                    None => bail!(
                        "no plant answered within {:.0} s (is it started with this run id and endpoint?)",
                        timeout.as_secs_f64()
                    ),
                    Some(m) => bail!(
                        "the plant sent no new state for {:.1} s (its last: step {})",
                        timeout.as_secs_f64(),
                        m.step
                    ),
                }
            }
        }
    }

    fn send(&mut self, plan: TimedPlan) -> Result<()> {
        let message = PlantPlan {
            id: plan.id,
            first_step: plan.first_step,
            first_t_s: plan.first_step as f64 * T::CONTROL_DT,
            action_dim: plan.action_dim as u32,
            actions: plan.actions.clone(),
        };
        self.link.send_plan(message.encode()).map_err(|e| anyhow!("{e}"))?;
        if self.sent.len() == PLANS_KEPT {
            self.sent.pop_front();
        }
        self.sent.push_back(plan);
        Ok(())
    }

    fn drain_applied(&mut self) -> Vec<Applied> {
        std::mem::take(&mut self.applied)
    }

    fn finish(mut self: Box<Self>) -> Result<PlantRun<T>> {
        let timeout = super::wall_clock::PLANT_TIMEOUT;
        while !self.finished {
            match self.link.next(timeout) {
                LinkEvent::State(at, bytes) => self.take(&bytes, at)?,
                LinkEvent::Gone => bail!("{}", self.gone()),
                LinkEvent::Silent => {
                    bail!("the plant sent no state for {:.1} s before its last step", timeout.as_secs_f64())
                }
            }
        }
        if self.missed > 0 {
            tracing::warn!(
                "{} of the plant's {} states never reached the planner",
                self.missed,
                self.steps + 1
            );
        }
        let [fresh, older, hold] = self.counts;
        let ZenohPlant { sim, metrics, late_ms, .. } = *self;
        Ok(PlantRun { sim, metrics, late_ms, fresh, older, hold, diverged_at: None })
    }
}
