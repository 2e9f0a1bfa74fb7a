//! `pgcem fit-value`: fit the learned terminal value V(x) of `[cost] terminal = "value"`
//! to the discounted Eq. (19) cost-to-go of the prior's own episodes.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use pgcem_planner::config::PlannerConfig;
use pgcem_train::value_fit::{fit_value, write_report, ValueFitConfig};
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::task::prior::load_task_prior;
use pgcem_worker::value::{save_value, ValueInfo};

#[derive(Args, Debug)]
pub struct FitValueArgs {
    /// The task (a registered name).
    #[arg(long, default_value = "push")]
    pub task: String,
    /// The object (default: the task's).
    #[arg(long)]
    pub object: Option<String>,
    /// The prior whose episodes V is fitted to (default: the task's shipped prior).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Episodes simulated (the last --holdout of them held out).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    #[arg(long, default_value_t = 40)]
    pub holdout: usize,
    /// Control steps per episode whose targets are kept (500: Table I's 10 s).
    #[arg(long, default_value_t = 500)]
    pub steps: usize,
    /// Steps simulated past them, so their targets are not cut short.
    #[arg(long, default_value_t = 150)]
    pub tail: usize,
    /// Discount per control step of the target.
    #[arg(long, default_value_t = 0.98)]
    pub gamma: f64,
    /// Std of the Gaussian noise on the prior's actions (state coverage).
    #[arg(long, default_value_t = 0.1)]
    pub noise: f64,
    /// Hidden layer sizes (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "128,128")]
    pub hidden: Vec<usize>,
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    #[arg(long, default_value_t = 256)]
    pub minibatch: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The value file to write.
    #[arg(long, default_value = "runs/value/value.safetensors")]
    pub out: PathBuf,
    /// Where report.json and calibration.csv go (default: beside --out).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// `pgcem fit-value`.
pub fn run(a: &FitValueArgs) -> Result<()> {
    pgcem_worker::with_task!(a.task.as_str(), T => fit::<T>(a))?
}

fn fit<T: PlantTask>(a: &FitValueArgs) -> Result<()> {
    let object = match &a.object {
        Some(o) => o.parse().unwrap_or_else(|never| match never {}),
        None => T::DEFAULT_OBJECT,
    };
    let object: ObjectSpec = object;
    let pm = std::sync::Arc::new(
        T::load(&object).with_context(|| format!("loading the {} scene", object.label()))?,
    );
    let policy =
        a.policy.clone().or_else(T::default_prior).context("the task ships no prior: give --policy")?;
    let prior = load_task_prior::<T>(&policy).with_context(|| format!("loading {}", policy.display()))?;
    let params =
        T::decode_params(&PlannerConfig::default().task_params::<T>()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let cfg = ValueFitConfig {
        episodes: a.episodes,
        holdout: a.holdout,
        steps: a.steps,
        tail: a.tail,
        gamma: a.gamma,
        noise: a.noise,
        hidden: a.hidden.clone(),
        epochs: a.epochs,
        minibatch: a.minibatch,
        lr: a.lr,
        seed: a.seed,
    };
    let say = |m: &str| eprintln!("fit-value: {m}");
    let (value, report) = fit_value(&pm, &prior, &params, &cfg, &say).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let info = ValueInfo {
        target: format!(
            "discounted Eq. (19) stage cost of the task's default weights along the prior's episodes (mean action \
             + N(0, {}^2) noise), Monte-Carlo, gamma {}",
            a.noise, a.gamma
        ),
        gamma: a.gamma,
        training_revision: format!(
            "{} pgcem fit-value, prior {} (checksum {:016x}), {}",
            pgcem_planner::provenance::git(&["rev-parse", "--short", "HEAD"]).unwrap_or_else(|| "unknown revision".into()),
            policy.display(),
            pgcem_worker::policy::Prior::checksum(&prior),
            pgcem_worker::mujoco::engine_version()
        ),
        seed: a.seed,
        samples: report.train_pairs as u64,
    };
    save_value(&value, &info, &a.out)?;
    let dir = a.report.clone().unwrap_or_else(|| a.out.with_extension("report"));
    write_report(&report, &cfg, &dir)
        .with_context(|| format!("writing the report into {}", dir.display()))?;
    println!(
        "value: {} (checksum {:016x})  held out: R^2 {:.3}, RMSE {:.2} (targets {:.1} +- {:.1})  report: {}",
        a.out.display(),
        pgcem_worker::value::TerminalValue::checksum(&value),
        report.holdout_r2,
        report.holdout_mse.sqrt(),
        report.target_mean,
        report.target_std,
        dir.display()
    );
    Ok(())
}
