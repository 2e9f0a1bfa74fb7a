//! The episode's running metrics, summed step by step into the [`EpisodeSummary`]:
//! the plant's ([`PlantMetrics`]: cost, violations, success, error traces) and the
//! planner's ([`PlanMetrics`]: plan-step times, missing domains). On the wall clock
//! each side keeps its own, in its own thread.

use pgcem_worker::stats::quantile_sorted;
use pgcem_worker::task::plant::{EpisodeInit, PlantTask, Sim};
use pgcem_worker::task::pose::{orientation_error, position_error, PoseState};

use super::log::StepTiming;
use super::parts::{EpisodeSetup, TRACE_DT};
use crate::summary::{EpisodeSummary, RealtimeSummary};

/// The plant's side: what the applied steps cost and reached.
pub(super) struct PlantMetrics<T> {
    total_cost: f64,
    violations: u64,
    pub first_success: Option<f64>,
    pos_trace: Vec<f64>,
    ori_trace: Vec<f64>,
    task: std::marker::PhantomData<T>,
}

impl<T: PlantTask> PlantMetrics<T> {
    pub fn new() -> Self {
        Self {
            total_cost: 0.0,
            violations: 0,
            first_success: None,
            pos_trace: Vec::new(),
            ori_trace: Vec::new(),
            task: std::marker::PhantomData,
        }
    }

    /// Samples the error traces every [`TRACE_DT`] at the start of a step.
    pub fn trace(&mut self, step: u64, p: &PoseState) {
        if step.is_multiple_of((TRACE_DT / T::CONTROL_DT).round() as u64) {
            self.pos_trace.push(position_error(p));
            self.ori_trace.push(orientation_error(&p.obj_quat, &p.target_quat).to_degrees());
        }
    }

    /// Records the plant's state after a step: the task's stage cost l(x) (Eq. (19) for
    /// the push task), its constraint (Eq. (20); returns whether it is violated) and the
    /// first success.
    pub fn stepped(&mut self, plant: &Sim<T>, params: &T::Params) -> bool {
        let terms = plant.pm.running(&plant.data, params);
        self.total_cost += terms.cost;
        let violation = terms.violation > 0.0;
        self.violations += violation as u64;
        if self.first_success.is_none() && T::TOLERANCE.met_by(&plant.poses()) {
            self.first_success = Some(plant.time());
        }
        violation
    }
}

/// The planner's side: plan-step times and the domains that gave no result.
pub(super) struct PlanMetrics {
    plan_ms: Vec<f64>,
    plan_s_sum: f64,
    overhead_s: f64,
    missing: MissingDomains,
}

impl PlanMetrics {
    pub fn new(domains: usize) -> Self {
        Self { plan_ms: Vec::new(), plan_s_sum: 0.0, overhead_s: 0.0, missing: MissingDomains::new(domains) }
    }

    /// Plan steps recorded so far.
    pub fn plans(&self) -> u64 {
        self.plan_ms.len() as u64
    }

    /// Records a plan step's timing and the domains it missed.
    pub fn planned(&mut self, step: u64, timing: &StepTiming, lost_domains: &[usize]) {
        self.plan_ms.push(timing.plan_s * 1e3);
        self.plan_s_sum += timing.plan_s;
        self.overhead_s += timing.overhead_s;
        self.missing.record(step, lost_domains);
    }
}

/// How an episode ended: the plant at its end and what ran it.
pub(super) struct EpisodeEnd<'a, T: PlantTask> {
    pub setup: &'a EpisodeSetup,
    pub backend: &'a str,
    pub plant: &'a Sim<T>,
    pub init: &'a EpisodeInit,
    pub steps: u64,
    pub wall_s: f64,
    /// The wall clock's figures, `None` in lock-step.
    pub realtime: Option<RealtimeSummary>,
}

/// The summary of an episode from both sides' metrics.
pub(super) fn summary<T: PlantTask>(
    plant_m: PlantMetrics<T>,
    plan_m: PlanMetrics,
    end: EpisodeEnd<'_, T>,
) -> EpisodeSummary {
    let (setup, plant, steps) = (end.setup, end.plant, end.steps);
    let cfg = &setup.config;
    let p = plant.poses();
    let mut sorted = plan_m.plan_ms;
    sorted.sort_by(|a, b| a.total_cmp(b));
    EpisodeSummary {
        controller: cfg.planner.controller,
        object: setup.object.clone(),
        condition: setup.condition,
        domains: cfg.randomization.domains,
        risk: cfg.randomization.risk,
        backend: end.backend.into(),
        engine: pgcem_worker::engine_of(plant.pm.physics()),
        seed: setup.seed,
        success: T::TOLERANCE.met_by(&p),
        final_pos_err_m: position_error(&p),
        final_ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
        total_cost: plant_m.total_cost,
        time_to_success_s: plant_m.first_success,
        violation_pct: crate::summary::violation_pct(plant_m.violations, steps),
        plan_steps: steps,
        plan_ms_median: quantile_sorted(&sorted, 0.5).unwrap_or(0.0),
        plan_ms_p99: quantile_sorted(&sorted, 0.99).unwrap_or(0.0),
        ipc_overhead_pct: if plan_m.plan_s_sum > 0.0 {
            100.0 * plan_m.overhead_s / plan_m.plan_s_sum
        } else {
            0.0
        },
        duration_s: plant.time(),
        lost_domains: plan_m.missing.lost(),
        missed_steps: plan_m.missing.missed.clone(),
        pos_err_trace: plant_m.pos_trace,
        ori_err_trace: plant_m.ori_trace,
        trace_dt_s: TRACE_DT,
        initial_pose: end.init.object,
        target_pose: end.init.target,
        wall_s: end.wall_s,
        realtime: end.realtime,
    }
}

/// Per domain: the plan steps it missed, and since when it is missing. A domain
/// that answers again is back (its missed steps stay counted); one still missing
/// at the end is lost.
struct MissingDomains {
    missed: Vec<u64>,
    since: Vec<Option<u64>>,
}

impl MissingDomains {
    fn new(domains: usize) -> Self {
        Self { missed: vec![0; domains], since: vec![None; domains] }
    }

    /// Step `step` had no result from the domains in `missing`.
    fn record(&mut self, step: u64, missing: &[usize]) {
        for d in 0..self.missed.len() {
            if missing.contains(&d) {
                self.missed[d] += 1;
                if self.since[d].is_none() {
                    tracing::warn!(
                        "domain {d} gave no result at plan step {step}; planning with the other domains until it answers again"
                    );
                    self.since[d] = Some(step);
                }
            } else if let Some(since) = self.since[d].take() {
                tracing::info!(
                    "domain {d} is back at plan step {step} after missing {} plan steps",
                    step - since
                );
            }
        }
    }

    /// Domains still missing at the end, with a warning each.
    fn lost(&self) -> Vec<usize> {
        let lost: Vec<usize> = (0..self.since.len()).filter(|&d| self.since[d].is_some()).collect();
        for &d in &lost {
            tracing::warn!(
                "domain {d} lost: no result since plan step {} ({} plan steps missed)",
                self.since[d].unwrap_or(0),
                self.missed[d]
            );
        }
        lost
    }
}
