//! The closed loop on the wall clock (`[episode] clock = "wall"`): the plant steps
//! at the control period in its own thread ([`ThreadPlant`]) while the planner plans,
//! as fast as it can, from the plant's newest state.
//!
//! A plan takes time, so it is made for the state the plant will be in when it
//! arrives: from the measured state x_k, the nominal model is run forward over the
//! expected latency L (in control steps) with the actions the plant has already been
//! sent for steps k..k+L-1, and the plan starts at step k+L. The controller's warm
//! start is shifted by the steps that went by since its last plan. The plan hands
//! the plant its open-loop actions for steps k+L.. (its mean played on the nominal
//! model, the prior included for PG-CEM); the plant applies the newest plan's action
//! for each step, or holds (zero) where no plan covers it.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use pgcem_worker::policy::Prior;
use pgcem_worker::stats::quantile_sorted;
use pgcem_worker::task::plant::{PlantTask, Sim};
use pgcem_worker::task::pose::{orientation_error, position_error};

use super::log::{step_record, StepOutcome, StepTiming};
use super::metrics::{summary, EpisodeEnd, PlanMetrics};
use super::parts::{prepare, widen, write_summary, EpisodeSetup, PlantSource, PriorInput, StepProgress};
use super::plan_queue::{PlanQueue, TimedPlan};
use super::plant::{Plant, PlantEvent, PlantRun};
use super::thread_plant::ThreadPlant;
use super::zenoh_plant::ZenohPlant;
use crate::backend::RolloutBackend;
use crate::controller::{EvaluatedBatch, PlanContext, PlanOutput};
use crate::mcap_log::{RealtimeStep, ReplayRecord};
use crate::nominal::NominalPlayer;
use crate::summary::{EpisodeSummary, RealtimeSummary};

/// How long the planner waits for a new state before it gives the plant up.
pub const PLANT_TIMEOUT: Duration = Duration::from_secs(2);

/// Plan latencies remembered for the lead: the largest of these is expected next.
const LATENCY_MEMORY: usize = 5;

/// The lead L of the next plan: the largest of the last few latencies in control
/// steps, rounded up, at least one step (a plan made from x_k cannot act at t_k).
#[derive(Debug, Default)]
struct Lead {
    recent: VecDeque<f64>,
}

impl Lead {
    fn observe(&mut self, latency_s: f64) {
        if self.recent.len() == LATENCY_MEMORY {
            self.recent.pop_front();
        }
        self.recent.push_back(latency_s);
    }

    fn steps(&self, dt: f64) -> u64 {
        let expected = self.recent.iter().cloned().fold(0.0, f64::max);
        ((expected / dt).ceil() as u64).max(1)
    }
}

/// Runs one wall-clock episode, calling `progress` after every plan step.
pub(super) fn run_wall_clock<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
    progress: &mut dyn FnMut(&StepProgress),
) -> Result<EpisodeSummary> {
    let cfg = &setup.config;
    let run = prepare(setup, nominal, prior.as_deref(), backend)?;
    let (params, mut controller, init, mut log, steps) =
        (run.params, run.controller, run.init, run.log, run.steps);
    let a = nominal.action_dim();
    let horizon = cfg.horizon_steps();
    let delay = Duration::from_secs_f64(cfg.episode.plan_delay_ms / 1e3);
    let wall0 = Instant::now();
    let mut plant: Box<dyn Plant<T>> = match &setup.plant {
        PlantSource::Thread => Box::new(ThreadPlant::start(run.plant, params, steps)?),
        PlantSource::Zenoh { options, run: id } => {
            Box::new(ZenohPlant::start(options, id, run.plant, params, steps)?)
        }
    };
    let (mut sent, mut lead) = (PlanQueue::default(), Lead::default());
    let mut player = NominalPlayer::new(nominal.clone());
    let mut view = Sim::new(nominal.clone());
    let mut plan_m = PlanMetrics::new(cfg.randomization.domains);
    let mut prior_input = PriorInput::new(nominal.obs_dim(), a);
    let (mut latencies_ms, mut lead_sum, mut last, mut first_success) = (Vec::new(), 0u64, None::<u64>, None);
    let mut predicted = PredictedPaths::default();
    loop {
        if setup.cancelled() {
            bail!("interrupted at plant step {} of {steps}", last.unwrap_or(0));
        }
        let m = match plant.newest(last, PLANT_TIMEOUT)? {
            PlantEvent::State(m) => m,
            PlantEvent::Finished => break,
        };
        let lead_steps = lead.steps(T::CONTROL_DT);
        let first = m.step + lead_steps;
        let steps_elapsed = m.step - last.unwrap_or(0);
        last = Some(m.step);
        if first >= steps {
            continue; // a plan would start after the episode: wait for its end
        }
        // u_k is already applied; the plans sent so far decide the steps after it.
        let mut committed = m.action.clone().unwrap_or_else(|| vec![0.0; a]);
        committed.extend(sent.committed(m.step + 1, first, a));
        let x0 = player.predict(&m.x, &committed);
        view.restore(&x0);
        let prior_reading = prior.as_deref().map(|pr| prior_input.read(pr, &view));
        let prior_action = prior_reading.as_ref().map(|r| &r.mean[..]);
        let warm_start = controller.warm_start();
        let t0 = Instant::now();
        let out = match controller.plan(&PlanContext { step: first, x0: &x0, prior_action }, backend) {
            Ok(out) => out,
            Err(e) if setup.cancelled() => bail!("interrupted at plant step {} of {steps} ({e})", m.step),
            Err(e) => return Err(e).with_context(|| format!("plan step for control step {first}")),
        };
        let timing = StepTiming::of(&out.stats, t0.elapsed().as_secs_f64(), backend.concurrent_domains());
        if !delay.is_zero() {
            std::thread::sleep(delay);
        }
        let id = plan_m.plans();
        let actions =
            plan_actions(&mut player, &x0, &out, controller.last_batch(), prior.as_deref(), horizon);
        predicted.push(first, object_path(&mut player, &x0, &actions));
        let plan = TimedPlan { id, first_step: first, action_dim: a, actions };
        plant.send(plan.clone())?;
        sent.receive(plan);
        let latency = m.at.elapsed().as_secs_f64();
        lead.observe(latency);
        latencies_ms.push(latency * 1e3);
        lead_sum += lead_steps;
        plan_m.planned(first, &timing, &out.stats.lost_domains);

        view.restore(&m.x);
        let poses = view.poses();
        let prediction_err_m = predicted.error_at(m.step, &poses.obj_pos);
        if first_success.is_none() && T::TOLERANCE.met_by(&poses) {
            first_success = Some(m.t_s);
        }
        progress(&StepProgress {
            done: m.step,
            steps,
            t_s: m.t_s,
            pos_err_m: position_error(&poses),
            ori_err_deg: orientation_error(&poses.obj_quat, &poses.target_quat).to_degrees(),
            first_success_s: first_success,
        });
        let applied = plant.drain_applied();
        if let Some(log) = log.as_mut() {
            log.planned(m.t_s, first, &x0, controller.last_batch(), prior.as_deref())?;
            let action: Vec<f64> = out.action.iter().map(|&u| f64::from(u)).collect();
            let replay = ReplayRecord {
                step: first,
                x0,
                prior_action: prior_reading.as_ref().map(|r| widen(&r.mean)),
                warm_start,
                sample_seed: setup.seed,
                domain_seed: cfg.randomization.seed.unwrap_or(setup.seed),
                missing_domains: out.stats.lost_domains.clone(),
                action: action.clone(),
            };
            let violation = view.pm.running(&view.data, &params).violation > 0.0;
            let outcome =
                StepOutcome { action, prior: prior_reading, violation, uses_prior: controller.uses_prior() };
            let mut record = step_record(&view, first, &outcome, &out.stats, &timing);
            record.realtime = Some(RealtimeStep {
                state_step: m.step,
                state_t_s: m.t_s,
                lead_steps,
                steps_elapsed,
                latency_ms: latency * 1e3,
                prediction_err_m,
                applied,
            });
            log.stepped(&view, &replay, record)?;
        }
    }
    let run = plant.finish()?;
    if let Some(t) = run.diverged_at {
        bail!("the plant simulation diverged at t = {t:.2} s");
    }
    let wall_s = wall0.elapsed().as_secs_f64();
    let realtime =
        realtime_summary(&run, &plan_m, &latencies_ms, lead_sum, wall_s, cfg.episode.plan_delay_ms);
    let PlantRun { sim, metrics, .. } = run;
    let poses = sim.poses();
    progress(&StepProgress {
        done: steps,
        steps,
        t_s: sim.time(),
        pos_err_m: position_error(&poses),
        ori_err_deg: orientation_error(&poses.obj_quat, &poses.target_quat).to_degrees(),
        first_success_s: metrics.first_success,
    });
    let end = EpisodeEnd {
        setup,
        backend: backend.name(),
        plant: &sim,
        init: &init,
        steps,
        wall_s,
        realtime: Some(realtime),
    };
    let summary = summary(metrics, plan_m, end);
    write_summary(setup, log, &summary)?;
    Ok(summary)
}

/// The open-loop actions a plan hands the plant (`horizon x action_dim`): its mean
/// played from x0 on the nominal model (u_t = mu_pi(x_t) + du_t for PG-CEM, the mean
/// itself for CEM, the prior alone for `policy`), its first action the one the
/// controller chose.
fn plan_actions<T: PlantTask>(
    player: &mut NominalPlayer<T>,
    x0: &[f64],
    out: &PlanOutput,
    batch: Option<EvaluatedBatch<'_>>,
    prior: Option<&dyn Prior>,
    horizon: usize,
) -> Vec<f64> {
    let zeros;
    let (mean, residual) = match batch {
        Some(b) => (b.mean, b.residual),
        None => {
            zeros = vec![0.0; horizon * player.action_dim()];
            (&zeros[..], true)
        }
    };
    let mut actions = Vec::with_capacity(mean.len());
    player.start(x0);
    player.play(mean, residual, prior, |u, _| actions.extend_from_slice(u));
    for (slot, &u) in actions.iter_mut().zip(&out.action) {
        *slot = f64::from(u);
    }
    if actions.is_empty() {
        actions.extend(out.action.iter().map(|&u| f64::from(u)));
    }
    actions
}

/// The object positions a plan's actions reach on the nominal model from x0: the
/// first x0's, then one after each action.
fn object_path<T: PlantTask>(player: &mut NominalPlayer<T>, x0: &[f64], actions: &[f64]) -> Vec<[f64; 3]> {
    let mut path = vec![player.start(x0).poses().obj_pos];
    player.play(actions, false, None, |_, sim| path.push(sim.poses().obj_pos));
    path
}

/// The object path each plan predicted, from its first step on, to hold the states
/// measured later against. Sorted by first step: a plan supersedes those that start
/// at or after its own first step (as the plant's [`PlanQueue`] does).
#[derive(Debug, Default)]
struct PredictedPaths {
    plans: VecDeque<(u64, Vec<[f64; 3]>)>,
}

impl PredictedPaths {
    fn push(&mut self, first: u64, path: Vec<[f64; 3]>) {
        while self.plans.back().is_some_and(|&(f, _)| f >= first) {
            self.plans.pop_back();
        }
        self.plans.push_back((first, path));
    }

    /// The distance (m) between the object position measured at `step` and the one
    /// predicted there by the plan in force (the newest starting at or before it);
    /// `None` where no plan covers the step. Steps come in increasing order.
    fn error_at(&mut self, step: u64, measured: &[f64; 3]) -> Option<f64> {
        while self.plans.get(1).is_some_and(|&(f, _)| f <= step) {
            self.plans.pop_front();
        }
        let (first, path) = self.plans.front().filter(|(f, _)| *f <= step)?;
        let p = path.get((step - first) as usize)?;
        Some((0..3).map(|i| (p[i] - measured[i]).powi(2)).sum::<f64>().sqrt())
    }
}

/// The wall clock's figures of an episode.
fn realtime_summary<T: PlantTask>(
    run: &PlantRun<T>,
    plan_m: &PlanMetrics,
    latencies_ms: &[f64],
    lead_sum: u64,
    wall_s: f64,
    plan_delay_ms: f64,
) -> RealtimeSummary {
    let plans = plan_m.plans();
    let applied = (run.fresh + run.older + run.hold).max(1) as f64;
    let mut latency = latencies_ms.to_vec();
    latency.sort_by(|a, b| a.total_cmp(b));
    let mut late = run.late_ms.clone();
    late.sort_by(|a, b| a.total_cmp(b));
    let half_period_ms = 0.5e3 * T::CONTROL_DT;
    RealtimeSummary {
        plans,
        replan_hz: if wall_s > 0.0 { plans as f64 / wall_s } else { 0.0 },
        latency_ms_p50: quantile_sorted(&latency, 0.5).unwrap_or(0.0),
        latency_ms_p99: quantile_sorted(&latency, 0.99).unwrap_or(0.0),
        lead_steps_mean: if plans > 0 { lead_sum as f64 / plans as f64 } else { 0.0 },
        stale_pct: 100.0 * (run.older + run.hold) as f64 / applied,
        hold_pct: 100.0 * run.hold as f64 / applied,
        plan_delay_ms,
        plant_late_ms_p99: quantile_sorted(&late, 0.99).unwrap_or(0.0),
        plant_late_ms_max: late.last().copied().unwrap_or(0.0),
        plant_overruns: run.late_ms.iter().filter(|&&l| l > half_period_ms).count() as u64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_held_against_the_plan_in_force_at_its_step() {
        let path = |x0: f64, n: usize| (0..n).map(|i| [x0 + i as f64, 0.0, 0.0]).collect::<Vec<_>>();
        let mut p = PredictedPaths::default();
        assert_eq!(p.error_at(0, &[0.0; 3]), None, "no plan yet");
        p.push(2, path(10.0, 3)); // steps 2, 3, 4 at x = 10, 11, 12
        assert_eq!(p.error_at(1, &[0.0; 3]), None, "before the first plan starts");
        assert_eq!(p.error_at(3, &[11.5, 0.0, 0.0]), Some(0.5));
        p.push(6, path(20.0, 2));
        p.push(5, path(30.0, 2)); // supersedes the plan from step 6 before it started
        assert_eq!(p.error_at(4, &[12.0, 0.0, 3.0]), Some(3.0), "still the first plan");
        assert_eq!(p.error_at(5, &[30.0, 0.0, 0.0]), Some(0.0));
        assert_eq!(p.error_at(6, &[31.0, 4.0, 0.0]), Some(4.0), "the step-6 plan was superseded");
        assert_eq!(p.error_at(7, &[0.0; 3]), None, "past the path's end");
    }

    #[test]
    fn the_lead_is_the_largest_recent_latency_in_steps_rounded_up_and_at_least_one() {
        let mut lead = Lead::default();
        assert_eq!(lead.steps(0.02), 1, "before any plan");
        lead.observe(0.005);
        assert_eq!(lead.steps(0.02), 1);
        lead.observe(0.041);
        assert_eq!(lead.steps(0.02), 3, "41 ms is 2.05 periods: 3 steps");
        for _ in 0..LATENCY_MEMORY {
            lead.observe(0.01);
        }
        assert_eq!(lead.steps(0.02), 1, "the 41 ms plan has left the memory");
    }
}
