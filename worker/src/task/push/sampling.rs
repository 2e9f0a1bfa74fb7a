//! Seeded initial object poses and target poses (MuJoCo Playground's
//! `PandaRobotiqPushCube` ranges), plus the near-boundary targets of the
//! constraint experiment (Section IV-F).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::params::Workspace;
pub use crate::task::plant::{yaw_quat, EpisodeInit, TargetSampling};

/// Nominal object centre of the task (m).
pub const CENTRE: [f64; 2] = [0.56784, -0.0254];

/// Where near-boundary targets lie across an edge of the workspace (m): from `inside_m`
/// inside to `outside_m` outside it, uniformly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundaryBand {
    pub inside_m: f64,
    pub outside_m: f64,
}

impl BoundaryBand {
    /// The band of the near-boundary constraint suite (Fig. 7): 5 cm inside to 2 cm outside.
    pub const NEAR: BoundaryBand = BoundaryBand { inside_m: 0.05, outside_m: 0.02 };

    /// Checks that both widths are finite, non-negative and not both zero.
    pub fn check(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.inside_m) || !ok(self.outside_m) || self.inside_m + self.outside_m <= 0.0 {
            return Err(format!(
                "boundary band inside_m = {}, outside_m = {}: both must be finite and >= 0, not both 0",
                self.inside_m, self.outside_m
            ));
        }
        Ok(())
    }

    /// Near-boundary target sampling of `workspace` with this band.
    pub fn sampling(&self, workspace: Workspace) -> TargetSampling {
        TargetSampling::NearBoundary { workspace, inside: self.inside_m, outside: self.outside_m }
    }
}

/// Draws one episode's initial and target poses. `Standard` targets (MuJoCo
/// Playground): x +-0.02, y +-0.05 around the centre.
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Signed distance (m) of a point outside the box's nearest edge (negative: inside).
    fn outside_by(w: &Workspace, x: f64, y: f64) -> f64 {
        let d = [x - w.x_max, w.x_min - x, y - w.y_max, w.y_min - y];
        d.into_iter().fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn near_boundary_targets_fill_their_band_across_the_far_and_side_edges() {
        let w = Workspace { x_min: 0.35, x_max: 0.70, y_min: -0.25, y_max: 0.25 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for band in [BoundaryBand::NEAR, BoundaryBand { inside_m: 0.05, outside_m: 0.12 }] {
            let mode = band.sampling(w);
            let targets: Vec<[f64; 3]> = (0..4000).map(|_| sample_episode(&mut rng, &mode).target).collect();
            let d: Vec<f64> = targets.iter().map(|t| outside_by(&w, t[0], t[1])).collect();
            assert!(
                d.iter().all(|&v| v >= -band.inside_m - 1e-12 && v <= band.outside_m + 1e-12),
                "{band:?}"
            );
            // uniform across the band: the share outside is outside / (inside + outside)
            let share = d.iter().filter(|&&v| v > 0.0).count() as f64 / d.len() as f64;
            let want = band.outside_m / (band.inside_m + band.outside_m);
            assert!((share - want).abs() < 0.03, "{band:?}: {share} outside, expected {want}");
            // and the near edge (x_min, under the robot) is never used
            assert!(targets.iter().all(|t| t[0] >= w.x_min + 0.2 * (w.x_max - w.x_min) - 1e-12));
        }
        assert!(BoundaryBand { inside_m: -0.01, outside_m: 0.1 }.check().is_err());
        assert!(BoundaryBand { inside_m: 0.0, outside_m: 0.0 }.check().is_err());
        assert!(BoundaryBand { inside_m: 0.0, outside_m: f64::NAN }.check().is_err());
        assert!(BoundaryBand::NEAR.check().is_ok());
    }
}
