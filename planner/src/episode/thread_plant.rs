//! The simulated plant on the wall clock: a thread that owns the plant's simulation
//! and steps it at the control period whatever the planner does. At each step's
//! deadline it applies the newest plan's action for that step ([`PlanQueue`]); the
//! state it reaches is published at the next deadline, when a real plant would
//! measure it. A planner slower than the plant never blocks it.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Result};

use pgcem_worker::task::plant::{PlantTask, Sim};

use super::metrics::PlantMetrics;
use super::plan_queue::{ActionSource, Applied, PlanQueue, TimedPlan};
use super::plant::{Measured, Plant, PlantEvent, PlantRun};

#[derive(Default)]
struct Shared {
    newest: Option<Measured>,
    queue: PlanQueue,
    /// Applied since the planner last asked ([`ThreadPlant::drain_applied`]).
    applied: Vec<Applied>,
    finished: bool,
    stop: bool,
}

struct Link {
    shared: Mutex<Shared>,
    changed: Condvar,
}

impl Link {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic in the other thread leaves plain data behind: still readable.
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The plant thread and its link to the planner. Dropping it stops the thread.
pub(super) struct ThreadPlant<T: PlantTask> {
    link: Arc<Link>,
    thread: Option<JoinHandle<PlantRun<T>>>,
}

impl<T: PlantTask> ThreadPlant<T> {
    /// Starts stepping `sim` (at the episode's start) for `steps` control steps of
    /// `T::CONTROL_DT` on the wall clock, now.
    pub fn start(sim: Sim<T>, params: T::Params, steps: u64) -> Result<Self> {
        let link = Arc::new(Link { shared: Mutex::new(Shared::default()), changed: Condvar::new() });
        let thread_link = link.clone();
        let thread = std::thread::Builder::new()
            .name("pgcem-plant".into())
            .spawn(move || run_plant(sim, params, steps, &thread_link))
            .map_err(|e| anyhow!("starting the plant thread: {e}"))?;
        Ok(ThreadPlant { link, thread: Some(thread) })
    }
}

impl<T: PlantTask> Plant<T> for ThreadPlant<T> {
    fn newest(&mut self, after: Option<u64>, timeout: Duration) -> Result<PlantEvent> {
        let stale = |s: &Shared| match (&s.newest, after) {
            (None, _) => true,
            (Some(m), Some(a)) => m.step <= a,
            (Some(_), None) => false,
        };
        let guard = self.link.lock();
        let (guard, waited) = self
            .link
            .changed
            .wait_timeout_while(guard, timeout, |s| !s.finished && stale(s))
            .unwrap_or_else(|p| p.into_inner());
        if guard.finished {
            return Ok(PlantEvent::Finished);
        }
        if waited.timed_out() {
            bail!("the plant sent no new state for {:.1} s", timeout.as_secs_f64());
        }
        Ok(PlantEvent::State(guard.newest.clone().expect("a state: the wait ended on one")))
    }

    fn send(&mut self, plan: TimedPlan) -> Result<()> {
        self.link.lock().queue.receive(plan);
        Ok(())
    }

    fn drain_applied(&mut self) -> Vec<Applied> {
        std::mem::take(&mut self.link.lock().applied)
    }

    fn finish(mut self: Box<Self>) -> Result<PlantRun<T>> {
        let thread = self.thread.take().expect("the thread is joined once");
        thread.join().map_err(|_| anyhow!("the plant thread panicked"))
    }
}

impl<T: PlantTask> Drop for ThreadPlant<T> {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            self.link.lock().stop = true;
            let _ = thread.join();
        }
    }
}

/// Sleeps until `deadline` and returns how late it woke (zero if it was already past).
fn sleep_until(deadline: Instant) -> Duration {
    let now = Instant::now();
    if let Some(left) = deadline.checked_duration_since(now) {
        std::thread::sleep(left);
    }
    Instant::now().saturating_duration_since(deadline)
}

/// The plant thread: at `start + k dt` it publishes x_k and applies u_k (the state
/// reached is published at the next deadline, when a real plant would measure it).
/// Deadlines are absolute, so a late step does not shift the ones after it.
fn run_plant<T: PlantTask>(mut sim: Sim<T>, params: T::Params, steps: u64, link: &Link) -> PlantRun<T> {
    let start = Instant::now();
    let deadline = |k: u64| start + Duration::from_secs_f64(T::CONTROL_DT * k as f64);
    let mut u = vec![0.0; sim.pm.action_dim()];
    let mut run_metrics = PlantMetrics::<T>::new();
    let (mut late_ms, mut counts, mut diverged_at) = (Vec::with_capacity(steps as usize), [0u64; 3], None);
    // At each deadline the action for the step is picked and the state published under
    // one lock, so a plan that arrives after a state was published acts from the next
    // step on: the planner knows every action applied up to its state's step
    // ([`Measured::action`]).
    for k in 0..=steps {
        let late = sleep_until(deadline(k));
        let applied = {
            let mut s = link.lock();
            if s.stop {
                break;
            }
            let applied = (k < steps).then(|| s.queue.action(k, &mut u));
            s.newest = Some(Measured {
                step: k,
                t_s: sim.time(),
                x: sim.state(),
                action: applied.map(|_| u.clone()),
                at: Instant::now(),
            });
            if let Some(a) = applied {
                s.applied.push(a);
            }
            applied
        };
        link.changed.notify_all();
        let Some(applied) = applied else { break };
        late_ms.push(late.as_secs_f64() * 1e3);
        counts[match applied.source {
            ActionSource::Fresh => 0,
            ActionSource::Older => 1,
            ActionSource::Hold => 2,
        }] += 1;
        run_metrics.trace(k, &sim.poses());
        if !sim.step(&u) {
            diverged_at = Some(sim.time());
            break;
        }
        run_metrics.stepped(&sim, &params);
    }
    link.lock().finished = true;
    link.changed.notify_all();
    let [fresh, older, hold] = counts;
    PlantRun { sim, metrics: run_metrics, late_ms, fresh, older, hold, diverged_at }
}
