//! One simulated push: the planner's plant and the building block of the PPO environment.

use std::sync::Arc;

use super::control::{clip_action, control_step};
use super::cost::PoseState;
use super::observation::{observe, OBS_DIM};
use super::sampling::{yaw_quat, EpisodeInit};
use super::ACTION_DIM;
use super::{state, PushModel, HOME_QPOS};
use crate::mujoco::Data;

/// A push simulation: a shared model, its own `mjData`, and the last applied action.
pub struct PushSim {
    pub pm: Arc<PushModel>,
    pub data: Data,
    pub last_action: [f64; ACTION_DIM],
    diverged: bool,
}

impl PushSim {
    pub fn new(pm: Arc<PushModel>) -> PushSim {
        let data = Data::new(&pm.model);
        PushSim { pm, data, last_action: [0.0; ACTION_DIM], diverged: false }
    }

    /// Resets to the home arm pose at rest, the object at `init.object` (resting on
    /// the floor) and the target ghost at `init.target`.
    pub fn reset(&mut self, init: &EpisodeInit) {
        let pm = &*self.pm;
        let d = &mut self.data;
        d.reset(&pm.model);
        for (&adr, &q) in pm.arm_qpos.iter().zip(&HOME_QPOS) {
            d.qpos_mut()[adr] = q;
        }
        let o = pm.object_qpos;
        let q = yaw_quat(init.object[2]);
        let qpos = d.qpos_mut();
        qpos[o] = init.object[0];
        qpos[o + 1] = init.object[1];
        qpos[o + 2] = pm.object_rest_z;
        qpos[o + 3..o + 7].copy_from_slice(&q);
        let t = pm.target_mocap;
        d.mocap_pos_mut()[3 * t..3 * t + 3].copy_from_slice(&[
            init.target[0],
            init.target[1],
            pm.object_rest_z,
        ]);
        d.mocap_quat_mut()[4 * t..4 * t + 4].copy_from_slice(&yaw_quat(init.target[2]));
        d.forward(&pm.model);
        self.last_action = [0.0; ACTION_DIM];
        self.diverged = false;
    }

    /// Applies `action` (clipped to [-1, 1]) for one control step (0.02 s).
    /// Returns `false` if the simulation diverged.
    pub fn step(&mut self, action: &[f64; ACTION_DIM]) -> bool {
        let mut a = *action;
        clip_action(&mut a);
        let ok = control_step(&self.pm, &mut self.data, &a);
        self.data.kinematics(&self.pm.model);
        self.last_action = a;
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

    /// The flat state x (see [`state`]).
    pub fn state(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.pm.state_len()];
        state::capture(&self.pm.model, &self.data, &self.last_action, &mut x);
        x
    }

    /// Restores a flat state and recomputes body poses.
    pub fn restore(&mut self, x: &[f64]) {
        self.last_action = state::restore(&self.pm.model, &mut self.data, x);
        self.data.kinematics(&self.pm.model);
        self.diverged = false;
    }

    /// Object, gripper and target poses.
    /// Whether the robot touches the object: a contact between one of the object's
    /// geoms and a geom of another body than the object and the world (the table).
    pub fn robot_touches_object(&self) -> bool {
        let body = self.pm.model.geom_bodyid();
        let (object, world) = (self.pm.object_body, 0);
        self.data.contact_geoms().any(|(g1, g2)| {
            let (b1, b2) = (body[g1] as usize, body[g2] as usize);
            (b1 == object && b2 != object && b2 != world) || (b2 == object && b1 != object && b1 != world)
        })
    }

    pub fn poses(&self) -> PoseState {
        PoseState::read(&self.pm, &self.data)
    }

    /// The policy observation of the current state.
    pub fn observe(&self, out: &mut [f32; OBS_DIM]) {
        observe(&self.pm, &self.data, &self.last_action, out);
    }
}
