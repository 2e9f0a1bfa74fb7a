//! What the closed loop needs of a task beyond its rollouts ([`PlantTask`]): the scene
//! it loads, an episode's seeded start, a full control step, the poses it is scored,
//! logged and drawn by, and its success tolerances. [`super::sim::Sim`] is the plant
//! built on it.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::pose::{PoseState, Tolerance};
use super::prior::Expert;
use super::{Physics, Task};
use crate::assets::ObjectSpec;
use crate::mujoco::{Data, MjError};
use pgcem_protocol::TaskParams;

/// Planar object and target poses of one episode: [x, y, yaw].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInit {
    pub object: [f64; 3],
    pub target: [f64; 3],
}

/// Planar workspace box of the object centre (m): the constraint of Eq. (20).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Workspace {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

/// How targets are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum TargetSampling {
    /// The task's own distribution.
    #[default]
    Standard,
    /// Targets near or slightly outside one edge of `workspace` (Fig. 7): a side is
    /// chosen uniformly, the target lies along it, between `inside` metres inside
    /// and `outside` metres outside the edge.
    NearBoundary { workspace: Workspace, inside: f64, outside: f64 },
}

/// Quaternion (w x y z) of a rotation by `yaw` about the world z axis.
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(0.5 * yaw).cos(), 0.0, 0.0, (0.5 * yaw).sin()]
}

/// A task the closed loop can run: a [`Task`] with a plant.
pub trait PlantTask: Task {
    /// Control period (s): one control step.
    const CONTROL_DT: f64;
    /// Length of one action (what [`Task::action_dim`] gives for every scene of the task).
    const ACTION_DIM: usize;
    /// Length of the prior's observation ([`Task::obs_dim`]) and the name of its
    /// layout, stored with policy weights ([`super::prior::load_task_prior`] checks it).
    const OBS_DIM: usize;
    const OBS_LAYOUT: &'static str;
    /// The success test: both errors strictly below these.
    const TOLERANCE: Tolerance;
    /// The task's `[cost]` weights besides the algorithm's KL weight eta: names and
    /// defaults, in the order [`PlantTask::task_params`] takes them.
    const COST_WEIGHTS: &'static [(&'static str, f64)];
    /// The default workspace box of the object centre (`[constraints]`).
    const WORKSPACE: Workspace;

    /// The parameter block every rollout gets: the `[cost]` weights (in
    /// [`PlantTask::COST_WEIGHTS`] order) and the workspace.
    fn task_params(weights: &[f64], workspace: &Workspace) -> TaskParams;

    /// The object `--object` names when it is not given.
    const DEFAULT_OBJECT: ObjectSpec;

    /// Loads the task's scene with the selected physics ([`Physics::selected`]);
    /// `object` picks one of the task's objects where it has several.
    fn load(object: &ObjectSpec) -> Result<Self, MjError>;

    /// The object this scene was loaded for.
    fn object(&self) -> &ObjectSpec;

    /// An episode's initial and target poses, drawn from `rng` alone.
    fn sample_episode<R: Rng>(rng: &mut R, sampling: &TargetSampling) -> EpisodeInit;

    /// Resets `d` to the start of an episode (body poses current afterwards).
    fn reset(&self, d: &mut Data, init: &EpisodeInit);

    /// Writes the flat state x of `d` with last action `last` into `out` (`state_len`
    /// values): what [`Task::restore`] reads back.
    fn capture(&self, d: &Data, last: &[f64], out: &mut [f64]);

    /// One control step with the normalised action `u` (`mj_step1` included).
    fn control_step(&self, d: &mut Data, u: &[f64]) -> bool;

    /// Object, target and effector poses of the state in `d` (body poses current).
    fn poses(&self, d: &Data) -> PoseState;

    /// The manipulated body: its contacts with the effector, its planned path.
    fn object_body(&self) -> usize;

    /// Integrator and gravity compensation the scene was compiled for.
    fn physics(&self) -> Physics;

    /// The task's scripted expert for behaviour cloning (`pgcem bc`), if it has one.
    fn expert(&self) -> Option<Box<dyn Expert<Self>>> {
        None
    }
}
