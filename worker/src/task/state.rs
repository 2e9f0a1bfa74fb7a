//! The full simulation state x as one flat `f64` vector, so that any rollout can
//! start exactly from the plant's x0 and the state can cross process boundaries.
//! Every task that keeps its state in `mjData` (and its last action) can use it.
//!
//! Layout: `[time, qpos (nq), qvel (nv), act (na), ctrl (nu), qacc_warmstart (nv),
//! mocap_pos (3 nmocap), mocap_quat (4 nmocap), last_action (action_dim)]`.
//! Targets shown as mocap bodies are part of the state. `qacc_warmstart` is included
//! because MuJoCo's solver starts from it: without it a restored state would not
//! reproduce a direct simulation bit for bit.

use crate::mujoco::{Data, Model};

/// Length of the flat state of `model` with actions of `action_dim` values.
pub fn state_len(m: &Model, action_dim: usize) -> usize {
    1 + m.nq() + 2 * m.nv() + m.na() + m.nu() + 7 * m.nmocap() + action_dim
}

/// Copies the state of `d` (with the task's last action) into `out`.
pub fn capture(m: &Model, d: &Data, last_action: &[f64], out: &mut [f64]) {
    assert_eq!(out.len(), state_len(m, last_action.len()), "state buffer has the wrong length");
    out[0] = d.time();
    let mut k = 1;
    for src in [d.qpos(), d.qvel(), d.act(), d.ctrl(), d.qacc_warmstart(), d.mocap_pos(), d.mocap_quat()] {
        out[k..k + src.len()].copy_from_slice(src);
        k += src.len();
    }
    out[k..].copy_from_slice(last_action);
}

/// Restores `x` into `d`, clears applied forces and warnings, and writes the last
/// action into `last`. Derived quantities (body poses, ...) are stale until the next
/// `kinematics`/step.
pub fn restore(m: &Model, d: &mut Data, x: &[f64], last: &mut [f64]) {
    assert_eq!(x.len(), state_len(m, last.len()), "state vector has the wrong length for this model");
    d.set_time(x[0]);
    let mut k = 1;
    macro_rules! take {
        ($dst:expr) => {{
            let dst = $dst;
            let n = dst.len();
            dst.copy_from_slice(&x[k..k + n]);
            k += n;
        }};
    }
    take!(d.qpos_mut());
    take!(d.qvel_mut());
    take!(d.act_mut());
    take!(d.ctrl_mut());
    take!(d.qacc_warmstart_mut());
    take!(d.mocap_pos_mut());
    take!(d.mocap_quat_mut());
    d.qfrc_applied_mut().fill(0.0);
    d.xfrc_applied_mut().fill(0.0);
    d.clear_warnings();
    last.copy_from_slice(&x[k..k + last.len()]);
}
