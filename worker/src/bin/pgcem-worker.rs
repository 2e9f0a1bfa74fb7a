//! `pgcem-worker`: one physics domain of a distributed pgcem run.
//!
//! Joins the run's iceoryx2 services, loads the scene (and the policy prior),
//! announces readiness, then evaluates every batch the planner publishes in its
//! own randomized domain and publishes per-sample J and C. Exits 0 on the
//! planner's shutdown, when the planner is gone, or on SIGINT/SIGTERM; non-zero on
//! errors (e.g. 2 for a planner of another protocol version).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use iceoryx2::prelude::SignalHandlingMode;
use pgcem_protocol::ipc::{quiet_iceoryx2_logs, RunId};
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::ipc_worker::physics::DomainRollouts;
use pgcem_worker::ipc_worker::{serve, WorkerError, WorkerExit, WorkerOptions};

/// Rollout worker for one physics domain of a pgcem run (iceoryx2 shared memory).
#[derive(Parser, Debug)]
#[command(name = "pgcem-worker", version)]
struct Args {
    /// Run id shared with the planner (`pgcem episode --run-id`): [A-Za-z0-9-], at most 40 characters.
    #[arg(long)]
    run_id: String,
    /// Index d of the physics domain this worker evaluates (0-based).
    #[arg(long)]
    domain: usize,
    /// Object to push: prism, cube, tblock, or the path of an MJCF file with one free body.
    #[arg(long, default_value = "prism")]
    object: String,
    /// Policy prior (safetensors) for residual (Policy-guided CEM) batches.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Rollout threads (0: all cores; with D workers on one machine give each about cores / D).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// File to create once the worker is ready (for a supervisor to wait on).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// Seconds to wait for a planner that has not shown up yet before giving up.
    #[arg(long, default_value_t = 120.0)]
    planner_timeout: f64,
    /// Idle seconds after which the worker checks that its planner still exists.
    #[arg(long, default_value_t = 0.5)]
    heartbeat: f64,
}

fn seconds(name: &str, value: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(value).map_err(|_| format!("--{name} must be a non-negative number of seconds, got {value}"))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let tag = format!("pgcem-worker[domain {} pid {}]", args.domain, std::process::id());
    match run(&args) {
        Ok(exit) => {
            let why = match exit {
                WorkerExit::Shutdown => "planner finished",
                WorkerExit::PlannerGone => "planner is gone",
                WorkerExit::Terminated => "termination signal",
            };
            eprintln!("{tag}: exiting ({why})");
            ExitCode::SUCCESS
        }
        Err(Failure::Usage(message)) => {
            eprintln!("{tag}: error: {message}");
            ExitCode::from(64)
        }
        Err(Failure::Worker(e @ WorkerError::Protocol(_))) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::from(2)
        }
        Err(Failure::Worker(e)) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

enum Failure {
    Usage(String),
    Worker(WorkerError),
}

fn run(args: &Args) -> Result<WorkerExit, Failure> {
    quiet_iceoryx2_logs();
    let run = RunId::parse(&args.run_id).map_err(|e| Failure::Usage(e.to_string()))?;
    if args.domain >= pgcem_protocol::MAX_DOMAINS {
        return Err(Failure::Usage(format!(
            "--domain {} is out of range: a run has at most {} domains",
            args.domain,
            pgcem_protocol::MAX_DOMAINS
        )));
    }
    let object: ObjectSpec = args.object.parse().unwrap_or_else(|never| match never {});
    let mut rollouts = DomainRollouts::new(&object, args.policy.as_deref(), args.threads)
        .map_err(|e| Failure::Usage(e.to_string()))?;
    let options = WorkerOptions {
        run,
        domain: args.domain,
        state_len: rollouts.state_len(),
        policy_checksum: rollouts.policy_checksum(),
        planner_timeout: seconds("planner-timeout", args.planner_timeout).map_err(Failure::Usage)?,
        heartbeat: seconds("heartbeat", args.heartbeat)
            .and_then(|d| if d >= Duration::from_millis(10) { Ok(d) } else { Err("--heartbeat must be at least 0.01 s".into()) })
            .map_err(Failure::Usage)?,
        ready_file: args.ready_file.clone(),
        signals: SignalHandlingMode::HandleTerminationRequests,
    };
    serve(&options, |batch, out| rollouts.compute(batch, out)).map_err(Failure::Worker)
}
