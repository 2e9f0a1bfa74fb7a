//! A plan played on the planner's nominal model, outside the rollout engine: the
//! object path the viewer draws ([`crate::foxglove::SceneDrawer`]), and on the wall
//! clock (`episode/wall_clock.rs`) the open-loop actions a plan hands the plant and the
//! state predicted over the plan's latency.
//!
//! The costs that rank samples come from the rollout engine (`pgcem_worker::rollout`),
//! which is where Eq. (10) is applied to every sample; this is one serial copy of
//! that step for one sequence.

use std::sync::Arc;

use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::{PlantTask, Sim};

/// A private simulation of the planner's nominal model with the prior's buffers.
pub struct NominalPlayer<T: PlantTask> {
    sim: Sim<T>,
    obs: Vec<f32>,
    mu: Vec<f32>,
    inv_var: Vec<f32>,
    u: Vec<f64>,
}

impl<T: PlantTask> NominalPlayer<T> {
    pub fn new(nominal: Arc<T>) -> Self {
        let (obs, a) = (nominal.obs_dim(), nominal.action_dim());
        NominalPlayer {
            sim: Sim::new(nominal),
            obs: vec![0.0; obs],
            mu: vec![0.0; a],
            inv_var: vec![0.0; a],
            u: vec![0.0; a],
        }
    }

    /// Length of one action of the task.
    pub fn action_dim(&self) -> usize {
        self.sim.pm.action_dim()
    }

    /// Restores state `x0`, where [`NominalPlayer::play`] starts.
    pub fn start(&mut self, x0: &[f64]) -> &Sim<T> {
        self.sim.restore(x0);
        &self.sim
    }

    /// Plays the plan `mean` (`T x action_dim`) from the current state: u_t = mu_pi(x_t) +
    /// mean_t for a residual plan with a prior (Eq. (10)), u_t = mean_t otherwise.
    /// After each step, `each` sees the applied action (clipped to [-1, 1]) and the
    /// state reached. Stops early where the simulation diverges; returns the steps made.
    pub fn play(
        &mut self,
        mean: &[f64],
        residual: bool,
        prior: Option<&dyn Prior>,
        mut each: impl FnMut(&[f64], &Sim<T>),
    ) -> usize {
        let a = self.action_dim();
        let mut made = 0;
        for step in mean.chunks_exact(a) {
            match (residual, prior) {
                (true, Some(p)) => {
                    self.sim.observe(&mut self.obs);
                    p.eval_batch(&self.obs, 1, &mut self.mu, &mut self.inv_var);
                }
                _ => self.mu.fill(0.0),
            }
            for ((u, &mu), &du) in self.u.iter_mut().zip(&self.mu).zip(step) {
                *u = mu as f64 + du;
            }
            if !self.sim.step(&self.u) {
                break;
            }
            made += 1;
            each(&self.sim.last_action, &self.sim);
        }
        made
    }

    /// The state reached from `x0` by the raw actions `actions` (`L x action_dim`):
    /// where the plant will be once it has applied what is already committed.
    pub fn predict(&mut self, x0: &[f64], actions: &[f64]) -> Vec<f64> {
        self.start(x0);
        self.play(actions, false, None, |_, _| {});
        self.sim.state()
    }
}
