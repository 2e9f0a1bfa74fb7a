//! The Franka push task as a PPO environment: many [`PushSim`]s stepped in
//! parallel with rayon, randomized initial and target poses from the task's
//! sampler, a reward shaped from the paper's cost terms (Eq. (19)) and MuJoCo
//! Playground's push reward, and Playground's workspace termination with a
//! severe penalty (the paper's baseline: soft constraints).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use pgcem_worker::task::push::cost::{
    approach_point, is_success, orientation_error, position_error, PoseState,
};
use pgcem_worker::task::push::observation::OBS_DIM;
use pgcem_worker::task::push::sampling::{sample_episode, TargetSampling};
use pgcem_worker::task::push::sim::PushSim;
use pgcem_worker::task::push::PushModel;
use pgcem_worker::task::push::ACTION_DIM;

use super::env::{Done, StepOut, VecEnv};

/// The push task's default approach offset (its `[cost] approach_offset`).
pub fn default_approach_offset() -> f64 {
    use pgcem_worker::task::plant::PlantTask;
    <PushModel as PlantTask>::COST_WEIGHTS
        .iter()
        .find(|(name, _)| *name == "approach_offset")
        .map(|&(_, v)| v)
        .expect("the push task has an approach offset")
}

/// Reward shaping and episode settings of the push environment.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct PushRewardConfig {
    /// Control steps per training episode (at 50 Hz).
    pub episode_steps: usize,
    /// Weights of the bounded shaping terms 1 - tanh(k d) of Playground's reward:
    /// gripper to approach point, object to target, orientation.
    pub w_gripper: f32,
    pub w_position: f32,
    pub w_orientation: f32,
    /// Distance scales k (1/m, 1/rad) of those terms.
    pub k_gripper: f32,
    pub k_position: f32,
    pub k_orientation: f32,
    /// Per-step bonus while the paper's success test holds.
    pub success_bonus: f32,
    /// Reward on leaving Playground's termination box (soft constraint).
    pub termination_penalty: f32,
    /// Penalty on the squared action norm.
    pub action_penalty: f32,
}

impl Default for PushRewardConfig {
    fn default() -> Self {
        PushRewardConfig {
            episode_steps: 300,
            w_gripper: 1.0,
            w_position: 2.0,
            w_orientation: 1.0,
            k_gripper: 10.0,
            k_position: 10.0,
            k_orientation: 2.0,
            success_bonus: 2.0,
            termination_penalty: -50.0,
            action_penalty: 0.01,
        }
    }
}

/// Playground's termination: object x outside 0.3..0.75 or y outside -0.5..0.7,
/// gripper above 0.5 m, or the object below the floor.
pub fn terminated(p: &PoseState) -> bool {
    let (x, y, z) = (p.obj_pos[0], p.obj_pos[1], p.obj_pos[2]);
    !(0.3..=0.75).contains(&x) || !(-0.5..=0.7).contains(&y) || p.grip_pos[2] > 0.5 || z < -0.01
}

/// The shaped reward of reaching `p` with action `a`.
pub fn shaped_reward(
    p: &PoseState,
    a: &[f64; ACTION_DIM],
    approach_offset: f64,
    c: &PushRewardConfig,
) -> f32 {
    let app = approach_point(p, approach_offset);
    let dg = ((0..3).map(|k| (p.grip_pos[k] - app[k]).powi(2)).sum::<f64>()).sqrt() as f32;
    let dp = position_error(p) as f32;
    let de = orientation_error(&p.obj_quat, &p.target_quat) as f32;
    let a2 = a.iter().map(|v| v * v).sum::<f64>() as f32;
    c.w_gripper * (1.0 - (c.k_gripper * dg).tanh())
        + c.w_position * (1.0 - (c.k_position * dp).tanh())
        + c.w_orientation * (1.0 - (c.k_orientation * de).tanh())
        + if is_success(p) { c.success_bonus } else { 0.0 }
        - c.action_penalty * a2
}

struct Slot {
    sim: PushSim,
    rng: ChaCha8Rng,
    steps: usize,
}

/// `num_envs` push simulations on one shared model.
pub struct PushVecEnv {
    slots: Vec<Slot>,
    cfg: PushRewardConfig,
    approach_offset: f64,
}

impl PushVecEnv {
    pub fn new(
        pm: Arc<PushModel>,
        num_envs: usize,
        cfg: PushRewardConfig,
        approach_offset: f64,
    ) -> PushVecEnv {
        let slots = (0..num_envs)
            .map(|i| Slot {
                sim: PushSim::new(pm.clone()),
                rng: ChaCha8Rng::seed_from_u64(i as u64),
                steps: 0,
            })
            .collect();
        PushVecEnv { slots, cfg, approach_offset }
    }
}

fn reset_slot(s: &mut Slot, obs: &mut [f32]) {
    let init = sample_episode(&mut s.rng, &TargetSampling::Standard);
    s.sim.reset(&init);
    s.steps = 0;
    let mut o = [0f32; OBS_DIM];
    s.sim.observe(&mut o);
    obs.copy_from_slice(&o);
}

impl VecEnv for PushVecEnv {
    fn num_envs(&self) -> usize {
        self.slots.len()
    }
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }
    fn act_dim(&self) -> usize {
        ACTION_DIM
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.slots.par_iter_mut().zip(obs.par_chunks_mut(OBS_DIM)).enumerate().for_each(|(i, (s, o))| {
            s.rng = ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            reset_slot(s, o);
        });
    }

    fn step(&mut self, actions: &[f32], out: StepOut<'_>) {
        let cfg = &self.cfg;
        let off = self.approach_offset;
        self.slots
            .par_iter_mut()
            .zip(actions.par_chunks(ACTION_DIM))
            .zip(out.obs.par_chunks_mut(OBS_DIM))
            .zip(out.final_obs.par_chunks_mut(OBS_DIM))
            .zip(out.rewards.par_iter_mut())
            .zip(out.done.par_iter_mut())
            .zip(out.success.par_iter_mut())
            .for_each(|((((((s, a), obs), fin), r), done), succ)| {
                let act: [f64; ACTION_DIM] = std::array::from_fn(|k| a[k] as f64);
                let ok = s.sim.step(&act);
                s.steps += 1;
                let p = s.sim.poses();
                let mut reward = if ok { shaped_reward(&p, &act, off, cfg) } else { 0.0 };
                let term = !ok || terminated(&p);
                if term {
                    reward += cfg.termination_penalty;
                }
                *r = reward;
                *done = if term {
                    Done::Terminated
                } else if s.steps >= cfg.episode_steps {
                    Done::Truncated
                } else {
                    Done::Running
                };
                let mut o = [0f32; OBS_DIM];
                s.sim.observe(&mut o);
                if done.is_done() {
                    *succ = ok && is_success(&p);
                    fin.copy_from_slice(&o);
                    reset_slot(s, obs);
                } else {
                    obs.copy_from_slice(&o);
                }
            });
    }
}
