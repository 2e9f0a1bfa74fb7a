//! Plain data shared by the pgcem planner and its MuJoCo workers.
//!
//! This crate holds only wire-level types and constants: no MuJoCo, no planner
//! logic. Everything that crosses a process boundary is `#[repr(C)]` and
//! self-contained so it can live in iceoryx2 shared memory unchanged.
//!
//! The crate root only declares the modules and re-exports what the planner and
//! the workers use most; every type and constant is defined in a module, so no
//! module of this crate imports from the root.

pub use batch::{shard_range, Batch, DomainResult};
pub use dims::{MAX_DOMAINS, MAX_DOMAIN_PARAMS, MAX_TASK_PARAMS};
pub use params::{DomainParams, TaskParams};
pub use wire::PROTOCOL_VERSION;

pub mod batch;
pub mod dims;
pub mod frame;
pub mod ipc;
pub mod lifecycle;
pub mod params;
pub mod plant;
pub mod transport;
pub mod wire;
