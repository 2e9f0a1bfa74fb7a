//! Evaluation: suites of episodes (the paper's experiments), a parallel,
//! resumable, shardable runner, the statistics of the tables and the report
//! with its figures.
//!
//! - [`suite`]: suite files, cells, episode seeds, [`suite::EpisodeSpec`];
//! - [`runner`]: [`runner::run_suite`] writes `episodes.jsonl` and `run.json`;
//! - [`metrics`]: median / IQR, Wilson interval, time to success, error bands;
//! - [`report`]: merges run folders into Markdown / CSV / JSON and PNG figures ([`plots`]).

pub mod metrics;
pub mod plots;
pub mod report;
pub mod runner;
pub mod scaling;
pub mod suite;

pub use report::report;
pub use runner::{run_suite, EpisodeFn, EpisodeRecord, RunOptions, RunOutcome, Shard};
pub use suite::{EpisodeSpec, Suite};
