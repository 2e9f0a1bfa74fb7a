//! What the closed loop needs of a task beyond its rollouts ([`PlantTask`]): the scene
//! it loads, an episode's seeded start, a full control step, the poses it is scored,
//! logged and drawn by, its success tolerances and its scripted [`Expert`]; and the
//! simulated plant built on it, [`Sim`] (the planner's plant, the behaviour-cloning
//! data collector's and the PPO environment's building block).

use rand::Rng;
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::pose::{PoseState, Tolerance};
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

    /// The prior file used when none is given (`--policy`), if the task ships one.
    fn default_prior() -> Option<std::path::PathBuf> {
        None
    }

    /// The task's scripted expert for behaviour cloning (`pgcem bc`), if it has one.
    fn expert(&self) -> Option<Box<dyn Expert<Self>>> {
        None
    }
}

/// A scripted expert of task `T`: the teacher `pgcem bc` clones.
pub trait Expert<T: PlantTask>: Send {
    /// The expert's normalised action at the state of `sim` into `out` (`action_dim`
    /// values); it may keep state between calls of one episode.
    fn action(&mut self, sim: &mut Sim<T>, out: &mut [f64]);
}

/// A simulation: a shared model, its own `mjData`, and the last applied action.
pub struct Sim<T: PlantTask> {
    pub pm: Arc<T>,
    pub data: Data,
    pub last_action: Vec<f64>,
    diverged: bool,
}

/// Clips a normalised action to [-1, 1] in place; NaN becomes 0.
pub fn clip_action(action: &mut [f64]) {
    for a in action.iter_mut() {
        *a = if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) };
    }
}

impl<T: PlantTask> Sim<T> {
    pub fn new(pm: Arc<T>) -> Sim<T> {
        let data = Data::new(pm.model());
        let last_action = vec![0.0; pm.action_dim()];
        Sim { pm, data, last_action, diverged: false }
    }

    /// Resets to the start of the episode `init` ([`PlantTask::reset`]).
    pub fn reset(&mut self, init: &EpisodeInit) {
        self.pm.reset(&mut self.data, init);
        self.last_action.fill(0.0);
        self.diverged = false;
    }

    /// Applies `action` (clipped to [-1, 1]) for one control step.
    /// Returns `false` if the simulation diverged.
    pub fn step(&mut self, action: &[f64]) -> bool {
        assert_eq!(action.len(), self.last_action.len(), "an action of the task's length");
        self.last_action.copy_from_slice(action);
        clip_action(&mut self.last_action);
        let ok = self.pm.control_step(&mut self.data, &self.last_action);
        self.data.kinematics(self.pm.model());
        self.diverged |= !ok;
        ok
    }

    /// True once a step diverged since the last reset.
    pub fn has_diverged(&self) -> bool {
        self.diverged
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// The flat state x.
    pub fn state(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.pm.state_len()];
        self.pm.capture(&self.data, &self.last_action, &mut x);
        x
    }

    /// Takes a state measured outside (a plant in another process): time, generalised
    /// positions and velocities, and the action applied last; the rest of the flat
    /// state (targets, the solver's warm start, ...) stays as it is. Recomputes body
    /// poses. Panics on lengths other than the model's (callers check them first).
    pub fn set_measured(&mut self, t_s: f64, qpos: &[f64], qvel: &[f64], last_action: &[f64]) {
        self.data.set_time(t_s);
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.last_action.copy_from_slice(last_action);
        self.data.kinematics(self.pm.model());
    }

    /// Restores a flat state and recomputes body poses.
    pub fn restore(&mut self, x: &[f64]) {
        self.pm.restore(&mut self.data, x, &mut self.last_action);
        self.data.kinematics(self.pm.model());
        self.diverged = false;
    }

    /// Whether something touches the object: a contact between one of the object's
    /// geoms and a geom of another body than the object and the world (the table).
    pub fn robot_touches_object(&self) -> bool {
        let body = self.pm.model().geom_bodyid();
        let (object, world) = (self.pm.object_body(), 0);
        self.data.contact_geoms().any(|(g1, g2)| {
            let (b1, b2) = (body[g1] as usize, body[g2] as usize);
            (b1 == object && b2 != object && b2 != world) || (b2 == object && b1 != object && b1 != world)
        })
    }

    /// Object, effector and target poses.
    pub fn poses(&self) -> PoseState {
        self.pm.poses(&self.data)
    }

    /// The prior's observation of the current state (`obs_dim` values).
    pub fn observe(&self, out: &mut [f32]) {
        self.pm.observe(&self.data, &self.last_action, out);
    }
}
