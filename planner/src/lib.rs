//! pgcem's MPC library: the sampling controllers (CEM, Policy-guided CEM), feasibility
//! scoring, risk aggregators and online domain randomization, the rollout backends,
//! the closed-loop episode runner and its MCAP log. Training (`pgcem-train`),
//! evaluation (`pgcem-eval`) and the command line (`pgcem-cli`) are crates of their own.
//!
//! The algorithm modules (`controller`, `scoring`, `risk`, `randomization`,
//! `config`) see physics only through [`backend::RolloutBackend`].

pub mod backend;
pub mod condition;
pub mod config;
pub mod controller;
pub mod episode;
pub mod foxglove;
pub mod mcap_log;
pub mod names;
pub mod nominal;
pub mod out_dir;
pub mod provenance;
pub mod randomization;
pub mod replay;
pub mod risk;
pub mod scoring;
pub mod summary;
pub mod task_spec;
pub mod terminal_value;
