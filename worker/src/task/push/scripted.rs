//! A scripted task-space pusher: a PD law on the gripper position mapped to joint
//! torques through the site Jacobian (tau = J^T F plus a weak posture term).
//! It is not a planner: tests use it to check that pushes move objects, and
//! benchmarks use it to reach realistic pushing states.

use super::control::{ACTION_SCALE, GEAR};
use super::sim::PushSim;
use super::ACTION_DIM;
use super::HOME_QPOS;

/// Gains of the scripted pusher.
#[derive(Clone, Copy, Debug)]
pub struct PusherGains {
    /// Position gain (N/m).
    pub kp: f64,
    /// Velocity gain (N s/m).
    pub kd: f64,
    /// Posture gain toward the home pose (N m/rad) and joint damping (N m s/rad).
    pub k_posture: f64,
    pub d_posture: f64,
}

impl Default for PusherGains {
    fn default() -> Self {
        PusherGains { kp: 400.0, kd: 40.0, k_posture: 2.0, d_posture: 1.0 }
    }
}

/// The normalised action that drives the gripper toward `p_des`.
pub fn action_toward(sim: &mut PushSim, p_des: [f64; 3], g: &PusherGains) -> [f64; ACTION_DIM] {
    let pm = sim.pm.clone();
    let nv = pm.model.nv();
    // A push scene has 13 dofs (7 arm + 6 free object): a stack buffer, no allocation per step.
    const MAX_NV: usize = 32;
    assert!(nv <= MAX_NV, "scripted pusher supports up to {MAX_NV} dofs, the scene has {nv}");
    let mut jac_buf = [0.0; 3 * MAX_NV];
    let jac = &mut jac_buf[..3 * nv];
    sim.data.jac_site(&pm.model, pm.grip_site, jac);
    let s = pm.grip_site;
    let p = &sim.data.site_xpos()[3 * s..3 * s + 3];
    let qvel = sim.data.qvel();
    let qpos = sim.data.qpos();
    let mut v = [0.0; 3];
    for r in 0..3 {
        v[r] = pm.arm_dof.iter().map(|&dof| jac[r * nv + dof] * qvel[dof]).sum();
    }
    let f: [f64; 3] = std::array::from_fn(|r| g.kp * (p_des[r] - p[r]) - g.kd * v[r]);
    let mut a = [0.0; ACTION_DIM];
    for i in 0..ACTION_DIM {
        let dof = pm.arm_dof[i];
        let tau = (0..3).map(|r| jac[r * nv + dof] * f[r]).sum::<f64>()
            + g.k_posture * (HOME_QPOS[i] - qpos[pm.arm_qpos[i]])
            - g.d_posture * qvel[dof];
        a[i] = (tau / (ACTION_SCALE * GEAR[i])).clamp(-1.0, 1.0);
    }
    a
}

/// A realistic pushing state: the scripted pusher has brought the gripper behind
/// the object and pushed it for about a second along +x. Used by benchmarks.
pub fn pushing_state(pm: std::sync::Arc<super::PushModel>) -> Vec<f64> {
    let mut sim = PushSim::new(pm);
    sim.reset(&super::sampling::EpisodeInit { object: [0.58, 0.0, 0.3], target: [0.68, 0.05, 0.5] });
    let g = PusherGains::default();
    for i in 0..150 {
        let p_des = if i < 60 { [0.45, 0.0, 0.2] } else { [0.45 + 0.003 * (i - 60) as f64, 0.0, 0.04] };
        let a = action_toward(&mut sim, p_des, &g);
        sim.step(&a);
    }
    sim.state()
}
