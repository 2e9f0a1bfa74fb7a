//! `pgcem-worker`: one physics domain of a distributed pgcem run.
//!
//! Joins the run's iceoryx2 services, loads the scene (and the policy prior),
//! announces readiness, then evaluates every batch the planner publishes in its
//! own randomized domain and publishes per-sample J and C. Exits 0 on the
//! planner's shutdown, when the planner is gone, or on SIGINT/SIGTERM; non-zero on
//! errors (2 for a planner of another protocol version or engine, 64 for bad options).

use std::process::ExitCode;

use clap::Parser;
use pgcem_protocol::ipc::quiet_iceoryx2_logs;
use pgcem_protocol::lifecycle::die_with_parent;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::domain_rollouts::DomainRollouts;
use pgcem_worker::ipc_worker::cli::{exit_code, Failure, WorkerArgs};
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
    args.validate()?;
    let object: ObjectSpec = args.object.parse().unwrap_or_else(|never| match never {});
    let mut rollouts = DomainRollouts::new(&object, args.policy.as_deref(), args.threads)
        .map_err(|e| Failure::Usage(e.to_string()))?;
    let options = args.options(rollouts.state_len(), rollouts.policy_checksum())?;
    serve(&options, |batch, domain, out| rollouts.compute(batch, domain, out)).map_err(Failure::Worker)
}
