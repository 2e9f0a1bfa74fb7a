//! Seeded initial object poses and target poses (MuJoCo Playground's
//! `PandaRobotiqPushCube` ranges), plus the near-boundary targets of the
//! constraint experiment (Section IV-F).

use rand::Rng;
use serde::{Deserialize, Serialize};

use pgcem_protocol::Workspace;

/// Nominal object centre of the task (m).
pub const CENTRE: [f64; 2] = [0.56784, -0.0254];

/// Planar object and target poses of one episode: [x, y, yaw].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInit {
    pub object: [f64; 3],
    pub target: [f64; 3],
}

/// How targets are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum TargetSampling {
    /// Playground: x +-0.02, y +-0.05 around the centre; yaw = initial yaw + U[0, 45 deg].
    #[default]
    Standard,
    /// Targets near or slightly outside one edge of `workspace` (Fig. 7): a side is
    /// chosen uniformly, the target lies along it, between `inside` metres inside
    /// and `outside` metres outside the edge.
    NearBoundary { workspace: Workspace, inside: f64, outside: f64 },
}

/// Quaternion (w x y z) of a rotation by `yaw` about the world z axis.
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(0.5 * yaw).cos(), 0.0, 0.0, (0.5 * yaw).sin()]
}

/// Draws one episode's initial and target poses.
///
/// Initial object: x = 0.568 + U(-0.06, 0.06) clipped to [0.4, 0.65], y = -0.025 +
/// U(-0.15, 0.15) clipped to [-0.2, 0.2], yaw ~ U[0, 2 pi). Target orientation: the
/// initial orientation rotated by U[0, 45 deg] about z.
pub fn sample_episode<R: Rng>(rng: &mut R, mode: &TargetSampling) -> EpisodeInit {
    let x = (CENTRE[0] + rng.random_range(-0.06..0.06)).clamp(0.4, 0.65);
    let y = (CENTRE[1] + rng.random_range(-0.15..0.15)).clamp(-0.2, 0.2);
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let target_yaw = yaw + rng.random_range(0.0..45f64.to_radians());
    let (tx, ty) = match *mode {
        TargetSampling::Standard => {
            (CENTRE[0] + rng.random_range(-0.02..0.02), CENTRE[1] + rng.random_range(-0.05..0.05))
        }
        TargetSampling::NearBoundary { workspace: w, inside, outside } => {
            let off = rng.random_range(-inside..=outside);
            let along: f64 = rng.random_range(0.2..0.8);
            match rng.random_range(0..3u32) {
                // The far edge and the two side edges (the near edge is under the robot).
                0 => (w.x_max + off, w.y_min + along * (w.y_max - w.y_min)),
                1 => (w.x_min + along * (w.x_max - w.x_min), w.y_max + off),
                _ => (w.x_min + along * (w.x_max - w.x_min), w.y_min - off),
            }
        }
    };
    EpisodeInit { object: [x, y, yaw], target: [tx, ty, target_yaw] }
}
