//! pgcem's planner: the sampling controllers (CEM, Policy-guided CEM), feasibility
//! scoring, risk aggregators and online domain randomization, plus the
//! closed-loop episode runner and the `pgcem` command line.
//!
//! The algorithm modules (`controller`, `scoring`, `risk`, `randomization`,
//! `config`) see physics only through [`backend::RolloutBackend`].

pub mod atomic_write;
pub mod backend;
pub mod cli;
pub mod config;
pub mod controller;
pub mod episode;
pub mod eval;
pub mod mcap_log;
pub mod randomization;
pub mod replay;
pub mod risk;
pub mod scaling;
pub mod scoring;
pub mod summary;
pub mod train;
