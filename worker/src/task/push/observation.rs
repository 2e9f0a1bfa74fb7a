//! The policy's 48-D observation: MuJoCo Playground's `PandaRobotiqPushCube`
//! layout without its sensor noise and delays.
//!
//! | range | content |
//! |---|---|
//! | 0..3   | target position |
//! | 3..9   | target rotation matrix without its first row |
//! | 9..16  | last action |
//! | 16..23 | arm qpos |
//! | 23..30 | arm qvel |
//! | 30..33 | gripper (pinch site) position |
//! | 33..39 | gripper rotation matrix without its first row |
//! | 39..45 | object rotation matrix without its first row |
//! | 45..48 | object position |
//!
//! Body and site poses must be current (`Data::kinematics` after a restore or step).

use nalgebra::{Quaternion, UnitQuaternion};

use super::PushModel;
use super::ACTION_DIM;
use crate::mujoco::Data;

/// Length of the observation vector.
pub const OBS_DIM: usize = 48;
/// Name of this layout, stored with policy weights.
pub const OBS_LAYOUT: &str = "playground-push-48";

/// Rotation matrix (row-major) of a unit quaternion w x y z. `new_unchecked`: the
/// quaternions given are unit already (the target's mocap quaternion in MuJoCo's data,
/// which [`super::sim::PushSim::reset`] writes from [`super::sampling::yaw_quat`]), and
/// renormalising would only change their last bits.
pub fn quat_to_mat(q: &[f64]) -> [f64; 9] {
    let r = UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix();
    let m = r.matrix();
    std::array::from_fn(|k| m[(k / 3, k % 3)])
}

/// Writes the observation of the current state into `out` (length [`OBS_DIM`]).
pub fn observe(pm: &PushModel, d: &Data, last_action: &[f64; ACTION_DIM], out: &mut [f32]) {
    assert_eq!(out.len(), OBS_DIM);
    let mut k = 0;
    let mut put = |vals: &[f64]| {
        for &v in vals {
            out[k] = v as f32;
            k += 1;
        }
    };
    let t = pm.target_mocap;
    put(&d.mocap_pos()[3 * t..3 * t + 3]);
    put(&quat_to_mat(&d.mocap_quat()[4 * t..4 * t + 4])[3..]);
    put(last_action);
    let qpos = d.qpos();
    let qvel = d.qvel();
    let arm_q: [f64; ACTION_DIM] = std::array::from_fn(|i| qpos[pm.arm_qpos[i]]);
    let arm_v: [f64; ACTION_DIM] = std::array::from_fn(|i| qvel[pm.arm_dof[i]]);
    put(&arm_q);
    put(&arm_v);
    let s = pm.grip_site;
    put(&d.site_xpos()[3 * s..3 * s + 3]);
    put(&d.site_xmat()[9 * s + 3..9 * s + 9]);
    let b = pm.object_body;
    put(&d.xmat()[9 * b + 3..9 * b + 9]);
    put(&d.xpos()[3 * b..3 * b + 3]);
    debug_assert_eq!(k, OBS_DIM);
}
