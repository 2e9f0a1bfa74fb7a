//! The push task's cost terms: Eq. (19) stage cost, the terminal cost, the Eq. (20)
//! workspace constraint, and the paper's success test. (The KL term of Eq. (12) is the
//! algorithm's: [`crate::rollout::kl_penalty`].)

use super::params::{CostParams, Workspace};
use super::PushModel;
use crate::mujoco::Data;
use crate::task::pose::{normalized, Tolerance};
pub use crate::task::pose::{orientation_error, position_error, PoseState};

/// Success thresholds of the paper (Section IV-B).
pub const SUCCESS_POS_M: f64 = 0.05;
pub const SUCCESS_ORI_DEG: f64 = 15.0;
/// Both, as the success test of the closed loop.
pub const TOLERANCE: Tolerance = Tolerance { pos_m: SUCCESS_POS_M, ori_deg: SUCCESS_ORI_DEG };

impl PoseState {
    /// Reads the push scene's poses from `d` (body poses must be current): the
    /// effector is the gripper's pinch point.
    pub fn read(pm: &PushModel, d: &Data) -> PoseState {
        let s = pm.grip_site;
        let t = pm.target_mocap;
        let q = d.qpos();
        let o = pm.object_qpos;
        PoseState {
            // The free joint's qpos is the object frame's exact pose (no kinematics lag).
            obj_pos: [q[o], q[o + 1], q[o + 2]],
            obj_quat: normalized([q[o + 3], q[o + 4], q[o + 5], q[o + 6]]),
            grip_pos: [d.site_xpos()[3 * s], d.site_xpos()[3 * s + 1], d.site_xpos()[3 * s + 2]],
            target_pos: [d.mocap_pos()[3 * t], d.mocap_pos()[3 * t + 1], d.mocap_pos()[3 * t + 2]],
            target_quat: normalized([
                d.mocap_quat()[4 * t],
                d.mocap_quat()[4 * t + 1],
                d.mocap_quat()[4 * t + 2],
                d.mocap_quat()[4 * t + 3],
            ]),
        }
    }
}

/// The approach point p_app: `offset` metres behind the object along the push
/// direction, p_app = p_obj + offset * unit(p_obj - p_tar) (in the plane, at the
/// object's height). This is MuJoCo Playground's gripper-to-box reward target.
/// When the object sits on the target the direction is undefined and p_app = p_obj.
pub fn approach_point(p: &PoseState, offset: f64) -> [f64; 3] {
    let dx = p.obj_pos[0] - p.target_pos[0];
    let dy = p.obj_pos[1] - p.target_pos[1];
    let n = (dx * dx + dy * dy).sqrt();
    if n < 1e-9 {
        return p.obj_pos;
    }
    [p.obj_pos[0] + offset * dx / n, p.obj_pos[1] + offset * dy / n, p.obj_pos[2]]
}

/// Eq. (19): l(x) = w_p |p_obj - p_tar|^2 + w_g |p_grip - p_app|^2 + w_theta e_theta^2,
/// with planar object/target positions, the 3-D gripper position and e_theta in radians.
/// (The task's stage cost has no control term; the control enters through Eq. (12).)
pub fn stage_cost(p: &PoseState, c: &CostParams) -> f64 {
    let e_pos = position_error(p);
    let app = approach_point(p, c.approach_offset);
    let g2 = (0..3).map(|k| (p.grip_pos[k] - app[k]).powi(2)).sum::<f64>();
    let e_ori = orientation_error(&p.obj_quat, &p.target_quat);
    c.w_pos * e_pos * e_pos + c.w_grip * g2 + c.w_ori * e_ori * e_ori
}

/// Terminal cost phi(x_T) of Eq. (2): the paper leaves it unspecified; pgcem uses
/// `terminal_weight` times the Eq. (19) stage cost at the last state (0 disables it).
pub fn terminal_cost(p: &PoseState, c: &CostParams) -> f64 {
    c.terminal_weight * stage_cost(p, c)
}

/// Eq. (20): c(x) = 1 if the object centre lies outside the workspace box in x or y, else 0.
/// Points exactly on a bound are inside.
pub fn constraint(p: &PoseState, w: &Workspace) -> f64 {
    let (x, y) = (p.obj_pos[0], p.obj_pos[1]);
    if x > w.x_max || x < w.x_min || y > w.y_max || y < w.y_min {
        1.0
    } else {
        0.0
    }
}

/// The paper's success test: position error < 0.05 m and orientation error < 15 deg.
pub fn is_success(p: &PoseState) -> bool {
    TOLERANCE.met_by(p)
}
