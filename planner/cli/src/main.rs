//! `pgcem`: the command line of Policy-guided CEM. See `pgcem --help`; each command
//! lives in a module of its own.

mod bc;
mod bench;
mod common;
mod episode;
mod eval;
mod fit_value;
mod prior_spread;
mod progress;
mod replay;
mod report;
mod scaling;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Policy-guided CEM: sampling-based MPC guided by an RL policy, for the Franka push task.
#[derive(Parser, Debug)]
#[command(name = "pgcem", version = pgcem_worker::version_line(), about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one closed-loop push episode; writes DIR/summary.json and DIR/plan.mcap.
    Episode(episode::EpisodeArgs),
    /// Rollout-engine throughput against raw mj_step on the same cores.
    BenchRollout(bench::BenchRolloutArgs),
    /// Batched policy inference time against the physics time of one control step.
    BenchPolicy(bench::BenchPolicyArgs),
    /// Train the RL prior with PPO on the push task (checkpoints; resumable).
    Train(train::TrainArgs),
    /// Behaviour-clone the scripted push expert into a policy file (PPO warm start).
    Bc(bc::BcArgs),
    /// Fit the learned terminal value V(x) (`[cost] terminal = "value"`) to the prior's episodes.
    FitValue(fit_value::FitValueArgs),
    /// Run (or resume) an evaluation suite: seeded episodes for every cell.
    Eval(eval::EvalArgs),
    /// Merge suite run folders (shards) and write tables, CSV/JSON and plots.
    Report(report::ReportArgs),
    /// Plan-step time with the iceoryx2 backend against the in-process backend, same work.
    BenchIpc(bench::BenchIpcArgs),
    /// Plan-step latency and rollout throughput against D, W, threads and N per backend: CSV + PNG.
    Scaling(scaling::ScalingArgs),
    /// The scaling model fitted to a scaling.csv, checked against it, projected to H hosts x C cores.
    ScalingModel(scaling::ScalingModelArgs),
    /// Re-plan one logged step from DIR/plan.mcap and check the action bit for bit.
    Replay(replay::ReplayArgs),
    /// The prior's standard deviation along a logged episode: plot and coefficient of variation.
    PriorSpread(prior_spread::PriorSpreadArgs),
}

/// Info lines on stderr; Zenoh's own crates (session ids, "reached at" lines) only
/// from warnings up.
fn init_logging() {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::prelude::*;
    let filter = Targets::new().with_default(LevelFilter::INFO).with_target("zenoh", LevelFilter::WARN);
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_target(false))
        .with(filter)
        .init();
}

fn main() -> ExitCode {
    pgcem_protocol::lifecycle::end_quietly_on_closed_pipe();
    pgcem_protocol::lifecycle::report_file_size_limit_as_an_error();
    init_logging();
    let cli = Cli::parse();
    if let Err(e) = pgcem_protocol::lifecycle::die_with_parent() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match &cli.command {
        Command::Episode(a) => episode::run(a),
        Command::BenchRollout(a) => bench::rollout(a),
        Command::BenchPolicy(a) => bench::policy(a),
        Command::Train(a) => train::run(a),
        Command::Bc(a) => bc::run(a),
        Command::FitValue(a) => fit_value::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Report(a) => report::run(a),
        Command::BenchIpc(a) => bench::ipc(a),
        Command::Scaling(a) => scaling::run(a),
        Command::ScalingModel(a) => scaling::model(a),
        Command::Replay(a) => replay::run(a),
        Command::PriorSpread(a) => prior_spread::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", common::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
