//! Planar Push-T (the benchmark of hydrax's `pusht` example and of the Diffusion
//! Policy papers): a T-shaped block on a table, pushed to a target pose by a
//! cylindrical pusher actuated in x-y. Scene: `assets/pusht/pusht.xml`.
//!
//! * [`PushTModel`]: the compiled scene and its indices; the [`Task`] and [`PlantTask`];
//! * [`params`]: the `[cost]` weights and workspace, the domain parameters;
//! * [`cost`]: the stage cost, the table-edge constraint, the success tolerance;
//! * [`observation`]: the prior's 17-D observation;
//! * [`expert`]: a scripted pusher (behaviour cloning of the prior);
//! * [`sampling`]: seeded initial and target poses.
//!
//! Actions: two normalised pusher velocity targets, a in [-1, 1]^2 -> v = 0.25 a m/s
//! (the scene's velocity servos). Control period 0.02 s: 4 physics steps of 5 ms.

pub mod cost;
pub mod expert;
pub mod observation;
pub mod params;
pub mod sampling;
#[cfg(test)]
mod tests;

use crate::assets::{assets_dir, ObjectSpec};
use crate::mujoco::{Data, MjError, Model, ObjType, SceneEdits};
use crate::task::plant::{yaw_quat, EpisodeInit, PlantTask, TargetSampling, Workspace};
use crate::task::pose::{PoseState, Tolerance};
use crate::task::{state, CostTerms, DomainParamSpec, Physics, Task};
use params::{DomainScales, PushTParams};
use pgcem_protocol::{DomainParams, TaskParams};

/// Length of an action: the pusher's x and y velocity targets, normalised.
pub const ACTION_DIM: usize = 2;
/// Physics steps per control step.
pub const SUBSTEPS: usize = 4;
/// Control period (s).
pub const CONTROL_DT: f64 = 0.02;
/// Pusher speed (m/s) of a normalised action of 1.
pub const MAX_SPEED: f64 = 0.25;

/// The compiled Push-T scene and the indices the task reads or writes.
pub struct PushTModel {
    pub model: Model,
    /// The domain parameters this model was built with.
    pub params: DomainScales,
    pub physics: Physics,
    /// qpos addresses of the block's x, y, yaw joints, and their dof addresses.
    pub block_qpos: [usize; 3],
    pub block_dof: [usize; 3],
    /// The block's body and geoms.
    pub block_body: usize,
    pub block_geoms: Vec<usize>,
    /// qpos and dof addresses of the pusher's x, y joints, and its body.
    pub pusher_qpos: [usize; 2],
    pub pusher_dofs: [usize; 2],
    pub pusher_body: usize,
    /// The pusher body's x, y in the scene file: its world position at qpos = 0.
    pub pusher_origin: [f64; 2],
    /// The height of the block's frame above the table.
    pub block_z: f64,
    /// Mocap index of the target ghost.
    pub target_mocap: usize,
}

/// The only object of the task: the T block of its own scene.
const OBJECT: ObjectSpec = ObjectSpec::TBlock;

impl PushTModel {
    /// Loads `assets/pusht/pusht.xml` with `physics` (MuJoCo 4's default compiles it
    /// with `implicitfast`; nothing of it needs gravity compensation).
    pub fn load_with(physics: Physics) -> Result<PushTModel, MjError> {
        let edits = SceneEdits { implicitfast: physics == Physics::ImplicitGravcomp, gravcomp_bodies: &[] };
        let model = Model::from_xml_with(assets_dir().join("pusht").join("pusht.xml"), &edits)?;
        Self::from_model(model, physics)
    }

    /// Indexes a compiled Push-T scene.
    pub fn from_model(model: Model, physics: Physics) -> Result<PushTModel, MjError> {
        if model.is_implicitfast() != (physics == Physics::ImplicitGravcomp) {
            return Err(MjError::Model(format!("physics {physics}: the scene's integrator does not match")));
        }
        if model.uncaptured_state_len() != 0 || model.nu() != ACTION_DIM {
            return Err(MjError::Model(format!(
                "a Push-T scene has {ACTION_DIM} actuators and no state beyond qpos, qvel, act, ctrl and mocap \
                 (found {} actuators, {} further state values)",
                model.nu(),
                model.uncaptured_state_len()
            )));
        }
        let joint = |name: &str| -> Result<(usize, usize), MjError> {
            let j = model.id(ObjType::Joint, name)?;
            Ok((model.jnt_qposadr()[j] as usize, model.jnt_dofadr()[j] as usize))
        };
        let (bx, by, byaw) = (joint("block_x")?, joint("block_y")?, joint("block_yaw")?);
        let (px, py) = (joint("pusher_x")?, joint("pusher_y")?);
        let block_body = model.id(ObjType::Body, "block")?;
        let pusher_body = model.id(ObjType::Body, "pusher")?;
        let block_geoms: Vec<usize> =
            (0..model.ngeom()).filter(|&g| model.geom_bodyid()[g] as usize == block_body).collect();
        let target = model.id(ObjType::Body, "target")?;
        let target_mocap = model.body_mocapid()[target];
        if target_mocap < 0 {
            return Err(MjError::Model("body 'target' must be a mocap body".into()));
        }
        let pos = model.body_pos();
        Ok(PushTModel {
            params: DomainScales::NOMINAL,
            physics,
            block_qpos: [bx.0, by.0, byaw.0],
            block_dof: [bx.1, by.1, byaw.1],
            block_body,
            block_geoms,
            pusher_qpos: [px.0, py.0],
            pusher_dofs: [px.1, py.1],
            pusher_body,
            pusher_origin: [pos[3 * pusher_body], pos[3 * pusher_body + 1]],
            block_z: pos[3 * block_body + 2],
            target_mocap: target_mocap as usize,
            model,
        })
    }

    /// A copy of this (nominal) scene in the physics domain `scales`: the block's mass
    /// and inertia scaled by `mass_scale`; the table's friction on the block (its
    /// joints' friction loss and damping) and the block's sliding friction against the
    /// pusher scaled by `friction_scale`.
    pub fn with_scales(&self, scales: &DomainScales) -> Result<PushTModel, MjError> {
        scales.check()?;
        let mut m = self.model.try_clone()?;
        let b = self.block_body;
        m.body_mass_mut()[b] *= scales.mass_scale;
        for k in 0..3 {
            m.body_inertia_mut()[3 * b + k] *= scales.mass_scale;
        }
        for &dof in &self.block_dof {
            m.dof_frictionloss_mut()[dof] *= scales.friction_scale;
            m.dof_damping_mut()[dof] *= scales.friction_scale;
        }
        for &g in &self.block_geoms {
            m.geom_friction_mut()[3 * g] *= scales.friction_scale;
        }
        m.set_const();
        Ok(PushTModel { model: m, params: *scales, block_geoms: self.block_geoms.clone(), ..*self })
    }

    /// Planar block pose [x, y, yaw] of the state in `d`.
    pub fn block_pose(&self, d: &Data) -> [f64; 3] {
        let q = d.qpos();
        [q[self.block_qpos[0]], q[self.block_qpos[1]], q[self.block_qpos[2]]]
    }

    /// The dof address of the pusher's joint `axis` (0: x, 1: y).
    pub fn pusher_dof(&self, axis: usize) -> usize {
        self.pusher_dofs[axis]
    }

    /// Planar pusher position of the state in `d`.
    pub fn pusher_pos(&self, d: &Data) -> [f64; 2] {
        let q = d.qpos();
        [self.pusher_origin[0] + q[self.pusher_qpos[0]], self.pusher_origin[1] + q[self.pusher_qpos[1]]]
    }

    /// Planar target pose [x, y, yaw] of the state in `d`.
    pub fn target_pose(&self, d: &Data) -> [f64; 3] {
        let t = self.target_mocap;
        let p = &d.mocap_pos()[3 * t..3 * t + 3];
        let q = &d.mocap_quat()[4 * t..4 * t + 4];
        [p[0], p[1], 2.0 * q[3].atan2(q[0])]
    }
}

impl Task for PushTModel {
    const NAME: &'static str = "pusht";
    const PARAMS_VERSION: u32 = params::PARAMS_VERSION;
    const PARAM_NAMES: &'static [&'static str] = &params::PARAM_NAMES;
    const DOMAIN_PARAMS: &'static [DomainParamSpec] = &params::DOMAIN_PARAMS;
    type Params = PushTParams;

    fn decode_params(block: &TaskParams) -> Result<PushTParams, String> {
        PushTParams::decode(block)
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn domain(&self) -> DomainParams {
        self.params.encode()
    }

    fn with_domain(&self, theta: &DomainParams) -> Result<PushTModel, MjError> {
        let scales = DomainScales::decode(theta).map_err(|e| MjError::Model(e.to_string()))?;
        self.with_scales(&scales)
    }

    fn action_dim(&self) -> usize {
        ACTION_DIM
    }

    fn obs_dim(&self) -> usize {
        observation::OBS_DIM
    }

    fn state_len(&self) -> usize {
        state::state_len(&self.model, ACTION_DIM)
    }

    fn restore(&self, d: &mut Data, x: &[f64], last: &mut [f64]) {
        state::restore(&self.model, d, x, last);
    }

    fn control_step_after_step1(&self, d: &mut Data, u: &[f64]) -> bool {
        for (c, &a) in d.ctrl_mut().iter_mut().zip(u) {
            *c = MAX_SPEED * a.clamp(-1.0, 1.0);
        }
        for sub in 0..SUBSTEPS {
            if sub > 0 {
                d.step1(&self.model);
            }
            d.step2(&self.model);
            if d.diverged() {
                return false;
            }
        }
        d.qvel().iter().all(|v| v.is_finite() && v.abs() < 1e3)
    }

    fn running(&self, d: &Data, p: &PushTParams) -> CostTerms {
        cost::terms(self, d, p, 1.0)
    }

    fn terminal(&self, d: &Data, p: &PushTParams) -> CostTerms {
        cost::terms(self, d, p, p.terminal_weight)
    }

    fn observe(&self, d: &Data, last: &[f64], out: &mut [f32]) {
        observation::observe(self, d, last, out);
    }
}

impl PlantTask for PushTModel {
    const CONTROL_DT: f64 = CONTROL_DT;
    const ACTION_DIM: usize = ACTION_DIM;
    const OBS_DIM: usize = observation::OBS_DIM;
    const OBS_LAYOUT: &'static str = observation::OBS_LAYOUT;
    const TOLERANCE: Tolerance = cost::TOLERANCE;
    const COST_WEIGHTS: &'static [(&'static str, f64)] = &params::COST_WEIGHTS;
    const WORKSPACE: Workspace = params::TABLE;
    const DEFAULT_OBJECT: ObjectSpec = OBJECT;

    fn task_params(weights: &[f64], workspace: &Workspace) -> TaskParams {
        PushTParams::from_weights(weights, workspace).encode()
    }

    fn load(object: &ObjectSpec) -> Result<PushTModel, MjError> {
        if *object != OBJECT {
            return Err(MjError::Model(format!(
                "the pusht task pushes its T block (--object tblock), not {}",
                object.label()
            )));
        }
        PushTModel::load_with(Physics::selected()?)
    }

    fn object(&self) -> &ObjectSpec {
        &OBJECT
    }

    fn sample_episode<R: rand::Rng>(rng: &mut R, mode: &TargetSampling) -> EpisodeInit {
        sampling::sample_episode(rng, mode)
    }

    /// The block at `init.object`, the target ghost at `init.target`, the pusher
    /// 15 cm behind the block on the line from the target through it, all at rest.
    fn reset(&self, d: &mut Data, init: &EpisodeInit) {
        d.reset(&self.model);
        let q = d.qpos_mut();
        for k in 0..3 {
            q[self.block_qpos[k]] = init.object[k];
        }
        let start = sampling::pusher_start(init);
        q[self.pusher_qpos[0]] = start[0] - self.pusher_origin[0];
        q[self.pusher_qpos[1]] = start[1] - self.pusher_origin[1];
        let t = self.target_mocap;
        d.mocap_pos_mut()[3 * t..3 * t + 2].copy_from_slice(&init.target[..2]);
        d.mocap_quat_mut()[4 * t..4 * t + 4].copy_from_slice(&yaw_quat(init.target[2]));
        d.forward(&self.model);
    }

    fn capture(&self, d: &Data, last: &[f64], out: &mut [f64]) {
        state::capture(&self.model, d, last, out);
    }

    fn control_step(&self, d: &mut Data, u: &[f64]) -> bool {
        d.step1(&self.model);
        self.control_step_after_step1(d, u)
    }

    fn poses(&self, d: &Data) -> PoseState {
        let b = self.block_pose(d);
        let t = self.target_pose(d);
        let p = self.pusher_pos(d);
        PoseState {
            obj_pos: [b[0], b[1], self.block_z],
            obj_quat: yaw_quat(b[2]),
            grip_pos: [p[0], p[1], self.block_z],
            target_pos: [t[0], t[1], self.block_z],
            target_quat: yaw_quat(t[2]),
        }
    }

    fn object_body(&self) -> usize {
        self.block_body
    }

    fn physics(&self) -> Physics {
        self.physics
    }

    /// `assets/policy/pusht_bc.safetensors` (`docs/prior.md`).
    fn default_prior() -> Option<std::path::PathBuf> {
        Some(assets_dir().join("policy").join("pusht_bc.safetensors"))
    }

    /// The scripted pusher of [`expert`] with its default gains.
    fn expert(&self) -> Option<Box<dyn crate::task::plant::Expert<Self>>> {
        Some(Box::new(expert::PushTExpert(expert::ExpertConfig::default())))
    }
}
