//! `pgcem bc`: behaviour-clone the scripted push expert into a policy file.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::common::toml_or_default;

#[derive(Args, Debug)]
pub struct BcArgs {
    /// Output policy file.
    #[arg(long, default_value = "runs/bc/bc_prior_prism.safetensors")]
    pub out: PathBuf,
    /// BcConfig fields as TOML (default: BcConfig::default()).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `pgcem bc`.
pub fn run(a: &BcArgs) -> Result<()> {
    use pgcem_train::bc::{behaviour_clone, BcConfig};
    let mut cfg: BcConfig = toml_or_default(a.config.as_deref())?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let r = behaviour_clone(&cfg, &a.out)?;
    let report = a.out.with_extension("json");
    std::fs::write(&report, serde_json::to_string_pretty(&r)? + "\n")
        .with_context(|| format!("writing {}", report.display()))?;
    println!("policy: {}  report: {}", r.policy_path.display(), report.display());
    Ok(())
}
