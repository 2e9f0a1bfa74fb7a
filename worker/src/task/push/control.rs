//! Joint torque control of the seven arm joints (as MuJoCo Playground's
//! `PandaRobotiqPushCube`): a normalised action a in [-1, 1]^7 maps to
//! torque = clip(0.1 * a * gear, -8, 8) N m with gear 150 for joints 1-4 and 20
//! for joints 5-7. The gripper is rigid and closed.
//!
//! With [`Physics::EulerBias`](crate::task::Physics) (MuJoCo 2.2.2 has no `gravcomp`) the
//! environment compensates gravity (and the Coriolis/centrifugal terms) of the arm
//! itself: each physics step is split into `mj_step1`, which computes `qfrc_bias`
//! for the current state, then `qfrc_applied = qfrc_bias` on the arm dofs, then
//! `mj_step2`. With `ImplicitGravcomp` MuJoCo compensates gravity (body `gravcomp`).

use super::ACTION_DIM;
use super::{PushModel, SUBSTEPS};
use crate::mujoco::Data;

/// Actuator gears of Playground's Panda (joints 1-4, then 5-7).
pub const GEAR: [f64; ACTION_DIM] = [150.0, 150.0, 150.0, 150.0, 20.0, 20.0, 20.0];
/// Scale from action to torque before the gear.
pub const ACTION_SCALE: f64 = 0.1;
/// Torque clip (N m).
pub const TORQUE_LIMIT: f64 = 8.0;

/// Joint torques (N m) for a normalised action; the action is first clipped to [-1, 1].
pub fn action_to_torque(action: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
    let mut tau = [0.0; ACTION_DIM];
    for i in 0..ACTION_DIM {
        let a = action[i].clamp(-1.0, 1.0);
        tau[i] = (ACTION_SCALE * a * GEAR[i]).clamp(-TORQUE_LIMIT, TORQUE_LIMIT);
    }
    tau
}

/// One control step: `SUBSTEPS` physics steps with the torques of `action` and
/// the gravity compensation of the scene's physics. Returns `false` if the simulation diverged (MuJoCo
/// flagged a bad qpos/qvel/qacc and reset itself, or the state went non-finite).
pub fn control_step(pm: &PushModel, d: &mut Data, action: &[f64; ACTION_DIM]) -> bool {
    d.ctrl_mut().copy_from_slice(&action_to_torque(action));
    d.step1(&pm.model);
    substeps_after_step1(pm, d)
}

/// [`control_step`] when `mj_step1` has already run at the current state (body poses,
/// bias forces, ...): the rollout engine runs it after each control step for the costs
/// and the observation of the state reached, so the next control step starts here.
/// `mj_step1` does not read `ctrl`, so the bits are [`control_step`]'s (checked in
/// `worker/tests/physics.rs` against the plant, which steps with [`control_step`]).
pub fn control_step_after_step1(pm: &PushModel, d: &mut Data, action: &[f64; ACTION_DIM]) -> bool {
    d.ctrl_mut().copy_from_slice(&action_to_torque(action));
    substeps_after_step1(pm, d)
}

/// The physics steps of a control step, the first one's `mj_step1` already done.
fn substeps_after_step1(pm: &PushModel, d: &mut Data) -> bool {
    let m = &pm.model;
    let manual = pm.physics.manual_compensation();
    for sub in 0..SUBSTEPS {
        if sub > 0 {
            d.step1(m);
        }
        if manual {
            for &dof in &pm.arm_dof {
                let bias = d.qfrc_bias()[dof];
                d.qfrc_applied_mut()[dof] = bias;
            }
        }
        d.step2(m);
        if d.diverged() {
            return false;
        }
    }
    d.qvel().iter().all(|v| v.is_finite() && v.abs() < 1e4)
}
