//! The lock-step closed loop (the default, and the one the reproducible experiments
//! use): at each control step take x0 from the plant, plan, apply u0, step the plant.
//! The plant waits for every plan, so an episode is a function of its seed.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::task::pose::{orientation_error, position_error};

use super::log::{step_record, StepOutcome, StepTiming};
use super::metrics::{summary, EpisodeEnd, PlanMetrics, PlantMetrics};
use super::parts::{prepare, widen, write_summary, EpisodeSetup, PriorInput, StepProgress};
use crate::backend::RolloutBackend;
use crate::controller::PlanContext;
use crate::mcap_log::ReplayRecord;
use crate::summary::EpisodeSummary;

/// Runs one lock-step episode, calling `progress` after every control step.
pub(super) fn run_lock_step<T: PlantTask>(
    setup: &EpisodeSetup,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    backend: &mut dyn RolloutBackend,
    progress: &mut dyn FnMut(&StepProgress),
) -> Result<EpisodeSummary> {
    let cfg = &setup.config;
    let run = prepare(setup, nominal, prior.as_deref(), backend)?;
    let (params, mut controller, mut plant, init, mut log, steps) =
        (run.params, run.controller, run.plant, run.init, run.log, run.steps);
    let wall0 = Instant::now();
    let mut plant_m = PlantMetrics::<T>::new();
    let mut plan_m = PlanMetrics::new(cfg.randomization.domains);
    let mut prior_input = PriorInput::new(nominal.obs_dim(), nominal.action_dim());
    for step in 0..steps {
        if setup.cancelled() {
            bail!("interrupted at control step {step} of {steps}");
        }
        plant_m.trace(step, &plant.poses());
        let x0 = plant.state();
        let prior_reading = prior.as_deref().map(|pr| prior_input.read(pr, &plant));
        let prior_action = prior_reading.as_ref().map(|r| &r.mean[..]);
        let warm_start = controller.warm_start();
        let t0 = Instant::now();
        let out = match controller.plan(&PlanContext { step, x0: &x0, prior_action }, backend) {
            Ok(out) => out,
            // The signal may have ended the workers too (e.g. workers in this process group):
            // their loss is then the interruption.
            Err(e) if setup.cancelled() => bail!("interrupted at control step {step} of {steps} ({e})"),
            Err(e) => return Err(e).with_context(|| format!("plan step {step}")),
        };
        let timing = StepTiming::of(&out.stats, t0.elapsed().as_secs_f64(), backend.concurrent_domains());
        if let Some(log) = log.as_mut() {
            log.planned(plant.time(), step, &x0, controller.last_batch(), prior.as_deref())?;
        }
        plan_m.planned(step, &timing, &out.stats.lost_domains);
        let action: Vec<f64> = out.action.iter().map(|&a| f64::from(a)).collect();
        if !plant.step(&action) {
            bail!("the plant simulation diverged at t = {:.2} s", plant.time());
        }
        let poses = plant.poses();
        let violation = plant_m.stepped(&plant, &params);
        progress(&StepProgress {
            done: step + 1,
            steps,
            t_s: plant.time(),
            pos_err_m: position_error(&poses),
            ori_err_deg: orientation_error(&poses.obj_quat, &poses.target_quat).to_degrees(),
            first_success_s: plant_m.first_success,
        });
        if let Some(log) = log.as_mut() {
            let replay = ReplayRecord {
                step,
                x0,
                prior_action: prior_reading.as_ref().map(|r| widen(&r.mean)),
                warm_start,
                sample_seed: setup.seed,
                domain_seed: cfg.randomization.seed.unwrap_or(setup.seed),
                missing_domains: out.stats.lost_domains.clone(),
                action: action.clone(),
            };
            let outcome =
                StepOutcome { action, prior: prior_reading, violation, uses_prior: controller.uses_prior() };
            log.stepped(&plant, &replay, step_record(&plant, step, &outcome, &out.stats, &timing))?;
        }
    }
    let wall_s = wall0.elapsed().as_secs_f64();
    let end = EpisodeEnd {
        setup,
        backend: backend.name(),
        plant: &plant,
        init: &init,
        steps,
        wall_s,
        realtime: None,
    };
    let summary = summary(plant_m, plan_m, end);
    write_summary(setup, log, &summary)?;
    Ok(summary)
}
