//! Push-T's cost terms and success test.
//!
//! l(x) = w_pos |p_b - p_t|^2 + w_ori e_theta^2 + w_prox max(0, |p_p - p_b| - r)^2
//!        + w_ctrl |u|^2,
//! with the block's planar position p_b and orientation error e_theta (rad) against the
//! target, the pusher's position p_p, the proximity radius r and the normalised action
//! u last applied (the velocity targets over [`super::MAX_SPEED`]); phi(x_T) is
//! `terminal_weight` times l(x_T). The constraint c(x) = 1 when the block's centre is
//! off the table, else 0. (The KL term of Eq. (12) is the algorithm's.)

use super::params::PushTParams;
use super::{PushTModel, MAX_SPEED};
use crate::mujoco::Data;
use crate::task::pose::{orientation_error, position_error, Tolerance};
use crate::task::CostTerms;
use crate::task::plant::PlantTask;

/// Success: the block within 2 cm and 10 degrees of its target.
pub const TOLERANCE: Tolerance = Tolerance { pos_m: 0.02, ori_deg: 10.0 };

/// `weight` l(x) and c(x) of the state in `d` (see the module documentation).
pub fn terms(pm: &PushTModel, d: &Data, p: &PushTParams, weight: f64) -> CostTerms {
    let poses = pm.poses(d);
    let e_pos = position_error(&poses);
    let e_ori = orientation_error(&poses.obj_quat, &poses.target_quat);
    let gap = ((poses.grip_pos[0] - poses.obj_pos[0]).powi(2) + (poses.grip_pos[1] - poses.obj_pos[1]).powi(2))
        .sqrt();
    let far = (gap - p.prox_radius).max(0.0);
    let u2: f64 = d.ctrl().iter().map(|c| (c / MAX_SPEED).powi(2)).sum();
    let cost = p.w_pos * e_pos * e_pos + p.w_ori * e_ori * e_ori + p.w_prox * far * far + p.w_ctrl * u2;
    let (x, y) = (poses.obj_pos[0], poses.obj_pos[1]);
    let t = &p.table;
    let off = x > t.x_max || x < t.x_min || y > t.y_max || y < t.y_min;
    CostTerms { cost: weight * cost, violation: if off { 1.0 } else { 0.0 } }
}
