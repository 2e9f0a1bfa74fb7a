//! The Franka push task of the paper: one module used by the worker's rollouts, the
//! planner's plant simulation and the PPO environment alike.
//!
//! * [`PushModel`]: a compiled scene plus the indices the task needs; the [`Task`];
//! * [`params`]: the cost weights and workspace, the domain parameters, their wire form;
//! * [`control`]: normalised action -> joint torque, gravity compensation, one control step;
//! * [`observation`]: the policy's 48-D observation;
//! * [`cost`]: Eq. (19) stage cost, terminal cost, Eq. (20) constraint, success test;
//! * [`domain`]: theta_d applied to a copy of the model;
//! * [`sampling`]: seeded initial and target poses;
//! * [`sim`]: a single simulated push (the plant; [`crate::task::plant::Sim`] of this task);
//! * [`expert`], [`scripted`]: scripted pushers (behaviour cloning, tests).

pub mod control;
pub mod cost;
pub mod domain;
pub mod expert;
pub mod observation;
pub mod params;
pub mod sampling;
pub mod scripted;
pub mod sim;

use std::path::{Path, PathBuf};

use crate::assets::{builtin_scene, ObjectSpec};
use crate::mujoco::{Data, MjError, Model, ObjType, SceneEdits};
use crate::task::plant::{yaw_quat, EpisodeInit, PlantTask, TargetSampling, Workspace};
use crate::task::pose::{PoseState, Tolerance};
use crate::task::{state, CostTerms, DomainParamSpec, Physics, Task};
use params::{CostParams, DomainScales};
use pgcem_protocol::{DomainParams, TaskParams};

/// Dimension of the arm action: one normalised torque command per Panda joint.
pub const ACTION_DIM: usize = 7;

/// Physics steps per control step: the policy and the planner act at 50 Hz on a 200 Hz simulation.
pub const SUBSTEPS: usize = 4;
/// Control period (s).
pub const CONTROL_DT: f64 = 0.02;
/// The Panda's home joint configuration (MuJoCo Playground).
pub const HOME_QPOS: [f64; ACTION_DIM] =
    [-0.182772, 0.146282, 0.172246, -2.24238, -0.0788546, 2.45127, 0.0160022];

/// A compiled push scene and the indices of everything the task reads or writes.
pub struct PushModel {
    pub model: Model,
    /// The object the scene was built with.
    pub object: ObjectSpec,
    /// The domain parameters this model was built with (nominal for a loaded scene).
    pub params: DomainScales,
    /// Integrator and gravity compensation the scene was compiled for.
    pub physics: Physics,
    /// qpos / dof addresses of the seven arm joints.
    pub arm_qpos: [usize; ACTION_DIM],
    pub arm_dof: [usize; ACTION_DIM],
    /// The object's body, its free joint's qpos and dof address, and its geoms.
    pub object_body: usize,
    pub object_qpos: usize,
    pub object_dof: usize,
    pub object_geoms: Vec<usize>,
    /// Resting height of the object's frame above the floor (its z in the scene file).
    pub object_rest_z: f64,
    /// The gripper's pinch-point site.
    pub grip_site: usize,
    /// Mocap index of the target ghost.
    pub target_mocap: usize,
}

impl PushModel {
    /// Loads the scene for `object` with the selected physics ([`Physics::selected`]).
    pub fn load(object: &ObjectSpec) -> Result<PushModel, MjError> {
        Self::load_with(object, Physics::selected()?)
    }

    /// Loads the scene for `object`: the shipped scene for the three built-in objects,
    /// or the base scene plus a user MJCF file with exactly one free body.
    pub fn load_with(object: &ObjectSpec, physics: Physics) -> Result<PushModel, MjError> {
        let edits = physics.scene_edits();
        match (builtin_scene(object), object) {
            (Some(path), _) if !path.is_file() => Err(MjError::Model(format!(
                "the shipped scene {} does not exist: set PGCEM_HOME to the folder that holds pgcem's \
                 assets/ (or PGCEM_ASSETS to assets/ itself)",
                path.display()
            ))),
            (Some(path), _) => Self::from_model(Model::from_xml_with(path, &edits)?, object.clone(), physics),
            (None, ObjectSpec::Path(p)) => {
                let model = load_user_object(p, &edits)?;
                // A user's file that compiles but does not fit the task: say which file.
                Self::from_model(model, object.clone(), physics).map_err(|e| MjError::BadObjectFile {
                    path: p.clone(),
                    problem: format!("does not fit the task: {e}"),
                })
            }
            (None, _) => unreachable!("every built-in object has a scene"),
        }
    }

    /// Indexes a compiled push scene built for `physics`.
    pub fn from_model(model: Model, object: ObjectSpec, physics: Physics) -> Result<PushModel, MjError> {
        physics.check(&model)?;
        if model.uncaptured_state_len() != 0 {
            return Err(MjError::Model(format!(
                "the scene has {} state values (history, plugins, equality activation or user data) \
                 that the task's flat state does not capture",
                model.uncaptured_state_len()
            )));
        }
        let mut arm_qpos = [0; ACTION_DIM];
        let mut arm_dof = [0; ACTION_DIM];
        for i in 0..ACTION_DIM {
            let j = model.id(ObjType::Joint, &format!("joint{}", i + 1))?;
            arm_qpos[i] = model.jnt_qposadr()[j] as usize;
            arm_dof[i] = model.jnt_dofadr()[j] as usize;
        }
        if model.nu() != ACTION_DIM {
            return Err(MjError::Model(format!(
                "push scene must have {ACTION_DIM} actuators, found {}",
                model.nu()
            )));
        }
        let free: Vec<usize> = (0..model.njnt()).filter(|&j| model.is_free_joint(j)).collect();
        if free.len() != 1 {
            return Err(MjError::Model(format!(
                "the object file must contain exactly one body with a free joint; the scene has {}",
                free.len()
            )));
        }
        let object_joint = free[0];
        let object_body = (0..model.nbody())
            .find(|&b| model.body_jntnum()[b] > 0 && model.body_jntadr()[b] as usize == object_joint)
            .ok_or_else(|| MjError::Model("free joint without a body".into()))?;
        let object_geoms: Vec<usize> =
            (0..model.ngeom()).filter(|&g| model.geom_bodyid()[g] as usize == object_body).collect();
        if object_geoms.is_empty() {
            return Err(MjError::Model("the object body has no geoms to collide with".into()));
        }
        let object_qpos = model.jnt_qposadr()[object_joint] as usize;
        let object_dof = model.jnt_dofadr()[object_joint] as usize;
        // SAFETY: qpos0 holds nq values in the buffer of the live `model`, borrowed only here.
        let qpos0 = unsafe { std::slice::from_raw_parts(model.raw().qpos0, model.nq()) };
        let object_rest_z = qpos0[object_qpos + 2];
        let grip_site = model.id(ObjType::Site, "grip")?;
        let target_body = model.id(ObjType::Body, "target")?;
        let target_mocap = model.body_mocapid()[target_body];
        if target_mocap < 0 {
            return Err(MjError::Model("body 'target' must be a mocap body".into()));
        }
        Ok(PushModel {
            model,
            object,
            params: DomainScales::NOMINAL,
            physics,
            arm_qpos,
            arm_dof,
            object_body,
            object_qpos,
            object_dof,
            object_geoms,
            object_rest_z,
            grip_site,
            target_mocap: target_mocap as usize,
        })
    }

    /// A copy of this (nominal) scene in the physics domain `params` (Section III-D):
    /// object mass and inertia and object friction scaled relative to this model.
    pub fn with_domain(&self, params: &DomainScales) -> Result<PushModel, MjError> {
        let model = domain::apply(&self.model, self.object_body, &self.object_geoms, params)?;
        Ok(PushModel {
            model,
            object: self.object.clone(),
            params: *params,
            physics: self.physics,
            arm_qpos: self.arm_qpos,
            arm_dof: self.arm_dof,
            object_body: self.object_body,
            object_qpos: self.object_qpos,
            object_dof: self.object_dof,
            object_geoms: self.object_geoms.clone(),
            object_rest_z: self.object_rest_z,
            grip_site: self.grip_site,
            target_mocap: self.target_mocap,
        })
    }

    /// Length of the flat state vector x (see [`state`]).
    pub fn state_len(&self) -> usize {
        state::state_len(&self.model, ACTION_DIM)
    }
}

impl Task for PushModel {
    const NAME: &'static str = "push";
    const PARAMS_VERSION: u32 = params::PARAMS_VERSION;
    const PARAM_NAMES: &'static [&'static str] = &params::PARAM_NAMES;
    const DOMAIN_PARAMS: &'static [DomainParamSpec] = &params::DOMAIN_PARAMS;
    type Params = CostParams;

    fn decode_params(block: &TaskParams) -> Result<CostParams, String> {
        CostParams::decode(block).map_err(|e| e.to_string())
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn domain(&self) -> DomainParams {
        self.params.encode()
    }

    fn with_domain(&self, theta: &DomainParams) -> Result<PushModel, MjError> {
        let scales = DomainScales::decode(theta).map_err(|e| MjError::Model(e.to_string()))?;
        PushModel::with_domain(self, &scales)
    }

    fn action_dim(&self) -> usize {
        ACTION_DIM
    }

    fn obs_dim(&self) -> usize {
        observation::OBS_DIM
    }

    fn state_len(&self) -> usize {
        PushModel::state_len(self)
    }

    fn restore(&self, d: &mut Data, x: &[f64], last: &mut [f64]) {
        state::restore(&self.model, d, x, last);
    }

    fn control_step_after_step1(&self, d: &mut Data, u: &[f64]) -> bool {
        let u: &[f64; ACTION_DIM] = u.try_into().expect("a push action has 7 values");
        control::control_step_after_step1(self, d, u)
    }

    fn running(&self, d: &Data, p: &CostParams) -> CostTerms {
        let poses = cost::PoseState::read(self, d);
        CostTerms { cost: cost::stage_cost(&poses, p), violation: cost::constraint(&poses, &p.workspace) }
    }

    fn terminal(&self, d: &Data, p: &CostParams) -> CostTerms {
        let poses = cost::PoseState::read(self, d);
        CostTerms { cost: cost::terminal_cost(&poses, p), violation: cost::constraint(&poses, &p.workspace) }
    }

    fn observe(&self, d: &Data, last: &[f64], out: &mut [f32]) {
        let last: &[f64; ACTION_DIM] = last.try_into().expect("a push action has 7 values");
        observation::observe(self, d, last, out);
    }
}

impl PlantTask for PushModel {
    const CONTROL_DT: f64 = CONTROL_DT;
    const ACTION_DIM: usize = ACTION_DIM;
    const OBS_DIM: usize = observation::OBS_DIM;
    const OBS_LAYOUT: &'static str = observation::OBS_LAYOUT;
    const TOLERANCE: Tolerance = cost::TOLERANCE;
    const COST_WEIGHTS: &'static [(&'static str, f64)] =
        &[("w_pos", 10.0), ("w_grip", 5.0), ("w_ori", 1.0), ("terminal_weight", 1.0), ("approach_offset", 0.1)];
    const WORKSPACE: Workspace = Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 };

    fn task_params(weights: &[f64], workspace: &Workspace) -> TaskParams {
        let [w_pos, w_grip, w_ori, terminal_weight, approach_offset] =
            weights.try_into().expect("the push task's five [cost] weights");
        CostParams { w_pos, w_grip, w_ori, terminal_weight, approach_offset, workspace: *workspace }.encode()
    }

    const DEFAULT_OBJECT: ObjectSpec = ObjectSpec::Prism;

    fn load(object: &ObjectSpec) -> Result<PushModel, MjError> {
        PushModel::load(object)
    }

    fn object(&self) -> &ObjectSpec {
        &self.object
    }

    fn sample_episode<R: rand::Rng>(rng: &mut R, mode: &TargetSampling) -> EpisodeInit {
        sampling::sample_episode(rng, mode)
    }

    /// The home arm pose at rest, the object at `init.object` (resting on the floor)
    /// and the target ghost at `init.target`.
    fn reset(&self, d: &mut Data, init: &EpisodeInit) {
        d.reset(&self.model);
        for (&adr, &q) in self.arm_qpos.iter().zip(&HOME_QPOS) {
            d.qpos_mut()[adr] = q;
        }
        let o = self.object_qpos;
        let q = yaw_quat(init.object[2]);
        let qpos = d.qpos_mut();
        qpos[o] = init.object[0];
        qpos[o + 1] = init.object[1];
        qpos[o + 2] = self.object_rest_z;
        qpos[o + 3..o + 7].copy_from_slice(&q);
        let t = self.target_mocap;
        d.mocap_pos_mut()[3 * t..3 * t + 3].copy_from_slice(&[init.target[0], init.target[1], self.object_rest_z]);
        d.mocap_quat_mut()[4 * t..4 * t + 4].copy_from_slice(&yaw_quat(init.target[2]));
        d.forward(&self.model);
    }

    fn capture(&self, d: &Data, last: &[f64], out: &mut [f64]) {
        state::capture(&self.model, d, last, out);
    }

    fn control_step(&self, d: &mut Data, u: &[f64]) -> bool {
        let u: &[f64; ACTION_DIM] = u.try_into().expect("a push action has 7 values");
        control::control_step(self, d, u)
    }

    fn poses(&self, d: &Data) -> PoseState {
        PoseState::read(self, d)
    }

    fn object_body(&self) -> usize {
        self.object_body
    }

    fn physics(&self) -> Physics {
        self.physics
    }

    /// `assets/policy/push_prism.safetensors`.
    fn default_prior() -> Option<PathBuf> {
        Some(crate::assets::default_policy_path())
    }

    /// The phase-based push expert with the settings of this object.
    fn expert(&self) -> Option<Box<dyn crate::task::plant::Expert<Self>>> {
        Some(Box::new(expert::PushExpert::new(expert::ExpertConfig::for_object(&self.object))))
    }
}

/// Builds a scene around a user object file: MuJoCo 2.2.2 resolves `<include>`
/// only relative to the main file, so the base scene and a copy of the object are
/// placed in a private temporary folder and loaded from there.
fn load_user_object(path: &Path, edits: &SceneEdits) -> Result<Model, MjError> {
    check_object_file(path)?;
    let dir = tempdir_for_scene()?;
    let base = crate::assets::assets_dir().join("push_base.xml");
    let copy = |from: &Path, to: &str| {
        std::fs::copy(from, dir.join(to))
            .map_err(|e| MjError::Model(format!("cannot copy {}: {e}", from.display())))
    };
    copy(&base, "push_base.xml")?;
    copy(path, "object.xml")?;
    let scene = dir.join("scene.xml");
    std::fs::write(
        &scene,
        "<mujoco model=\"franka_push_user\">\n  <include file=\"push_base.xml\"/>\n  <include file=\"object.xml\"/>\n</mujoco>\n",
    )
    .map_err(|e| MjError::Model(format!("cannot write {}: {e}", scene.display())))?;
    let loaded = Model::from_xml_with(&scene, edits);
    let _ = std::fs::remove_dir_all(&dir);
    loaded.map_err(|e| match e {
        MjError::Load { message, .. } => user_object_error(path, &message),
        other => other,
    })
}

/// Refuses what cannot be an MJCF file before MuJoCo sees it: a missing path, a
/// folder, an empty file.
fn check_object_file(path: &Path) -> Result<(), MjError> {
    let bad = |problem: &str| MjError::BadObjectFile { path: path.to_path_buf(), problem: problem.into() };
    let meta = std::fs::metadata(path).map_err(|_| MjError::MissingFile { path: path.to_path_buf() })?;
    if meta.is_dir() {
        return Err(bad("is a directory, not an MJCF file (or use prism, cube, tblock)"));
    }
    let text = std::fs::read(path).map_err(|e| bad(&format!("cannot be read: {e}")))?;
    if text.iter().all(u8::is_ascii_whitespace) {
        return Err(bad("is empty"));
    }
    Ok(())
}

/// MuJoCo's error for a user object loaded through the internal scene, on one
/// line and about the user's file: a parse error of the included file becomes
/// "is not valid XML (...)"; other messages are joined into one line.
fn user_object_error(path: &Path, message: &str) -> MjError {
    let field = |key: &str| message.split_whitespace().find_map(|w| w.strip_prefix(key)).map(str::to_owned);
    if message.contains("Include error") {
        let what = field("Error=").unwrap_or_else(|| "parse error".into());
        let line = message.split("Line number=").nth(1).and_then(|s| s.split_whitespace().next());
        let at = line.map(|l| format!(" at line {l}")).unwrap_or_default();
        return MjError::BadObjectFile {
            path: path.to_path_buf(),
            problem: format!("is not valid XML (MuJoCo: {what}{at})"),
        };
    }
    let one_line = message.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ");
    MjError::Load { path: path.to_path_buf(), message: one_line }
}

fn tempdir_for_scene() -> Result<PathBuf, MjError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "pgcem-scene-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir)
        .map_err(|e| MjError::Model(format!("cannot create {}: {e}", dir.display())))?;
    Ok(dir)
}
