//! A 2-D point mass that must reach a random goal: the PPO smoke-test environment.
//!
//! Observation `[px, py, vx, vy, gx, gy]`; action: force in [-1, 1]^2 scaled by
//! [`PointMass::FORCE`]; semi-implicit Euler `v += (F - c v) dt`, `p += v dt`;
//! reward `-|p - g|` after the step. Episodes last [`PointMass::EPISODE_STEPS`] steps
//! (truncation). Leaving the arena `|p|_inf > ARENA` terminates with reward
//! `OUT_PENALTY`. An episode succeeds when its final distance is below
//! [`PointMass::SUCCESS_RADIUS`].

use super::env::{Done, StepOut, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, Default)]
struct Body {
    p: [f32; 2],
    v: [f32; 2],
    g: [f32; 2],
    t: u32,
}

/// `num_envs` point masses with one RNG for resets.
#[derive(Debug, Clone)]
pub struct PointMass {
    bodies: Vec<Body>,
    rng: ChaCha8Rng,
}

impl PointMass {
    pub const OBS_DIM: usize = 6;
    pub const ACT_DIM: usize = 2;
    pub const DT: f32 = 0.1;
    pub const FORCE: f32 = 2.0;
    pub const DAMPING: f32 = 0.5;
    pub const EPISODE_STEPS: u32 = 50;
    pub const ARENA: f32 = 2.0;
    pub const OUT_PENALTY: f32 = -20.0;
    pub const SUCCESS_RADIUS: f32 = 0.1;

    pub fn new(num_envs: usize) -> Self {
        Self { bodies: vec![Body::default(); num_envs], rng: ChaCha8Rng::seed_from_u64(0) }
    }

    fn spawn(rng: &mut ChaCha8Rng) -> Body {
        let mut u = || rng.random_range(-1.0f32..1.0);
        Body { p: [u(), u()], v: [0.0, 0.0], g: [u(), u()], t: 0 }
    }

    fn write_obs(b: &Body, out: &mut [f32]) {
        out.copy_from_slice(&[b.p[0], b.p[1], b.v[0], b.v[1], b.g[0], b.g[1]]);
    }

    fn distance(b: &Body) -> f32 {
        ((b.p[0] - b.g[0]).powi(2) + (b.p[1] - b.g[1]).powi(2)).sqrt()
    }
}

impl VecEnv for PointMass {
    fn num_envs(&self) -> usize {
        self.bodies.len()
    }
    fn obs_dim(&self) -> usize {
        Self::OBS_DIM
    }
    fn act_dim(&self) -> usize {
        Self::ACT_DIM
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        for (b, o) in self.bodies.iter_mut().zip(obs.chunks_exact_mut(Self::OBS_DIM)) {
            *b = Self::spawn(&mut self.rng);
            Self::write_obs(b, o);
        }
    }

    fn step(&mut self, actions: &[f32], out: StepOut<'_>) {
        let d = Self::OBS_DIM;
        for (i, b) in self.bodies.iter_mut().enumerate() {
            for k in 0..2 {
                let f = actions[i * 2 + k].clamp(-1.0, 1.0) * Self::FORCE;
                b.v[k] += (f - Self::DAMPING * b.v[k]) * Self::DT;
                b.p[k] += b.v[k] * Self::DT;
            }
            b.t += 1;
            let dist = Self::distance(b);
            let out_of_arena = b.p[0].abs() > Self::ARENA || b.p[1].abs() > Self::ARENA;
            let (reward, done) = if out_of_arena {
                (Self::OUT_PENALTY, Done::Terminated)
            } else if b.t >= Self::EPISODE_STEPS {
                (-dist, Done::Truncated)
            } else {
                (-dist, Done::Running)
            };
            out.rewards[i] = reward;
            out.done[i] = done;
            if done.is_done() {
                out.success[i] = !out_of_arena && dist < Self::SUCCESS_RADIUS;
                Self::write_obs(b, &mut out.final_obs[i * d..(i + 1) * d]);
                *b = Self::spawn(&mut self.rng);
            }
            Self::write_obs(b, &mut out.obs[i * d..(i + 1) * d]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step1(env: &mut PointMass, a: &[f32]) -> (Vec<f32>, Vec<f32>, f32, Done, bool) {
        let n = env.num_envs();
        let (mut obs, mut fin, mut r, mut d, mut s) =
            (vec![0.0; n * 6], vec![0.0; n * 6], vec![0.0; n], vec![Done::Running; n], vec![false; n]);
        env.step(
            a,
            StepOut { obs: &mut obs, final_obs: &mut fin, rewards: &mut r, done: &mut d, success: &mut s },
        );
        (obs, fin, r[0], d[0], s[0])
    }

    #[test]
    fn dynamics_and_reward_match_hand_computation() {
        let mut env = PointMass::new(1);
        env.bodies[0] = Body { p: [0.0, 0.0], v: [1.0, 0.0], g: [0.5, 0.0], t: 0 };
        // v = 1 + (2*0.5 - 0.5*1)*0.1 = 1.05; p = 0.105; reward = -(0.5 - 0.105).
        let (obs, _, r, d, _) = step1(&mut env, &[0.5, 0.0]);
        assert!((obs[2] - 1.05).abs() < 1e-6 && (obs[0] - 0.105).abs() < 1e-6);
        assert!((r + 0.395).abs() < 1e-6);
        assert_eq!(d, Done::Running);
    }

    #[test]
    fn truncates_after_fifty_steps_and_resets() {
        let mut env = PointMass::new(1);
        let mut obs = vec![0.0; 6];
        env.reset(3, &mut obs);
        env.bodies[0].g = env.bodies[0].p; // sit on the goal: success if it stays
        for t in 1..=PointMass::EPISODE_STEPS {
            let (o, fin, _, d, s) = step1(&mut env, &[0.0, 0.0]);
            if t < PointMass::EPISODE_STEPS {
                assert_eq!(d, Done::Running);
            } else {
                assert_eq!(d, Done::Truncated);
                assert!(s, "stayed on the goal, so the episode succeeded");
                assert_eq!(&fin[..2], &fin[4..6], "final obs is the pre-reset state");
                assert_eq!(env.bodies[0].t, 0);
                assert_eq!(&o[2..4], &[0.0, 0.0]);
            }
        }
    }

    #[test]
    fn leaving_the_arena_terminates_with_penalty() {
        let mut env = PointMass::new(1);
        env.bodies[0] = Body { p: [1.99, 0.0], v: [5.0, 0.0], g: [0.0, 0.0], t: 0 };
        let (_, _, r, d, s) = step1(&mut env, &[1.0, 0.0]);
        assert_eq!((r, d, s), (PointMass::OUT_PENALTY, Done::Terminated, false));
    }
}
