//! `pgcem`: the planner's command line. See `pgcem --help`.

use std::process::ExitCode;

use clap::Parser;
use pgcem_planner::cli::{self, Cli, Command};

fn main() -> ExitCode {
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_target(false).init();
    let cli = Cli::parse();
    if let Err(e) = pgcem_protocol::lifecycle::die_with_parent() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match &cli.command {
        Command::Episode(a) => cli::cmd_episode(a),
        Command::BenchRollout(a) => cli::cmd_bench_rollout(a),
        Command::BenchPolicy(a) => cli::cmd_bench_policy(a),
        Command::Train(a) => cli::cmd_train(a),
        Command::Bc(a) => cli::cmd_bc(a),
        Command::Eval(a) => cli::cmd_eval(a),
        Command::Report(a) => cli::cmd_report(a),
        Command::BenchIpc(a) => cli::cmd_bench_ipc(a),
        Command::Scaling(a) => cli::cmd_scaling(a),
        Command::Replay(a) => pgcem_planner::replay::cmd_replay(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", cli::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
