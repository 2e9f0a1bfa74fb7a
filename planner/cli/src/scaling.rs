//! `pgcem scaling`: plan-step latency and rollout throughput against D (and N).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::common::scene;

#[derive(Args, Debug)]
pub struct ScalingArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub domains: Vec<usize>,
    /// Sample counts N (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "96")]
    pub samples: Vec<usize>,
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    #[arg(long, default_value = "prism")]
    pub object: String,
    #[arg(long, default_value = "results/scaling")]
    pub out: PathBuf,
}

/// `pgcem scaling`.
pub fn run(a: &ScalingArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let rows = pgcem_eval::scaling::scaling_study(pm, &a.domains, &a.samples, a.horizon, a.repeats, &a.out)?;
    println!(
        "{:<11} {:>3} {:>5} {:>12} {:>12} {:>14}",
        "backend", "D", "N", "plan ms p50", "plan ms p90", "steps/s"
    );
    for r in &rows {
        println!(
            "{:<11} {:>3} {:>5} {:>12.1} {:>12.1} {:>14.0}",
            r.backend, r.domains, r.n_samples, r.plan_ms_median, r.plan_ms_p90, r.steps_per_s
        );
    }
    println!("wrote {} and {}", a.out.join("scaling.csv").display(), a.out.join("scaling.png").display());
    Ok(())
}
