//! The poses a closed-loop manipulation episode is scored, logged and drawn by: the
//! object's, the target's and the effector's (the gripper, the pusher), with the
//! position and orientation errors every task's success test and log use.

/// The task-relevant part of a state: object pose, effector position, target pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseState {
    /// Object position (world, m).
    pub obj_pos: [f64; 3],
    /// Object orientation, unit quaternion w x y z.
    pub obj_quat: [f64; 4],
    /// The effector's position (the push task's gripper pinch point).
    pub grip_pos: [f64; 3],
    pub target_pos: [f64; 3],
    pub target_quat: [f64; 4],
}

/// `q` scaled to unit length; the identity for a zero quaternion.
pub fn normalized(q: [f64; 4]) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// Planar (xy) distance between object and target (m): the position error.
pub fn position_error(p: &PoseState) -> f64 {
    let dx = p.obj_pos[0] - p.target_pos[0];
    let dy = p.obj_pos[1] - p.target_pos[1];
    (dx * dx + dy * dy).sqrt()
}

/// Orientation error (rad) between two unit quaternions:
/// e = 2 asin(min(|vec(q_a * conj(q_b))|, 1)), in [0, pi].
pub fn orientation_error(q_a: &[f64; 4], q_b: &[f64; 4]) -> f64 {
    // vector part of q_a * conj(q_b)
    let (aw, ax, ay, az) = (q_a[0], q_a[1], q_a[2], q_a[3]);
    let (bw, bx, by, bz) = (q_b[0], -q_b[1], -q_b[2], -q_b[3]);
    let x = aw * bx + ax * bw + ay * bz - az * by;
    let y = aw * by - ax * bz + ay * bw + az * bx;
    let z = aw * bz + ax * by - ay * bx + az * bw;
    2.0 * (x * x + y * y + z * z).sqrt().min(1.0).asin()
}

/// Success tolerances: the position error (m) and the orientation error (deg) must
/// both be strictly below them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub pos_m: f64,
    pub ori_deg: f64,
}

impl Tolerance {
    /// Whether the poses are within the tolerances (both strictly below).
    pub fn met_by(&self, p: &PoseState) -> bool {
        position_error(p) < self.pos_m
            && orientation_error(&p.obj_quat, &p.target_quat).to_degrees() < self.ori_deg
    }
}
