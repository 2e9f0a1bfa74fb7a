//! The prior's 15-D observation of a Push-T state.
//!
//! | range | content |
//! |---|---|
//! | 0..2   | block position relative to the target, in the target's frame |
//! | 2..4   | cos and sin of the block's yaw relative to the target's |
//! | 4..6   | pusher position relative to the block, in the block's frame |
//! | 6..9   | block velocity: x, y (world) and yaw rate |
//! | 9..11  | pusher velocity (world) |
//! | 11..13 | last action |
//! | 13..15 | block position (world): how far the table's edges are |

use super::PushTModel;
use crate::mujoco::Data;

/// Length of the observation vector.
pub const OBS_DIM: usize = 15;
/// Name of this layout, stored with policy weights.
pub const OBS_LAYOUT: &str = "pusht-15";

/// `v` rotated by `-yaw`: a world vector in a frame of that yaw.
fn into_frame(v: [f64; 2], yaw: f64) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

/// Writes the observation of the state in `d` with last action `last` into `out`.
pub fn observe(pm: &PushTModel, d: &Data, last: &[f64], out: &mut [f32]) {
    assert_eq!(out.len(), OBS_DIM);
    let b = pm.block_pose(d);
    let t = pm.target_pose(d);
    let p = pm.pusher_pos(d);
    let rel = into_frame([b[0] - t[0], b[1] - t[1]], t[2]);
    let yaw = b[2] - t[2];
    let pusher = into_frame([p[0] - b[0], p[1] - b[1]], b[2]);
    let v = d.qvel();
    let bd = &pm.block_dof;
    let pd = [pm.pusher_dof(0), pm.pusher_dof(1)];
    let values = [
        rel[0],
        rel[1],
        yaw.cos(),
        yaw.sin(),
        pusher[0],
        pusher[1],
        v[bd[0]],
        v[bd[1]],
        v[bd[2]],
        v[pd[0]],
        v[pd[1]],
        last[0],
        last[1],
        b[0],
        b[1],
    ];
    for (o, x) in out.iter_mut().zip(values) {
        *o = x as f32;
    }
}
