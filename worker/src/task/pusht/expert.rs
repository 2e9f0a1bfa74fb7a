//! A scripted Push-T pusher: the teacher of the prior's behaviour clone, and a test
//! that the scene can be solved.
//!
//! From the block pose b, the target t and the pusher p, with the direction d from
//! the block to the target and the yaw error e (target minus block, wrapped):
//! * far from the target (more than [`ExpertConfig::pos_tol`]): push through the
//!   block along d, from a contact point shifted sideways by -k e (clamped), so that
//!   the push also turns the block toward the target yaw (a push at a lateral offset
//!   s along d gives the block a yaw torque of sign -s);
//! * at the target but turned: push one end of the bar sideways, the end and the side
//!   chosen by the sign of e;
//! * the pusher reaches its pre-contact point around the block (on a circle clear of
//!   it) when it is not yet behind it.
//!
//! The command is a proportional velocity toward the next way point, in normalised
//! units and clipped to [-1, 1].

use super::{PushTModel, MAX_SPEED};
use crate::mujoco::Data;
use crate::task::plant::Expert;
use crate::task::plant::Sim;

/// [`action`] as the task's [`Expert`].
pub struct PushTExpert(pub ExpertConfig);

impl Expert<PushTModel> for PushTExpert {
    fn action(&mut self, sim: &mut Sim<PushTModel>, out: &mut [f64]) {
        out.copy_from_slice(&action(&sim.pm, &sim.data, &self.0));
    }
}

/// The expert's gains and tolerances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpertConfig {
    /// Position error (m) below which the expert only turns the block.
    pub pos_tol: f64,
    /// Lateral contact offset per radian of yaw error (m / rad), and its bound (m).
    pub yaw_gain: f64,
    pub max_offset: f64,
    /// Proportional gain from way-point distance to speed (1/s).
    pub gain: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig { pos_tol: 0.015, yaw_gain: 0.04, max_offset: 0.04, gain: 8.0 }
    }
}

/// Distance (m) from the block's centre at which pushes start: clear of the T's
/// farthest corner (8.5 cm) plus the pusher's radius, less a little.
const CONTACT_M: f64 = 0.075;
/// Radius (m) of the circle the pusher moves round the block on.
const CIRCLE_M: f64 = 0.13;

fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI
}

/// Distance of the point `c` from the segment `a`-`b`.
fn segment_distance(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let s = if len2 > 0.0 { (((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a[0] + s * dx - c[0]).hypot(a[1] + s * dy - c[1])
}

/// The push to make: its direction and where it starts relative to the block's centre
/// (world frame).
fn push(b: [f64; 3], t: [f64; 3], cfg: &ExpertConfig) -> ([f64; 2], [f64; 2]) {
    let (ex, ey) = (t[0] - b[0], t[1] - b[1]);
    let dist = ex.hypot(ey);
    let yaw_err = wrap(t[2] - b[2]);
    if dist > cfg.pos_tol {
        let dir = [ex / dist, ey / dist];
        let s = (-cfg.yaw_gain * yaw_err).clamp(-cfg.max_offset, cfg.max_offset);
        let perp = [-dir[1], dir[0]];
        return (dir, [-CONTACT_M * dir[0] + s * perp[0], -CONTACT_M * dir[1] + s * perp[1]]);
    }
    // Turn in place: push the bar's +x end (body x = 0.05) across the bar: from below
    // (body y = 0.01) along +y turns the block counter-clockwise, from above (body
    // y = 0.08) along -y clockwise.
    let (at, dir) = if yaw_err > 0.0 { ([0.05, 0.01], [0.0, 1.0]) } else { ([0.05, 0.08], [0.0, -1.0]) };
    let (sy, cy) = b[2].sin_cos();
    let rot = |v: [f64; 2]| [cy * v[0] - sy * v[1], sy * v[0] + cy * v[1]];
    (rot(dir), rot(at))
}

/// The expert's normalised action at the state in `d` (body poses current).
pub fn action(pm: &PushTModel, d: &Data, cfg: &ExpertConfig) -> [f64; 2] {
    let b = pm.block_pose(d);
    let t = pm.target_pose(d);
    let p = pm.pusher_pos(d);
    let (dir, contact) = push(b, t, cfg);
    let start = [b[0] + contact[0], b[1] + contact[1]];
    let pre = [start[0] - 0.03 * dir[0], start[1] - 0.03 * dir[1]];
    let (rx, ry) = (p[0] - start[0], p[1] - start[1]);
    let along = rx * dir[0] + ry * dir[1];
    let lateral = (rx * dir[1] - ry * dir[0]).abs();
    let goal = if (-0.045..0.05).contains(&along) && lateral < 0.015 {
        // On the push line: push through the contact point.
        [start[0] + 0.04 * dir[0], start[1] + 0.04 * dir[1]]
    } else if segment_distance(p, pre, [b[0], b[1]]) > 0.095 {
        pre
    } else {
        // Round the block on a circle toward the pre-contact point.
        let now = (p[1] - b[1]).atan2(p[0] - b[0]);
        let want = (pre[1] - b[1]).atan2(pre[0] - b[0]);
        let a = now + wrap(want - now).clamp(-0.6, 0.6);
        [b[0] + CIRCLE_M * a.cos(), b[1] + CIRCLE_M * a.sin()]
    };
    let v = [cfg.gain * (goal[0] - p[0]) / MAX_SPEED, cfg.gain * (goal[1] - p[1]) / MAX_SPEED];
    [v[0].clamp(-1.0, 1.0), v[1].clamp(-1.0, 1.0)]
}
