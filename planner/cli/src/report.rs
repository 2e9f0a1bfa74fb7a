//! `pgcem report`: merge suite run folders into tables, CSV/JSON and plots.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run folders of `pgcem eval` (shards of one suite are merged).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder; the report goes to OUT/<suite>/.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// `pgcem report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let outcome = pgcem_eval::report::report(&a.dirs, &a.out)?;
    for s in &outcome.suites {
        println!(
            "{}: {} episodes ({} duplicates dropped) -> {}",
            s.suite,
            s.episodes,
            s.duplicates,
            s.dir.display()
        );
        for f in &s.files {
            println!("  {}", f.display());
        }
    }
    Ok(())
}
