//! Fixed sizes of the protocol: the most physics domains a run may use and the room
//! the wire headers reserve for the task's parameters. (The action and state sizes
//! are the task's: each batch states them.)

/// Largest number of physics domains (D) one run may use.
pub const MAX_DOMAINS: usize = 16;

/// Most domain parameters (theta_d entries) a task may declare.
pub const MAX_DOMAIN_PARAMS: usize = 8;

/// Most task parameters (cost weights, workspace, ...) a task may lay out.
pub const MAX_TASK_PARAMS: usize = 32;
