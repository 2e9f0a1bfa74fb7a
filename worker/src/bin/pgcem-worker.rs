//! `pgcem-worker`: one physics domain of a distributed pgcem run.
//!
//! Joins the run's iceoryx2 services and waits for its planner; loads the object
//! and the prior the planner's handshake names (or checks its own `--object` /
//! `--policy` against them), then evaluates every batch the planner publishes in
//! its own randomized domain and publishes per-sample J and C. Exits 0 on the
//! planner's shutdown, when the planner is gone, or on SIGINT/SIGTERM; non-zero on
//! errors (2 for a planner of another protocol version or engine, or a run this
//! worker refused; 64 for bad options).

use std::process::ExitCode;

use clap::Parser;
use pgcem_protocol::ipc::quiet_iceoryx2_logs;
use pgcem_protocol::lifecycle::die_with_parent;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::ipc_worker::cli::{exit_code, Failure, WorkerArgs};
use pgcem_worker::ipc_worker::planner_run::PlannerRun;
use pgcem_worker::ipc_worker::{serve, WorkerExit};

/// Rollout worker for one physics domain of a pgcem run (iceoryx2 shared memory).
#[derive(Parser, Debug)]
#[command(name = "pgcem-worker", version = pgcem_worker::version_line())]
struct Args {
    #[command(flatten)]
    worker: WorkerArgs,
}

fn main() -> ExitCode {
    let args = Args::parse().worker;
    let tag = args.tag("pgcem-worker");
    if let Err(e) = die_with_parent() {
        eprintln!("{tag}: error: {e}");
        return ExitCode::FAILURE;
    }
    exit_code(&tag, run(&args))
}

fn run(args: &WorkerArgs) -> Result<WorkerExit, Failure> {
    quiet_iceoryx2_logs();
    let options = args.options()?;
    let object: Option<ObjectSpec> =
        args.object.as_deref().map(|o| o.parse().unwrap_or_else(|never| match never {}));
    let mut server =
        PlannerRun::new(args.task.as_deref(), object.as_ref(), args.policy.as_deref(), args.threads)
            .map_err(|e| Failure::Usage(e.to_string()))?;
    serve(&options, &mut server).map_err(Failure::Worker)
}
