//! pgcem's physics side: MuJoCo bindings (2.2.2, or 4.1 with the `mujoco4` feature), the Franka push scene and task,
//! per-domain models, the parallel rollout engine, the policy prior's inference,
//! and (in `src/bin`) the worker process.

pub mod assets;
pub mod atomic_write;
pub mod bench;
pub mod checksum;
pub mod domain_rollouts;
pub mod ipc_worker;
pub mod mujoco;
pub mod policy;
pub mod policy_bench;
pub mod rollout;
pub mod stats;
pub mod task;
pub mod value;

pub use pgcem_protocol::{DomainParams, TaskParams};

/// The physics this process simulates with: engine and [`task::Physics`], e.g.
/// `MuJoCo 4.1.0 (implicitfast-gravcomp)`. Reported by `pgcem --version`,
/// `summary.json`, the MCAP header and `bench-rollout`; planner and workers
/// refuse each other in the handshake when it differs (their costs would not mix).
pub fn engine() -> String {
    match task::Physics::selected() {
        Ok(physics) => engine_of(physics),
        Err(e) => format!("{} (invalid physics: {e})", mujoco::engine_version()),
    }
}

/// [`engine`] for an explicit physics.
pub fn engine_of(physics: task::Physics) -> String {
    format!("{} ({physics})", mujoco::engine_version())
}

/// The `--version` text of the binaries: package version and [`engine`],
/// e.g. `0.1.0, MuJoCo 4.1.0 (implicitfast-gravcomp)`.
pub fn version_line() -> &'static str {
    static LINE: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LINE.get_or_init(|| format!("{}, {}", env!("CARGO_PKG_VERSION"), engine()))
}
