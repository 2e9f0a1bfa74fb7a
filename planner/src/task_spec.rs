//! What the planner knows of a task ([`TaskSpec`]): sizes, parameters and domain
//! parameters, below both the configuration that builds it and the controllers and
//! randomization that use it.

use pgcem_protocol::{DomainParams, TaskParams};

/// What the controllers know of the task: the size of its actions, its parameters
/// (they travel with every batch) and its domain parameters theta_d (names,
/// nominal values and the ranges online randomization draws from).
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSpec {
    pub action_dim: usize,
    pub params: TaskParams,
    pub domain: DomainSpec,
}

/// The task's declared domain parameters, in the order their values travel.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainSpec {
    pub names: Vec<&'static str>,
    pub nominal: Vec<f64>,
    /// U(range[0], range[1]) for each parameter.
    pub ranges: Vec<[f64; 2]>,
}

impl DomainSpec {
    /// The nominal domain.
    pub fn nominal(&self) -> DomainParams {
        DomainParams::new(&self.nominal).expect("a task declares at most MAX_DOMAIN_PARAMS domain parameters")
    }
}
