//! Seeded initial and target poses of Push-T episodes.

use rand::Rng;

use super::params::TABLE;
use crate::task::plant::{EpisodeInit, TargetSampling};

/// How far the pusher starts behind the block (m), on the line from the target
/// through the block's centre.
pub const PUSHER_BEHIND_M: f64 = 0.15;

/// Draws one episode: `Standard` puts the target at the table's centre, yaw 0 (the
/// fixed goal of the Diffusion Policy benchmark), and the block 5 to 12 cm from it in
/// a uniform direction, turned by U(-60, 60) degrees. `NearBoundary` draws the target
/// along a uniformly chosen edge of its workspace, from `inside` metres inside to
/// `outside` metres outside it, yaw 0, and the block as before around the centre.
pub fn sample_episode<R: Rng>(rng: &mut R, mode: &TargetSampling) -> EpisodeInit {
    let r = rng.random_range(0.05..0.12);
    let dir = rng.random_range(0.0..std::f64::consts::TAU);
    let yaw = rng.random_range(-60f64..60.0).to_radians();
    let target = match *mode {
        TargetSampling::Standard => [0.0, 0.0, 0.0],
        TargetSampling::NearBoundary { workspace: w, inside, outside } => {
            let off = rng.random_range(-inside..=outside);
            let along: f64 = rng.random_range(0.2..0.8);
            let (x, y) = match rng.random_range(0..4u32) {
                0 => (w.x_max + off, w.y_min + along * (w.y_max - w.y_min)),
                1 => (w.x_min - off, w.y_min + along * (w.y_max - w.y_min)),
                2 => (w.x_min + along * (w.x_max - w.x_min), w.y_max + off),
                _ => (w.x_min + along * (w.x_max - w.x_min), w.y_min - off),
            };
            [x, y, 0.0]
        }
    };
    let (cx, cy) = match mode {
        TargetSampling::Standard => (target[0], target[1]),
        TargetSampling::NearBoundary { .. } => (0.0, 0.0),
    };
    EpisodeInit { object: [cx + r * dir.cos(), cy + r * dir.sin(), target[2] + yaw], target }
}

/// Where the pusher starts: [`PUSHER_BEHIND_M`] behind the block, away from the target
/// (straight below it when the block sits on the target), kept on the table.
pub fn pusher_start(init: &EpisodeInit) -> [f64; 2] {
    let (dx, dy) = (init.object[0] - init.target[0], init.object[1] - init.target[1]);
    let n = (dx * dx + dy * dy).sqrt();
    let (ux, uy) = if n < 1e-9 { (0.0, -1.0) } else { (dx / n, dy / n) };
    let margin = 0.01;
    [
        (init.object[0] + PUSHER_BEHIND_M * ux).clamp(TABLE.x_min + margin, TABLE.x_max - margin),
        (init.object[1] + PUSHER_BEHIND_M * uy).clamp(TABLE.y_min + margin, TABLE.y_max - margin),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn standard_episodes_start_5_to_12_cm_off_the_central_target_within_60_degrees() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..2000 {
            let e = sample_episode(&mut rng, &TargetSampling::Standard);
            assert_eq!(e.target, [0.0, 0.0, 0.0]);
            let r = e.object[0].hypot(e.object[1]);
            assert!((0.05..0.12).contains(&r), "{e:?}");
            assert!(e.object[2].abs() < 60f64.to_radians(), "{e:?}");
            let p = pusher_start(&e);
            let gap = (p[0] - e.object[0]).hypot(p[1] - e.object[1]);
            // clear of the block (its farthest corner is 8.5 cm out, the pusher's radius 1.5 cm)
            assert!(gap > 0.1 || p.iter().any(|v| v.abs() > 0.23), "{e:?} {p:?}");
        }
    }
}
