//! `pgcem eval`: run (or resume) an evaluation suite, each episode in-process.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::config::{ControllerKind, PlannerConfig};
use pgcem_planner::episode::{run_episode, EpisodeSetup, PlantSource};
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::task::push::sampling::{BoundaryBand, TargetSampling};
use pgcem_worker::with_task;

use crate::common::{load_task_policy_opt, stop_on_signal};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Suite file, e.g. configs/suites/performance.toml.
    #[arg(long)]
    pub suite: PathBuf,
    /// Output folder (default: results/<suite name>/run).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Episodes per cell (default: the suite's, the paper's 100).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Run only shard i of n (0-based: 0/2 and 1/2), for splitting across processes.
    #[arg(long)]
    pub shard: Option<String>,
    /// Episodes at once (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Episode length (s) instead of the suite's.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Keep going after a failed episode.
    #[arg(long)]
    pub keep_going: bool,
    /// Policy weights; default: the suite's `policy`, else the shipped one.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Run only these cells (comma-separated ids; default: all).
    #[arg(long, value_delimiter = ',')]
    pub cells: Vec<String>,
}

/// Runs the episode an evaluation suite asks for, in-process, on the task its
/// planner config names.
pub fn run_spec_episode(
    spec: &pgcem_eval::suite::EpisodeSpec,
    prior: Option<Arc<dyn Prior>>,
    threads: usize,
    cancel: Option<Arc<AtomicBool>>,
) -> Result<pgcem_planner::summary::EpisodeSummary> {
    let toml_text = spec.planner_config_toml()?;
    let cfg = PlannerConfig::from_toml_str(&toml_text).map_err(|e| anyhow::anyhow!("{e}"))?;
    let task = cfg.task.name.clone();
    with_task!(&task, T => run_spec_episode_of::<T>(spec, cfg, prior, threads, cancel))?
}

fn run_spec_episode_of<T: PlantTask>(
    spec: &pgcem_eval::suite::EpisodeSpec,
    cfg: PlannerConfig,
    prior: Option<Arc<dyn Prior>>,
    threads: usize,
    cancel: Option<Arc<AtomicBool>>,
) -> Result<pgcem_planner::summary::EpisodeSummary> {
    let object = spec.object.clone();
    let condition = spec.condition;
    let nominal = Arc::new(T::load(&object).with_context(|| format!("loading the {object} scene"))?);
    let target_sampling = match spec.target_sampling {
        pgcem_eval::suite::TargetSampling::Default => TargetSampling::Standard,
        pgcem_eval::suite::TargetSampling::NearBoundary => spec
            .boundary_band
            .unwrap_or(BoundaryBand::NEAR)
            .sampling(spec.workspace.unwrap_or(cfg.workspace())),
    };
    let value =
        pgcem_planner::terminal_value::load_terminal_value::<T>(&cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    let setup = EpisodeSetup {
        config: cfg,
        object,
        condition,
        seed: spec.seed,
        target_sampling,
        out_dir: None,
        log_samples: false,
        cancel,
        plant: PlantSource::Thread,
    };
    let mut backend = InProcessBackend::new(nominal.clone(), prior.clone(), threads)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .with_value(value);
    run_episode(&setup, &nominal, prior, &mut backend)
}

/// `pgcem eval`.
pub fn run(a: &EvalArgs) -> Result<()> {
    use pgcem_eval::runner::{run_suite, RunOptions, Shard};
    use pgcem_eval::suite::Suite;
    let suite = Suite::load(&a.suite).with_context(|| format!("loading suite {}", a.suite.display()))?;
    let needs_prior = suite
        .cells
        .iter()
        .filter(|c| a.cells.is_empty() || a.cells.contains(&c.id))
        .any(|c| c.controller != ControllerKind::Cem);
    let policy_path = a.policy.clone().or_else(|| suite.policy.clone());
    // The prior is the suite's task's (its planner config names the task).
    let base = PlannerConfig::load(&suite.planner_config)
        .with_context(|| format!("loading the suite's planner config {}", suite.planner_config.display()))?;
    let prior =
        with_task!(&base.task.name, T => load_task_policy_opt::<T>(policy_path.as_deref(), needs_prior))??;
    let policy = prior.as_ref().map(|p| pgcem_eval::runner::PolicyRecord {
        path: policy_path
            .clone()
            .or_else(|| with_task!(&base.task.name, T => T::default_prior()).ok().flatten())
            .unwrap_or_default(),
        checksum: format!("{:016x}", p.checksum()),
    });
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("results").join(&suite.name).join("run"));
    let shard: Option<Shard> = match &a.shard {
        Some(s) => Some(s.parse().map_err(|e| anyhow::anyhow!("--shard {s}: {e}"))?),
        None => None,
    };
    let jobs = if a.jobs == 0 { rayon::current_num_threads() } else { a.jobs };
    // Parallel episodes each roll out on one thread; a single episode uses every core.
    let threads = if jobs > 1 { 1 } else { 0 };
    let opts = RunOptions {
        episodes: a.episodes,
        shard,
        jobs,
        duration_s: a.duration,
        keep_going: a.keep_going,
        progress: true,
        command_line: std::env::args().collect(),
        cells: a.cells.clone(),
        policy,
        interrupt: Some(stop_on_signal(
            "interrupt: stopping the episodes in flight (they run again on resume) and writing run.json (again to exit at once)",
            "second interrupt: exiting without run.json",
        )?),
    };
    let cancel = opts.interrupt.clone();
    let outcome = run_suite(&suite, &out, &opts, &|spec| {
        run_spec_episode(spec, prior.clone(), threads, cancel.clone())
    })?;
    println!(
        "suite {}: {} planned, {} already done, {} completed, {} failed, {:.0} s; episodes in {}",
        suite.name,
        outcome.planned,
        outcome.skipped,
        outcome.completed,
        outcome.failed.len(),
        outcome.wall_s,
        out.join("episodes.jsonl").display()
    );
    Ok(())
}
