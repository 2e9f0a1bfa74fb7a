//! The scripted push expert's success rate on seeded episodes, with a Wilson 95 %
//! interval, next to doing nothing on the same episodes.
//!
//! `cargo run --release -p pgcem-worker --example expert_report -- --object prism --episodes 100 --seed 2024`
//! (the defaults) gives the README's figure. `--reactive` runs the expert's Markov mode.

use std::sync::Arc;

use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::task::push::expert::{run_episode, EpisodeOutcome, ExpertConfig};
use pgcem_worker::task::push::sampling::{sample_episode, EpisodeInit, TargetSampling};
use pgcem_worker::task::push::PushModel;

/// Control steps of one episode (10 s at 50 Hz).
const STEPS: usize = 500;

#[derive(Parser)]
struct Args {
    /// prism, cube, tblock, or an MJCF file with one free body.
    #[arg(long, default_value = "prism")]
    object: String,
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Seed of the episode sampler (ChaCha8, standard target sampling).
    #[arg(long, default_value_t = 2024)]
    seed: u64,
    /// The expert's reactive (Markov) mode.
    #[arg(long)]
    reactive: bool,
}

/// Wilson score 95 % interval of `k` successes in `n` trials (as the planner's
/// `eval::metrics::wilson_interval`, which this crate cannot depend on).
fn wilson95(k: usize, n: usize) -> (f64, f64) {
    let (n, z) = (n as f64, 1.959_963_984_540_054);
    let p = k as f64 / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

fn report(label: &str, out: &[EpisodeOutcome]) {
    let k = out.iter().filter(|o| o.success).count();
    let (lo, hi) = wilson95(k, out.len());
    println!(
        "{label}: {k}/{} successes = {:.0} % [Wilson 95 %: {:.0}-{:.0} %]",
        out.len(),
        100.0 * k as f64 / out.len() as f64,
        100.0 * lo,
        100.0 * hi
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if args.episodes == 0 {
        return Err("--episodes must be positive".into());
    }
    let object: ObjectSpec = args.object.parse()?;
    let pm = Arc::new(PushModel::load(&object)?);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let inits: Vec<EpisodeInit> =
        (0..args.episodes).map(|_| sample_episode(&mut rng, &TargetSampling::Standard)).collect();
    let cfg = ExpertConfig { reactive: args.reactive, ..ExpertConfig::for_object(&object) };
    let run = |c: Option<ExpertConfig>| -> Vec<EpisodeOutcome> {
        inits.par_iter().map(|init| run_episode(&pm, init, c, STEPS)).collect()
    };
    let what = if args.reactive { "reactive scripted expert" } else { "scripted expert" };
    println!(
        "{} episodes of {object} from seed {}, success: error < 5 cm and < 15 deg at 10 s",
        args.episodes, args.seed
    );
    report(what, &run(Some(cfg)));
    report("doing nothing", &run(None));
    Ok(())
}
