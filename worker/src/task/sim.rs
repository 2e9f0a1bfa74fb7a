//! One simulated episode of a [`PlantTask`]: the planner's plant, the behaviour-cloning
//! data collector's and the PPO environment's building block.

use std::sync::Arc;

use super::plant::{EpisodeInit, PlantTask};
use super::pose::PoseState;
use crate::mujoco::Data;

/// A simulation: a shared model, its own `mjData`, and the last applied action.
pub struct Sim<T: PlantTask> {
    pub pm: Arc<T>,
    pub data: Data,
    pub last_action: Vec<f64>,
    diverged: bool,
}

/// Clips a normalised action to [-1, 1] in place; NaN becomes 0.
pub fn clip_action(action: &mut [f64]) {
    for a in action.iter_mut() {
        *a = if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) };
    }
}

impl<T: PlantTask> Sim<T> {
    pub fn new(pm: Arc<T>) -> Sim<T> {
        let data = Data::new(pm.model());
        let last_action = vec![0.0; pm.action_dim()];
        Sim { pm, data, last_action, diverged: false }
    }

    /// Resets to the start of the episode `init` ([`PlantTask::reset`]).
    pub fn reset(&mut self, init: &EpisodeInit) {
        self.pm.reset(&mut self.data, init);
        self.last_action.fill(0.0);
        self.diverged = false;
    }

    /// Applies `action` (clipped to [-1, 1]) for one control step.
    /// Returns `false` if the simulation diverged.
    pub fn step(&mut self, action: &[f64]) -> bool {
        assert_eq!(action.len(), self.last_action.len(), "an action of the task's length");
        self.last_action.copy_from_slice(action);
        clip_action(&mut self.last_action);
        let ok = self.pm.control_step(&mut self.data, &self.last_action);
        self.data.kinematics(self.pm.model());
        self.diverged |= !ok;
        ok
    }

    /// True once a step diverged since the last reset.
    pub fn has_diverged(&self) -> bool {
        self.diverged
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// The flat state x.
    pub fn state(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.pm.state_len()];
        self.pm.capture(&self.data, &self.last_action, &mut x);
        x
    }

    /// Restores a flat state and recomputes body poses.
    pub fn restore(&mut self, x: &[f64]) {
        self.pm.restore(&mut self.data, x, &mut self.last_action);
        self.data.kinematics(self.pm.model());
        self.diverged = false;
    }

    /// Whether something touches the object: a contact between one of the object's
    /// geoms and a geom of another body than the object and the world (the table).
    pub fn robot_touches_object(&self) -> bool {
        let body = self.pm.model().geom_bodyid();
        let (object, world) = (self.pm.object_body(), 0);
        self.data.contact_geoms().any(|(g1, g2)| {
            let (b1, b2) = (body[g1] as usize, body[g2] as usize);
            (b1 == object && b2 != object && b2 != world) || (b2 == object && b1 != object && b1 != world)
        })
    }

    /// Object, effector and target poses.
    pub fn poses(&self) -> PoseState {
        self.pm.poses(&self.data)
    }

    /// The prior's observation of the current state (`obs_dim` values).
    pub fn observe(&self, out: &mut [f32]) {
        self.pm.observe(&self.data, &self.last_action, out);
    }
}
