//! Tasks as a seam (hydrax's `Task`, MuJoCo MPC's task folders): everything the
//! rollouts need to know about one task is the [`Task`] trait; each task lives in
//! its own folder (`push/`: the Franka push of the paper).
//!
//! Generic parts beside the trait:
//! * [`plant`]: `PlantTask`, what the closed loop needs of a task beyond its rollouts,
//!   and `Sim`, the simulated plant built on it;
//! * [`registry`]: the tasks by name (one line per task) and [`crate::with_task`];
//! * [`state`]: the flat state x of a scene (capture and restore of `mjData`);
//! * [`pose`]: object, target and effector poses and their errors;
//! * [`prior`]: a task's prior file, checked against its observation;
//! * [`physics`]: integrator and gravity compensation (Euler + `qfrc_bias`, or MuJoCo 4's
//!   `implicitfast` + `gravcomp`);
//! * [`domain_cache`]: a task's models of several physics domains, built on demand;
//! * [`scales`]: mass and friction scales, the domain parameters of both shipped tasks;
//! * [`scene`]: every geom's shape, colour and pose, for a viewer.

pub mod domain_cache;
pub mod physics;
pub mod plant;
pub mod pose;
pub mod prior;
pub mod registry;
pub mod scales;
pub mod scene;
pub mod state;

// Each registered task's folder (`push/`, ...): the list is in `registry.rs`.
crate::registered_tasks!(modules);

pub use physics::Physics;

use crate::mujoco::{Data, MjError, Model};
use pgcem_protocol::{DomainParams, TaskParams};

/// One domain parameter a task lets online randomization vary (theta_d, Section III-D).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DomainParamSpec {
    /// Its name in configs and logs (`mass_scale`).
    pub name: &'static str,
    /// What it changes, in a few words.
    pub doc: &'static str,
    /// Its value in the nominal model.
    pub nominal: f64,
    /// Its default randomization range U(range[0], range[1]).
    pub range: [f64; 2],
}

/// What one state x_t contributes to a rollout: its cost (l(x_t), or phi(x_T) for the
/// last one) and its constraint value c(x_t) (Eq. 13 sums max(0, c)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostTerms {
    pub cost: f64,
    pub violation: f64,
}

/// A task: its scene compiled in one physics domain, the layout of its flat state,
/// its control step, its costs and constraint, its prior's observation, its success
/// test and the domain parameters that online randomization varies.
///
/// Actions are normalised: every entry in [-1, 1] (the rollout clips mu_pi(x) + du to
/// it), the task maps them to its actuators. The KL term of Eq. (12) is the
/// algorithm's (it lives beside the rollout), not the task's.
///
/// Every method must be a pure function of its arguments (and the model), so that
/// rollouts are bit-identical for any thread count and any split into processes.
pub trait Task: Send + Sync + Sized + 'static {
    /// The task's name in `--task`, configs, the handshake and logs.
    const NAME: &'static str;
    /// Version of the layout of the task-parameter block; bump it when a value
    /// changes meaning.
    const PARAMS_VERSION: u32;
    /// Names of the values of the task-parameter block, in order.
    const PARAM_NAMES: &'static [&'static str];
    /// The domain parameters theta_d, in the order their values travel.
    const DOMAIN_PARAMS: &'static [DomainParamSpec];

    /// The task's parameters (cost weights, workspace, ...) decoded from their block.
    type Params: Copy + Send + Sync + std::fmt::Debug;

    /// The parameters a block carries, or why it is not this task's.
    fn decode_params(block: &TaskParams) -> Result<Self::Params, String>;

    /// The compiled scene of this domain.
    fn model(&self) -> &Model;
    /// The domain parameters this model was built with.
    fn domain(&self) -> DomainParams;
    /// The same scene in the physics domain `theta` (relative to this nominal model).
    fn with_domain(&self, theta: &DomainParams) -> Result<Self, MjError>;

    /// Length of one action.
    fn action_dim(&self) -> usize;
    /// Length of the prior's observation.
    fn obs_dim(&self) -> usize;
    /// Length of the flat state x.
    fn state_len(&self) -> usize;

    /// Restores the flat state `x` into `d` and its last action into `last`
    /// (`action_dim` values). Derived quantities are stale until the next
    /// `mj_step1` or kinematics.
    fn restore(&self, d: &mut Data, x: &[f64], last: &mut [f64]);

    /// One control step with the normalised action `u` when `mj_step1` has already
    /// run at the current state. `false`: the simulation diverged.
    fn control_step_after_step1(&self, d: &mut Data, u: &[f64]) -> bool;

    /// l(x) and c(x) of the state in `d` (body poses current).
    fn running(&self, d: &Data, p: &Self::Params) -> CostTerms;
    /// phi(x_T) and c(x_T) of the last state of a rollout (body poses current).
    fn terminal(&self, d: &Data, p: &Self::Params) -> CostTerms;

    /// The prior's observation of the state in `d` with last action `last`
    /// (body poses current), into `out` (`obs_dim` values).
    fn observe(&self, d: &Data, last: &[f64], out: &mut [f32]);

    /// The task's own description of its parameter layouts, compared in the
    /// handshake: `push params v1 (w_pos, ...); domain (mass_scale, friction_scale)`.
    fn layout() -> String {
        let domain: Vec<&str> = Self::DOMAIN_PARAMS.iter().map(|p| p.name).collect();
        format!(
            "{} params v{} ({}); domain ({})",
            Self::NAME,
            Self::PARAMS_VERSION,
            Self::PARAM_NAMES.join(", "),
            domain.join(", ")
        )
    }

    /// The nominal domain: every declared parameter at its nominal value.
    fn nominal_domain() -> DomainParams {
        let values: Vec<f64> = Self::DOMAIN_PARAMS.iter().map(|p| p.nominal).collect();
        DomainParams::new(&values).expect("a task declares at most MAX_DOMAIN_PARAMS domain parameters")
    }
}
