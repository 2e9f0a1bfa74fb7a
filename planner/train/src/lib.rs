//! Offline training of the RL prior with PPO (Section II-C, Eq. (9)).
//!
//! * [`env`]: the [`VecEnv`] interface (auto-reset, termination vs truncation);
//! * [`ppo`]: [`PpoConfig`] and [`train`], the training loop;
//! * [`loss`]: the PPO loss and its hand-written gradient; [`backprop`] (the MLP's
//!   backward pass), [`gae`], [`adam`],
//!   [`stats`] (running observation statistics): the pieces it uses;
//! * [`checkpoint`]: resumable trainer state; [`curve`]: learning-curve CSV and PNG;
//! * [`point_mass`]: a tiny env for tests and smoke runs; [`push_env`]: the Franka
//!   push task as a [`VecEnv`].
//!
//! The trained policy is written in the format of `pgcem_worker::policy::io` and is
//! loaded by the planner as the prior.

pub mod adam;
pub mod backprop;
pub mod bc;
pub mod bc_loss;
pub mod checkpoint;
pub mod curve;
pub mod env;
pub mod gae;
pub mod loss;
pub mod point_mass;
pub mod ppo;
pub mod ppo_config;
pub mod push_env;
pub mod stats;
pub mod value_fit;

pub use env::{Done, StepOut, VecEnv};
pub use point_mass::PointMass;
pub use ppo::{train, train_until, PpoConfig, TrainReport};
