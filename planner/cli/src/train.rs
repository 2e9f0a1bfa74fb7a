//! `pgcem train`: PPO on the push task (checkpoints, `--resume`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use pgcem_train::push_env::default_approach_offset as push_approach_offset;

use crate::common::{scene, stop_on_signal, toml_or_default};

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Output folder: policy.safetensors, checkpoint/, learning_curve.{csv,png}.
    #[arg(long, default_value = "runs/train")]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// PPO settings (TOML with PpoConfig fields); command-line flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Total environment steps (all envs together).
    #[arg(long)]
    pub env_steps: Option<u64>,
    /// Parallel environments.
    #[arg(long, default_value_t = 64)]
    pub num_envs: usize,
    /// Stop this invocation after this many minutes (a checkpoint is written).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Warm start from this policy file (e.g. behaviour-cloned demonstrations).
    #[arg(long)]
    pub init: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Rayon threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// `pgcem train`.
pub fn run(a: &TrainArgs) -> Result<()> {
    use pgcem_train::push_env::{PushRewardConfig, PushVecEnv};
    use pgcem_train::{train_until, PpoConfig};
    if a.threads > 0 {
        rayon::ThreadPoolBuilder::new().num_threads(a.threads).build_global().ok();
    }
    let mut cfg: PpoConfig = toml_or_default(a.config.as_deref())?;
    if let Some(n) = a.env_steps {
        cfg.total_env_steps = n;
    }
    if let Some(m) = a.minutes {
        cfg.max_wall_s = Some(m * 60.0);
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if a.init.is_some() {
        cfg.init_policy = a.init.clone();
    }
    cfg.training_revision = pgcem_planner::provenance::git(&["rev-parse", "HEAD"])
        .unwrap_or_else(|| cfg.training_revision.clone());
    let pm = scene("prism")?;
    let approach = push_approach_offset();
    let mut env = PushVecEnv::new(pm, a.num_envs, PushRewardConfig::default(), approach);
    let stop = stop_on_signal(
        "interrupt: finishing this iteration and writing the checkpoint (again to exit at once)",
        "second interrupt: exiting without a final checkpoint",
    )?;
    let r = train_until(&mut env, &cfg, &a.out, a.resume, &stop)?;
    if r.stopped {
        println!("stopped by signal; continue with the same command and --resume");
    }
    let last = r.curve.last();
    println!(
        "trained {} env steps in {:.0} s (physics {:.0} s, update {:.0} s, inference {:.0} s); last mean return {:.1}, success rate {:.2}",
        r.env_steps,
        r.wall_s,
        r.physics_s,
        r.update_s,
        r.inference_s,
        last.map_or(f64::NAN, |c| c.mean_return),
        last.map_or(f64::NAN, |c| c.success_rate)
    );
    println!("curve: {}", r.curve_csv.display());
    println!("policy: {}", a.out.join("policy.safetensors").display());
    Ok(())
}
