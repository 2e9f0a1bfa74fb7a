//! The full simulation state x as one flat `f64` vector, so that any rollout can
//! start exactly from the plant's x0 and the state can cross process boundaries.
//!
//! Layout: `[time, qpos (nq), qvel (nv), act (na), ctrl (nu), qacc_warmstart (nv),
//! mocap_pos (3 nmocap), mocap_quat (4 nmocap), last_action (7)]`.
//! The target pose is the target ghost's mocap pose. `qacc_warmstart` is included
//! because MuJoCo's solver starts from it: without it a restored state would not
//! reproduce a direct simulation bit for bit.

use super::ACTION_DIM;
use crate::mujoco::{Data, Model};

/// Length of the flat state of `model`.
pub fn state_len(m: &Model) -> usize {
    1 + m.nq() + 2 * m.nv() + m.na() + m.nu() + 7 * m.nmocap() + ACTION_DIM
}

/// Copies the state of `d` (with the task's last action) into `out`.
pub fn capture(m: &Model, d: &Data, last_action: &[f64; ACTION_DIM], out: &mut [f64]) {
    assert_eq!(out.len(), state_len(m), "state buffer has the wrong length");
    out[0] = d.time();
    let mut k = 1;
    for src in [d.qpos(), d.qvel(), d.act(), d.ctrl(), d.qacc_warmstart(), d.mocap_pos(), d.mocap_quat()] {
        out[k..k + src.len()].copy_from_slice(src);
        k += src.len();
    }
    out[k..].copy_from_slice(last_action);
}

/// Restores `x` into `d`, clears applied forces and warnings, and returns the last action.
/// Derived quantities (body poses, ...) are stale until the next `kinematics`/step.
pub fn restore(m: &Model, d: &mut Data, x: &[f64]) -> [f64; ACTION_DIM] {
    assert_eq!(x.len(), state_len(m), "state vector has the wrong length for this model");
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
    let mut last = [0.0; ACTION_DIM];
    last.copy_from_slice(&x[k..k + ACTION_DIM]);
    last
}
