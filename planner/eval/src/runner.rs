//! Runs a suite's episodes in parallel, resumably, optionally as one shard of many.
//!
//! Output folder:
//! - `suite.json`: the expanded suite (what the report lays out);
//! - `episodes.jsonl`: one line per finished episode, appended as soon as it
//!   ends: the [`EpisodeSummary`] keys plus `suite`, `cell`, `episode_index`
//!   ([`EpisodeRecord`]);
//! - `run.json`: the latest invocation (command line, git revision, machine,
//!   wall time, counts); `runs.jsonl` keeps every invocation.
//!
//! Interrupt: when [`RunOptions::interrupt`] is raised (the CLI raises it on
//! Ctrl-C or SIGTERM) no new episode starts; episodes in flight are expected to
//! end early with an error (the CLI's episodes watch the same flag), are
//! counted as `dropped`, not as failures, and run again on resume. `run.json`
//! and `runs.jsonl` are written as after any other run, with `interrupted`.
//!
//! Resume: episodes whose `(cell, episode_index)` is already in
//! `episodes.jsonl` are skipped; a half-written last line (a crash while
//! appending) is cut off and that episode runs again.
//!
//! Sharding: shard `i/n` (0-based, i < n) runs the episodes with
//! `episode_index % n == i`, for every cell. Shards may run on different
//! machines with separate output folders; [`crate::report`] merges them.

use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, bail, Context};
use serde::{Deserialize, Serialize};

use super::suite::{episode_seed, EpisodeSpec, Suite};
use pgcem_planner::summary::EpisodeSummary;

/// File names inside a run folder.
pub const SUITE_FILE: &str = "suite.json";
pub const EPISODES_FILE: &str = "episodes.jsonl";
pub const RUN_FILE: &str = "run.json";
pub const RUN_HISTORY_FILE: &str = "runs.jsonl";

/// The closure that runs one episode (`pgcem eval` gives one that calls `run_episode`).
pub type EpisodeFn<'a> = dyn Fn(&EpisodeSpec) -> anyhow::Result<EpisodeSummary> + Sync + 'a;

/// One line of `episodes.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub suite: String,
    pub cell: String,
    pub episode_index: u64,
    #[serde(flatten)]
    pub summary: EpisodeSummary,
}

/// Shard `index` of `count` (0-based), written `i/n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// Whether this shard runs episode `episode_index`.
    pub fn owns(&self, episode_index: u64) -> bool {
        episode_index % self.count == self.index
    }
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("shard {s:?} must be i/n with 0 <= i < n, e.g. 0/2 and 1/2");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u64 = i.trim().parse().map_err(|_| bad())?;
        let count: u64 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// How to run a suite.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Episodes per cell instead of the suite's.
    pub episodes: Option<u64>,
    pub shard: Option<Shard>,
    /// Episodes run at once; 0: one per available core.
    pub jobs: usize,
    /// Episode length instead of the suite's (s).
    pub duration_s: Option<f64>,
    /// Keep running after an episode fails (it is retried on resume); by
    /// default no new episode starts after the first failure.
    pub keep_going: bool,
    /// Show the progress bar (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Recorded in `run.json`; empty: this process's arguments.
    pub command_line: Vec<String>,
    /// Run only the cells with these ids (empty: all); the others can be run later
    /// into the same folder.
    pub cells: Vec<String>,
    /// The policy prior the episodes use, recorded in `run.json` (`None`: no prior).
    pub policy: Option<PolicyRecord>,
    /// Raised from outside to stop the run early (see the module docs).
    pub interrupt: Option<Arc<AtomicBool>>,
}

/// An episode that returned an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailedEpisode {
    pub cell: String,
    pub episode_index: u64,
    pub error: String,
}

/// What one invocation did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunOutcome {
    /// Episodes of this shard in the suite (after the episodes override).
    pub planned: usize,
    /// Already in `episodes.jsonl`.
    pub skipped: usize,
    pub completed: usize,
    /// Not started because an earlier episode failed.
    pub not_started: usize,
    pub failed: Vec<FailedEpisode>,
    /// Episodes cut short by the interrupt (not recorded; they run on resume).
    #[serde(default)]
    pub dropped: usize,
    /// The run was stopped by [`RunOptions::interrupt`].
    #[serde(default)]
    pub interrupted: bool,
    pub wall_s: f64,
}

/// Which policy file a run used: its path and the checksum of its weights
/// ([`pgcem_worker::policy::Prior::checksum`], hex).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyRecord {
    pub path: PathBuf,
    pub checksum: String,
}

#[derive(Serialize)]
struct Machine {
    hostname: String,
    nproc: usize,
}

#[derive(Serialize)]
struct RunInfo<'a> {
    suite: &'a str,
    command_line: Vec<String>,
    git_revision: Option<String>,
    git_dirty: Option<bool>,
    machine: Machine,
    started_unix_s: f64,
    jobs: usize,
    episodes_per_cell: u64,
    duration_s: Option<f64>,
    shard: Option<Shard>,
    policy: Option<&'a PolicyRecord>,
    #[serde(flatten)]
    outcome: &'a RunOutcome,
}

/// Runs (or resumes) `suite` into `out_dir`. Returns an error after writing
/// `run.json` if any episode failed or the run was interrupted; finished
/// episodes stay recorded.
pub fn run_suite(
    suite: &Suite,
    out_dir: &Path,
    opts: &RunOptions,
    run_episode: &EpisodeFn<'_>,
) -> anyhow::Result<RunOutcome> {
    // Read before any episode is appended: a run into a tracked folder would
    // otherwise always record its own output as a dirty tree.
    let invocation = Invocation::start();
    let episodes = episodes_per_cell(suite, opts)?;
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    write_suite_json(suite, out_dir)?;

    let episodes_path = out_dir.join(EPISODES_FILE);
    let done = load_for_resume(suite, &episodes_path)?;
    let (planned, work) = pending_episodes(suite, opts, episodes, &done);
    let skipped = planned - work.len();

    let jobs = job_count(opts.jobs, work.len());
    let runner = EpisodeRunner::new(&work, opts, &episodes_path, run_episode)?;
    runner.run(jobs)?;
    let (outcome, write_error) = runner.finish(planned, skipped, invocation.started);
    write_run_info(out_dir, &invocation.run_info(suite, opts, jobs, episodes, &outcome))?;
    if let Some(e) = write_error {
        return Err(e);
    }
    check_outcome(outcome)
}

impl RunOptions {
    /// Whether [`RunOptions::interrupt`] has been raised.
    fn interrupted(&self) -> bool {
        self.interrupt.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
    }
}

/// Checks the options against the suite; returns the episodes to run per cell.
fn episodes_per_cell(suite: &Suite, opts: &RunOptions) -> anyhow::Result<u64> {
    if let Some(d) = opts.duration_s {
        super::suite::check_duration(d).map_err(|e| anyhow!(e))?;
    }
    let episodes = opts.episodes.unwrap_or(suite.episodes);
    if let Some(unknown) = opts.cells.iter().find(|id| suite.cell(id).is_none()) {
        let known: Vec<&str> = suite.cells.iter().map(|c| c.id.as_str()).collect();
        bail!("suite {} has no cell '{unknown}' (cells: {})", suite.name, known.join(", "));
    }
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    Ok(episodes)
}

/// This invocation's episodes (the shard's, of the selected cells): how many there
/// are, and the specs of those not yet `done`.
fn pending_episodes(
    suite: &Suite,
    opts: &RunOptions,
    episodes: u64,
    done: &HashSet<(String, u64)>,
) -> (usize, Vec<EpisodeSpec>) {
    // Episode-major order, so an interrupted run leaves the cells balanced.
    let mut planned = 0;
    let mut work = Vec::new();
    for episode_index in 0..episodes {
        if opts.shard.is_some_and(|s| !s.owns(episode_index)) {
            continue;
        }
        for cell in suite.cells.iter().filter(|c| opts.cells.is_empty() || opts.cells.contains(&c.id)) {
            planned += 1;
            if !done.contains(&(cell.id.clone(), episode_index)) {
                work.push(suite.episode_spec(cell, episode_index, opts.duration_s));
            }
        }
    }
    (planned, work)
}

/// Episode threads: `requested`, or one per available core when it is 0; at most
/// one per pending episode and at least one.
fn job_count(requested: usize, pending: usize) -> usize {
    let jobs = if requested == 0 { available_cores() } else { requested };
    jobs.min(pending).max(1)
}

/// The cores this process may use (1 when unknown).
fn available_cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The episode threads' shared state: the pending episodes, the output file, the
/// progress bar and the tallies.
struct EpisodeRunner<'a> {
    work: &'a [EpisodeSpec],
    opts: &'a RunOptions,
    episodes_path: &'a Path,
    run_episode: &'a EpisodeFn<'a>,
    out: Mutex<File>,
    progress: indicatif::ProgressBar,
    /// Index into `work` of the next episode to start.
    next: AtomicUsize,
    started: AtomicUsize,
    /// Raised after a failure (without `keep_going`) or a failed write: no new
    /// episode starts.
    stop: AtomicBool,
    completed: AtomicUsize,
    dropped: AtomicUsize,
    failed: Mutex<Vec<FailedEpisode>>,
    write_error: Mutex<Option<anyhow::Error>>,
}

impl<'a> EpisodeRunner<'a> {
    /// Shows the progress bar and opens `episodes_path` for appending.
    fn new(
        work: &'a [EpisodeSpec],
        opts: &'a RunOptions,
        episodes_path: &'a Path,
        run_episode: &'a EpisodeFn<'a>,
    ) -> anyhow::Result<Self> {
        let progress = progress_bar(work.len() as u64, opts.progress);
        let out = Mutex::new(
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(episodes_path)
                .with_context(|| format!("cannot open {}", episodes_path.display()))?,
        );
        Ok(Self {
            work,
            opts,
            episodes_path,
            run_episode,
            out,
            progress,
            next: AtomicUsize::new(0),
            started: AtomicUsize::new(0),
            stop: AtomicBool::new(false),
            completed: AtomicUsize::new(0),
            dropped: AtomicUsize::new(0),
            failed: Mutex::new(Vec::new()),
            write_error: Mutex::new(None),
        })
    }

    /// Runs the pending episodes on `jobs` threads until none is left or the run
    /// stops.
    fn run(&self, jobs: usize) -> anyhow::Result<()> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .thread_name(|i| format!("pgcem-eval-{i}"))
            .build()
            .context("cannot start the episode thread pool")?;
        pool.scope(|scope| {
            for _ in 0..jobs {
                scope.spawn(|_| self.take_episodes());
            }
        });
        Ok(())
    }

    /// One thread's loop: starts the next pending episode until none is left, the
    /// run stops or it is interrupted.
    fn take_episodes(&self) {
        while !self.stop.load(Ordering::SeqCst) && !self.opts.interrupted() {
            let i = self.next.fetch_add(1, Ordering::SeqCst);
            let Some(spec) = self.work.get(i) else { break };
            self.started.fetch_add(1, Ordering::SeqCst);
            if self.run_one(spec).is_break() {
                break;
            }
            self.progress.inc(1);
        }
    }

    /// Runs one episode and books its result: the record appended to
    /// `episodes.jsonl`, a drop (interrupted) or a failure. Breaks when the record
    /// could not be written.
    fn run_one(&self, spec: &EpisodeSpec) -> ControlFlow<()> {
        match (self.run_episode)(spec) {
            Ok(summary) => {
                let record = EpisodeRecord {
                    suite: spec.suite.clone(),
                    cell: spec.cell.clone(),
                    episode_index: spec.episode_index,
                    summary,
                };
                if let Err(e) = append_record(&self.out, &record) {
                    *self.write_error.lock().unwrap_or_else(|p| p.into_inner()) =
                        Some(e.context(format!("cannot append to {}", self.episodes_path.display())));
                    self.stop.store(true, Ordering::SeqCst);
                    return ControlFlow::Break(());
                }
                self.completed.fetch_add(1, Ordering::SeqCst);
                self.progress.set_message(format!("{} #{}", spec.cell, spec.episode_index));
            }
            Err(e) if self.opts.interrupted() => {
                tracing::warn!("episode {} of {} dropped: {e:#}", spec.episode_index, spec.cell);
                self.dropped.fetch_add(1, Ordering::SeqCst);
            }
            Err(e) => {
                tracing::error!("episode {} of {} failed: {e:#}", spec.episode_index, spec.cell);
                self.failed.lock().unwrap_or_else(|p| p.into_inner()).push(FailedEpisode {
                    cell: spec.cell.clone(),
                    episode_index: spec.episode_index,
                    error: format!("{e:#}"),
                });
                if !self.opts.keep_going {
                    self.stop.store(true, Ordering::SeqCst);
                }
            }
        }
        ControlFlow::Continue(())
    }

    /// Clears the progress bar and tallies the run: the outcome, and the error of
    /// a failed write to `episodes.jsonl` if there was one.
    fn finish(self, planned: usize, skipped: usize, started: Instant) -> (RunOutcome, Option<anyhow::Error>) {
        self.progress.finish_and_clear();
        let mut failed = self.failed.into_inner().unwrap_or_else(|p| p.into_inner());
        failed.sort_by(|a, b| (a.episode_index, &a.cell).cmp(&(b.episode_index, &b.cell)));
        let outcome = RunOutcome {
            planned,
            skipped,
            completed: self.completed.into_inner(),
            not_started: self.work.len() - self.started.into_inner().min(self.work.len()),
            failed,
            dropped: self.dropped.into_inner(),
            interrupted: self.opts.interrupted(),
            wall_s: started.elapsed().as_secs_f64(),
        };
        (outcome, self.write_error.into_inner().unwrap_or_else(|p| p.into_inner()))
    }
}

/// When an invocation started and the source tree it ran from, for `run.json`.
struct Invocation {
    started: Instant,
    started_unix_s: f64,
    git_revision: Option<String>,
    git_dirty: Option<bool>,
}

impl Invocation {
    /// Reads the clocks and the git state now.
    fn start() -> Self {
        let started = Instant::now();
        let started_unix_s =
            SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
        Self {
            started,
            started_unix_s,
            git_revision: pgcem_planner::provenance::git(&["rev-parse", "HEAD"]),
            git_dirty: pgcem_planner::provenance::git(&["status", "--porcelain"]).map(|s| !s.is_empty()),
        }
    }

    /// The `run.json` record of this invocation and its outcome.
    fn run_info<'a>(
        self,
        suite: &'a Suite,
        opts: &'a RunOptions,
        jobs: usize,
        episodes_per_cell: u64,
        outcome: &'a RunOutcome,
    ) -> RunInfo<'a> {
        let command_line =
            if opts.command_line.is_empty() { std::env::args().collect() } else { opts.command_line.clone() };
        RunInfo {
            suite: &suite.name,
            command_line,
            git_revision: self.git_revision,
            git_dirty: self.git_dirty,
            machine: Machine { hostname: pgcem_planner::provenance::hostname(), nproc: available_cores() },
            started_unix_s: self.started_unix_s,
            jobs,
            episodes_per_cell,
            duration_s: opts.duration_s.or(suite.duration_s),
            shard: opts.shard,
            policy: opts.policy.as_ref(),
            outcome,
        }
    }
}

/// The invocation's result once `run.json` is written: an error when it was
/// interrupted or an episode failed, otherwise the outcome.
fn check_outcome(outcome: RunOutcome) -> anyhow::Result<RunOutcome> {
    if outcome.interrupted {
        bail!(
            "interrupted: {} episode(s) recorded, {} in flight dropped, {} not started; rerun the same command to resume",
            outcome.completed,
            outcome.dropped,
            outcome.not_started
        );
    }
    if let Some(first) = outcome.failed.first() {
        bail!(
            "{} episode(s) failed ({} not started); rerun the same command to resume. First: {} episode {}: {}",
            outcome.failed.len(),
            outcome.not_started,
            first.cell,
            first.episode_index,
            first.error
        );
    }
    Ok(outcome)
}

/// Reads `episodes.jsonl`. A last line without its newline is a write cut
/// short and is dropped; any other line that is not a record is an error.
/// Returns the records and the byte length of the intact part.
pub fn read_records(path: &Path) -> anyhow::Result<(Vec<EpisodeRecord>, u64)> {
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(e).with_context(|| format!("cannot open {}", path.display())),
    };
    let mut reader = BufReader::new(file);
    let mut records = Vec::new();
    let mut intact = 0u64;
    let mut line = String::new();
    for line_no in 1.. {
        line.clear();
        let n = reader.read_line(&mut line).with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        if !line.ends_with('\n') {
            tracing::warn!("{}: dropping the half-written last line {line_no}", path.display());
            break;
        }
        intact += n as u64;
        if line.trim().is_empty() {
            continue;
        }
        let record = serde_json::from_str::<EpisodeRecord>(line.trim_end())
            .with_context(|| format!("{} line {line_no} is not an episode record", path.display()))?;
        records.push(record);
    }
    Ok((records, intact))
}

/// `(cell, episode_index)` already done; cuts a half-written tail off the file
/// and refuses results of another suite or seed.
fn load_for_resume(suite: &Suite, path: &Path) -> anyhow::Result<HashSet<(String, u64)>> {
    let (records, intact) = read_records(path)?;
    if let Ok(meta) = std::fs::metadata(path) {
        if meta.len() > intact {
            OpenOptions::new()
                .write(true)
                .open(path)
                .and_then(|f| f.set_len(intact))
                .with_context(|| format!("cannot cut the half-written tail off {}", path.display()))?;
        }
    }
    let mut done = HashSet::with_capacity(records.len());
    let mut unknown = 0;
    for r in records {
        if r.suite != suite.name {
            bail!(
                "{} holds episodes of suite {:?}, not {:?}: use another output folder",
                path.display(),
                r.suite,
                suite.name
            );
        }
        if suite.cell(&r.cell).is_none() {
            unknown += 1;
            continue;
        }
        let expected = episode_seed(suite.seed, r.episode_index);
        if r.summary.seed != expected {
            bail!(
                "{}: episode {} of {} has seed {} but the suite's seed gives {expected}: the folder was run with another suite seed",
                path.display(),
                r.episode_index,
                r.cell,
                r.summary.seed
            );
        }
        done.insert((r.cell, r.episode_index));
    }
    if unknown > 0 {
        tracing::warn!(
            "{}: {unknown} episode(s) belong to cells no longer in the suite; kept, not reported",
            path.display()
        );
    }
    Ok(done)
}

fn append_record(out: &Mutex<File>, record: &EpisodeRecord) -> anyhow::Result<()> {
    let mut line = serde_json::to_string(record).context("cannot encode the episode record")?;
    line.push('\n');
    let mut file = out.lock().unwrap_or_else(|p| p.into_inner());
    // One write per line: with O_APPEND the line lands whole at the end.
    file.write_all(line.as_bytes())?;
    file.flush()?;
    Ok(())
}

fn write_suite_json(suite: &Suite, out_dir: &Path) -> anyhow::Result<()> {
    let path = out_dir.join(SUITE_FILE);
    if let Ok(text) = std::fs::read_to_string(&path) {
        let old: Suite =
            serde_json::from_str(&text).with_context(|| format!("{} is not a suite", path.display()))?;
        if old.name != suite.name || old.seed != suite.seed {
            bail!(
                "{} holds suite {:?} with seed {}, not {:?} with seed {}: use another output folder",
                out_dir.display(),
                old.name,
                old.seed,
                suite.name,
                suite.seed
            );
        }
    }
    write_json_file(&path, suite)
}

fn write_run_info(out_dir: &Path, info: &RunInfo<'_>) -> anyhow::Result<()> {
    write_json_file(&out_dir.join(RUN_FILE), info)?;
    let history = out_dir.join(RUN_HISTORY_FILE);
    let mut line = serde_json::to_string(info)?;
    line.push('\n');
    OpenOptions::new()
        .create(true)
        .append(true)
        .open(&history)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .with_context(|| format!("cannot append to {}", history.display()))
}

/// Writes pretty JSON to `path` atomically.
pub(crate) fn write_json_file<T: Serialize + ?Sized>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value).context("cannot encode JSON")? + "\n";
    pgcem_worker::atomic_write::write_atomic(path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

fn progress_bar(len: u64, visible: bool) -> indicatif::ProgressBar {
    if !visible {
        return indicatif::ProgressBar::hidden();
    }
    let style = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{wide_bar}] {pos}/{len} episodes, ETA {eta_precise} {msg}",
    )
    .expect("the progress template is valid");
    indicatif::ProgressBar::new(len).with_style(style)
}
