//! `pgcem replay`: re-plan one logged step and check the action bit for bit.

use std::path::PathBuf;

use pgcem_planner::replay::{engine_version, replay_step};

/// Arguments of `pgcem replay`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The episode's log (`DIR/plan.mcap`).
    pub mcap: PathBuf,
    /// Plan step to re-plan (0-based).
    #[arg(long)]
    pub step: u64,
    /// The episode's policy (default: the shipped one); its checksum must match the log's.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Rollout threads (0: all cores); the result does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// `pgcem replay`: prints the outcome; an action that differs is an error.
pub fn run(a: &ReplayArgs) -> anyhow::Result<()> {
    let outcome = replay_step(&a.mcap, a.step, a.policy.as_deref(), a.threads)?;
    if let Some(other) = &outcome.other_engine {
        eprintln!("note: the log was written by {other}, this is {}", engine_version());
    }
    if outcome.identical() {
        println!("step {}: reproduced the logged action bit for bit: {:?}", outcome.step, outcome.logged);
        Ok(())
    } else {
        anyhow::bail!(
            "step {}: the replayed action {:?} differs from the logged {:?}",
            outcome.step,
            outcome.replayed,
            outcome.logged
        )
    }
}
