//! pgcem's physics side: MuJoCo 2.2.2 bindings, the Franka push scene and task,
//! per-domain models, the parallel rollout engine, the policy prior's inference,
//! and (in `src/bin`) the worker process.

pub mod assets;
pub mod atomic_write;
pub mod bench;
pub mod domain;
pub mod ipc_worker;
pub mod mujoco;
pub mod policy;
pub mod rollout;
pub mod stats;
pub mod task;

pub use pgcem_protocol::{CostParams, DomainParams, Workspace, ACTION_DIM};
