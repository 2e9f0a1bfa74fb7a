//! MCAP log of one closed-loop episode, readable by Foxglove.
//!
//! Every channel uses a JSON-schema schema (`jsonschema`) and JSON messages
//! (`json`), so Foxglove's Plot panel can address fields such as
//! `/plan/step.domain_cost_mean[2]` and its 3D panel shows the frames of
//! `/scene/poses`. Message log times are the **simulated** time in ns (the
//! episode starts at t = 0), so a log is identical for identical seeds.
//!
//! | topic | schema | written by |
//! |---|---|---|
//! | `/plan/step` | `pgcem.StepRecord` | [`McapLogger::log_step`], every control step |
//! | `/scene/poses` | `foxglove.FrameTransforms` (frames `object`, `target`, `gripper` in `world`) | [`McapLogger::log_step`] |
//! | `/scene/entities` | `foxglove.SceneUpdate` (one entity per geom, plus `planned_object_path`) | [`McapLogger::log_scene`], every control step |
//! | `/episode/summary` | `pgcem.EpisodeSummary` | [`McapLogger::log_summary`], once at the end |
//! | `/plan/samples` | `pgcem.SamplesRecord` | [`McapLogger::log_samples`], only with `--log-samples` |
//! | `/episode/setup` | `pgcem.SetupRecord` | [`McapLogger::log_setup`], once at the start: what replay needs once |
//! | `/plan/replay` | `pgcem.ReplayRecord` | [`McapLogger::log_replay`], every control step: what replay needs per step |
//!
//! Crash safety: [`McapLogger::log_step`] flushes after every step (the mcap
//! writer closes its chunk and the file buffer is written out), so a file cut
//! short by a crash keeps every finished step; [`read_topic`] reads such a file
//! without its summary section. [`McapLogger::finish`] writes the summary and
//! footer; `Drop` calls it too, ignoring errors.
//!
//! Write failures (a full disk, a file-size limit): the first failed write stops
//! the writer for good (later writes, also those of `finish` and `Drop`, are
//! refused before they reach the file) and the file is cut back to the end of the
//! last flushed step. What is left is a valid MCAP stream without a summary
//! section: every step before the failure reads back.
//!
//! JSON cannot hold non-finite numbers: serde_json writes NaN and +-inf as
//! `null`. The cost fields of [`StepRecord`] are declared `number | null` in the
//! schema (derived with schemars, like every schema of the log) and read back as NaN.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::sans_io::LinearReaderOptions;
use mcap::{Compression, WriteOptions, Writer};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::foxglove::{FrameTransform, FrameTransforms, Quaternion, SceneUpdate, Time, WORLD_FRAME};
use crate::summary::EpisodeSummary;

/// Per-plan-step record.
pub const TOPIC_STEP: &str = "/plan/step";
/// Object, target and gripper frames for Foxglove's 3D panel.
pub const TOPIC_POSES: &str = "/scene/poses";
/// The [`EpisodeSummary`], written once at the end of the episode.
pub const TOPIC_SUMMARY: &str = "/episode/summary";
/// Every geom of the scene and the planned object path (`foxglove.SceneUpdate`).
pub const TOPIC_ENTITIES: &str = "/scene/entities";
/// Raw sample batches (only with `--log-samples`).
pub const TOPIC_SAMPLES: &str = "/plan/samples";
/// The [`SetupRecord`], written once at the start of the episode.
pub const TOPIC_SETUP: &str = "/episode/setup";
/// One [`ReplayRecord`] per control step.
pub const TOPIC_REPLAY: &str = "/plan/replay";

/// Why the log could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum McapLogError {
    #[error("cannot create MCAP log {path}: {source}")]
    Create { path: PathBuf, source: std::io::Error },
    #[error("writing MCAP log {path} failed: {source}")]
    Write { path: PathBuf, source: mcap::McapError },
    #[error("closing MCAP log {path} failed: {source}")]
    Close { path: PathBuf, source: std::io::Error },
    #[error("cannot encode a {topic} message as JSON: {source}")]
    Encode { topic: &'static str, source: serde_json::Error },
    #[error("MCAP log {path} is already finished")]
    Finished { path: PathBuf },
    #[error("MCAP log {path} was created without sample logging (--log-samples)")]
    SamplesDisabled { path: PathBuf },
    #[error("cannot read MCAP log {path}: {reason}")]
    Read { path: PathBuf, reason: String },
}

/// One plan (control) step. The episode runner fills one instance from the
/// controller's statistics and may reuse it (clear and refill the vectors) so
/// that logging allocates nothing per step.
///
/// Costs are those the controller ranked samples by: the risk-aggregated J of
/// Eq. (14)-(18) plus, for PG-CCEM, the feasibility ordering of its scoring.
/// Fields that do not apply to a controller (the policy has no samples) are
/// NaN (written as `null`) or `None`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepRecord {
    /// Simulated time at the start of the step (s); also the message log time.
    pub t_s: f64,
    /// Control step index, from 0.
    pub step: u64,
    /// Object centre position in the world frame (m).
    pub object_pos: [f64; 3],
    /// Object orientation, quaternion w x y z (MuJoCo order).
    pub object_quat: [f64; 4],
    /// Target position (m).
    pub target_pos: [f64; 3],
    /// Target orientation, quaternion w x y z.
    pub target_quat: [f64; 4],
    /// The effector's position (m): the push task's gripper pinch site, Push-T's pusher.
    pub gripper_pos: [f64; 3],
    /// Control u_t applied to the plant this step (normalised, the task's actions).
    pub control: Vec<f64>,
    /// Policy mean mu_pi(x_t) at the current state; `None` for CEM.
    pub policy_mean: Option<Vec<f64>>,
    /// sqrt(Sigma_pi(x_t)) per joint, after the tanh squashing (with its variance
    /// floor): the prior's spread that Eq. (12) weighs residuals by; `None` for CEM.
    #[serde(default)]
    pub policy_std: Option<Vec<f64>>,
    /// The prior's standard deviation before the squashing, exp(log_std(x_t)).
    #[serde(default)]
    pub policy_std_pre_squash: Option<Vec<f64>>,
    /// The robot touches the object after the step (a contact with one of its geoms).
    #[serde(default)]
    pub robot_touches_object: bool,
    /// First time step of the sampling mean after the update: the residual
    /// mean for PG-CEM / PG-CCEM, the control mean for CEM; `None` for the policy.
    pub mean_residual: Option<Vec<f64>>,
    /// Mean of the sampling standard deviations over horizon and action dims.
    #[serde(deserialize_with = "null_as_nan")]
    #[schemars(with = "Option<f64>")]
    pub mean_sigma: f64,
    /// Mean cost of the elite set.
    #[serde(deserialize_with = "null_as_nan")]
    #[schemars(with = "Option<f64>")]
    pub elite_mean_cost: f64,
    /// Lowest sample cost.
    #[serde(deserialize_with = "null_as_nan")]
    #[schemars(with = "Option<f64>")]
    pub best_cost: f64,
    /// Median sample cost.
    #[serde(deserialize_with = "null_as_nan")]
    #[schemars(with = "Option<f64>")]
    pub median_cost: f64,
    /// Per domain d: mean over samples of J^(d) (length D).
    #[serde(deserialize_with = "nulls_as_nan")]
    #[schemars(with = "Vec<Option<f64>>")]
    pub domain_cost_mean: Vec<f64>,
    /// Per domain d: minimum over samples of J^(d) (length D).
    #[serde(deserialize_with = "nulls_as_nan")]
    #[schemars(with = "Vec<Option<f64>>")]
    pub domain_cost_min: Vec<f64>,
    /// Samples with zero aggregated constraint violation (C = 0, Eq. (13)).
    pub feasible_count: u32,
    /// Samples evaluated this step (N times K iterations).
    pub sample_count: u32,
    /// Per domain: wall time of the rollouts where they ran (ms).
    pub domain_compute_ms: Vec<f64>,
    /// Per domain: process id of the worker (the planner's own for in-process).
    pub domain_worker_pid: Vec<u32>,
    /// Time of the plan step not spent in rollouts: transport and waiting (ms).
    pub ipc_ms: f64,
    /// Wall time of the whole plan step (ms).
    pub plan_ms: f64,
    /// Planar object-to-target distance (m).
    pub pos_err_m: f64,
    /// Orientation error (deg).
    pub ori_err_deg: f64,
    /// c(x_t) > 0 at this step (Eq. (20)).
    pub violation: bool,
    /// Domains without a result in some iteration of this step (a late or lost worker).
    #[serde(default)]
    pub missing_domains: Vec<usize>,
    /// On the wall clock: when the state was measured, how long the plan took to
    /// reach the plant and what the plant applied meanwhile; absent in lock-step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeStep>,
}

/// A wall-clock plan step ([`StepRecord::realtime`]). The record's `step` is the
/// control step the plan's first action applies at, its poses those of the
/// measured state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RealtimeStep {
    /// Control step and plant time (s) of the measured state the plan started from.
    pub state_step: u64,
    pub state_t_s: f64,
    /// Control steps the state was predicted ahead over (the expected latency).
    pub lead_steps: u64,
    /// Control steps since the previous plan's measured state.
    pub steps_elapsed: u64,
    /// From the state's measurement to the plan's dispatch (ms), the injected delay included.
    pub latency_ms: f64,
    /// The distance (m) between the object position measured at this state's step
    /// and the one the plan in force there (the newest starting at or before it)
    /// predicted: model error, plus timing error where that plan reached the plant
    /// after its first step (0 on a nominal plant with plans on time); `None` where
    /// no plan covers the step.
    pub prediction_err_m: Option<f64>,
    /// The actions the plant applied since the previous plan step, oldest first.
    pub applied: Vec<Applied>,
}

/// Where an applied action came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSource {
    /// The first action of a plan, at the step it was planned for.
    Fresh,
    /// A later action of a plan (no newer plan had arrived for this step).
    Older,
    /// No plan covers the step: the hold action (zero, the task's rest command).
    Hold,
}

/// One action the plant applied, and its origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Applied {
    /// Control step it was applied at.
    pub step: u64,
    pub source: ActionSource,
    /// The plan it came from and its index there (`None` for a hold).
    pub plan: Option<u64>,
    pub index: Option<usize>,
}

/// What replaying any step of the episode needs once (`/episode/setup`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SetupRecord {
    /// [`crate::replay::engine_version`] of the binary that wrote the log.
    pub engine: String,
    /// The effective planner configuration (file plus command-line overrides), TOML.
    pub config_toml: String,
    /// [`crate::replay::checksum_hex`] of `config_toml`.
    pub config_checksum: String,
    /// Episode seed: keys the sample and domain RNG streams.
    pub seed: u64,
    /// The registered task (logs from before tasks were named: `push`).
    #[serde(default = "push_task")]
    pub task: String,
    /// The object (`prism`, `cube`, `tblock` or the path of the user's file).
    pub object: String,
    pub condition: String,
    pub backend: String,
    pub domains: usize,
    /// Length of x0.
    pub state_len: usize,
    /// `Prior::checksum` of the policy, hex; `None` without one.
    pub policy_checksum: Option<String>,
}

fn push_task() -> String {
    "push".into()
}

/// What replaying one plan step needs besides the setup (`/plan/replay`).
/// Floats are `f64` so JSON carries them bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ReplayRecord {
    pub step: u64,
    /// The full simulation state x0 the step planned from.
    pub x0: Vec<f64>,
    /// mu_pi(x0) as the controller got it (`f32` widened); `None` without a prior.
    pub prior_action: Option<Vec<f64>>,
    /// The distribution before the step; `None` for the `policy` controller.
    pub warm_start: Option<crate::controller::WarmStart>,
    /// Seeds of the sample and domain streams (each keyed by seed, step, iteration, stream).
    pub sample_seed: u64,
    pub domain_seed: u64,
    /// Domains without a result in some iteration of this step.
    pub missing_domains: Vec<usize>,
    /// The applied action (`f32` widened).
    pub action: Vec<f64>,
}

/// One raw sample batch (`/plan/samples`), borrowed from the controller.
#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct SamplesRecord<'a> {
    pub t_s: f64,
    pub step: u64,
    /// CEM iteration within the step.
    pub iteration: u32,
    pub n_samples: usize,
    pub horizon: usize,
    pub action_dim: usize,
    /// `true`: residuals around the policy (PG-CEM); `false`: raw controls.
    pub residual: bool,
    /// `n_samples x horizon x action_dim`, sample-major.
    pub samples: &'a [f32],
    /// Aggregated cost of each sample (length n_samples; null where not finite).
    #[schemars(with = "Vec<Option<f64>>")]
    pub costs: &'a [f64],
    /// Aggregated constraint violation of each sample (length n_samples; null where not finite).
    #[schemars(with = "Vec<Option<f64>>")]
    pub violations: &'a [f64],
}

/// Logger options.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogOptions {
    /// Register `/plan/samples` (large: one JSON array of N x T x 7 floats per iteration).
    pub log_samples: bool,
}

struct Channels {
    step: u16,
    poses: u16,
    entities: u16,
    summary: u16,
    setup: u16,
    replay: u16,
    samples: Option<u16>,
}

/// The log file as the mcap writer sees it: once a write fails (or `stopped` is
/// raised), every later write and seek is refused before it reaches the file, so
/// nothing is appended after a half-written record.
struct FailStopFile {
    file: File,
    stopped: Arc<AtomicBool>,
}

impl FailStopFile {
    fn guard<T>(&mut self, op: impl FnOnce(&mut File) -> std::io::Result<T>) -> std::io::Result<T> {
        if self.stopped.load(Ordering::Relaxed) {
            return Err(std::io::Error::other("the log stopped at an earlier write error"));
        }
        op(&mut self.file).inspect_err(|_| self.stopped.store(true, Ordering::Relaxed))
    }
}

impl Write for FailStopFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.guard(|f| f.write(buf))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.guard(|f| f.flush())
    }
}

impl Seek for FailStopFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.guard(|f| f.seek(pos))
    }
}

/// Writes one episode's MCAP file.
pub struct McapLogger {
    writer: Option<Writer<BufWriter<FailStopFile>>>,
    /// Raised at the first failed write: the writer refuses everything after it.
    stopped: Arc<AtomicBool>,
    /// A second handle on the file, to cut it back to `good_len` after a failure.
    cut_back: File,
    /// File length after the last successful flush: everything before it is complete.
    good_len: u64,
    path: PathBuf,
    channels: Channels,
    sequence: u32,
    last_log_time: u64,
    /// Reused JSON buffer: no allocation per step once it has grown.
    buf: Vec<u8>,
}

impl McapLogger {
    /// Creates `path` (truncating it) without sample logging.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, McapLogError> {
        Self::create_with(path, LogOptions::default())
    }

    /// Creates `path` (truncating it) with the given options.
    pub fn create_with(path: impl AsRef<Path>, options: LogOptions) -> Result<Self, McapLogError> {
        let path = path.as_ref().to_path_buf();
        let create_err = |source| McapLogError::Create { path: path.clone(), source };
        let file = File::create(&path).map_err(create_err)?;
        let cut_back = file.try_clone().map_err(create_err)?;
        let stopped = Arc::new(AtomicBool::new(false));
        let file = FailStopFile { file, stopped: stopped.clone() };
        let write_err = |source| McapLogError::Write { path: path.clone(), source };
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            // 0: compress on this thread; the default starts one thread per core.
            .compression_threads(0)
            .profile("")
            // The Header record names the writer and the physics engine of the episode.
            .library(format!("pgcem {}, {}", env!("CARGO_PKG_VERSION"), pgcem_worker::engine()))
            .create(BufWriter::new(file))
            .map_err(write_err)?;
        let no_metadata = BTreeMap::new();
        let add =
            |writer: &mut Writer<BufWriter<FailStopFile>>, schema_name: &str, schema: Value, topic: &str| {
                let schema_bytes = serde_json::to_vec(&schema).expect("a JSON value always serializes");
                let schema_id = writer.add_schema(schema_name, "jsonschema", &schema_bytes)?;
                writer.add_channel(schema_id, topic, "json", &no_metadata)
            };
        let step = add(&mut writer, "pgcem.StepRecord", json_schema::<StepRecord>(), TOPIC_STEP)
            .map_err(write_err)?;
        let poses =
            add(&mut writer, "foxglove.FrameTransforms", json_schema::<FrameTransforms>(), TOPIC_POSES)
                .map_err(write_err)?;
        let entities = add(&mut writer, "foxglove.SceneUpdate", json_schema::<SceneUpdate>(), TOPIC_ENTITIES)
            .map_err(write_err)?;
        let summary =
            add(&mut writer, "pgcem.EpisodeSummary", json_schema::<EpisodeSummary>(), TOPIC_SUMMARY)
                .map_err(write_err)?;
        let setup = add(&mut writer, "pgcem.SetupRecord", json_schema::<SetupRecord>(), TOPIC_SETUP)
            .map_err(write_err)?;
        let replay = add(&mut writer, "pgcem.ReplayRecord", json_schema::<ReplayRecord>(), TOPIC_REPLAY)
            .map_err(write_err)?;
        let samples = if options.log_samples {
            Some(
                add(&mut writer, "pgcem.SamplesRecord", json_schema::<SamplesRecord>(), TOPIC_SAMPLES)
                    .map_err(write_err)?,
            )
        } else {
            None
        };
        writer.flush().map_err(write_err)?;
        let good_len = cut_back.metadata().map_err(create_err)?.len();
        Ok(Self {
            writer: Some(writer),
            stopped,
            cut_back,
            good_len,
            path,
            channels: Channels { step, poses, entities, summary, setup, replay, samples },
            sequence: 0,
            last_log_time: 0,
            buf: Vec::with_capacity(4096),
        })
    }

    /// Path of the file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether `/plan/samples` is registered.
    pub fn logs_samples(&self) -> bool {
        self.channels.samples.is_some()
    }

    /// Writes `/plan/step` and `/scene/poses` for one step, then flushes so the
    /// step survives a crash.
    pub fn log_step(&mut self, record: &StepRecord) -> Result<(), McapLogError> {
        let log_time = sim_time_ns(record.t_s);
        self.write_json(self.channels.step, TOPIC_STEP, log_time, record)?;
        let poses = scene_frames(record, log_time);
        self.write_json(self.channels.poses, TOPIC_POSES, log_time, &poses)?;
        self.flush()
    }

    /// Writes the scene (`/scene/entities`) at simulated time `t_s`; [`McapLogger::log_step`]
    /// of the same step flushes it.
    pub fn log_scene(&mut self, t_s: f64, scene: &SceneUpdate) -> Result<(), McapLogError> {
        self.write_json(self.channels.entities, TOPIC_ENTITIES, sim_time_ns(t_s), scene)
    }

    /// Writes one raw sample batch (requires [`LogOptions::log_samples`]).
    pub fn log_samples(&mut self, record: &SamplesRecord<'_>) -> Result<(), McapLogError> {
        let channel =
            self.channels.samples.ok_or_else(|| McapLogError::SamplesDisabled { path: self.path.clone() })?;
        self.write_json(channel, TOPIC_SAMPLES, sim_time_ns(record.t_s), record)
    }

    /// Writes the episode summary (at the time of the last step) and flushes.
    pub fn log_summary(&mut self, summary: &EpisodeSummary) -> Result<(), McapLogError> {
        let log_time = self.last_log_time;
        self.write_json(self.channels.summary, TOPIC_SUMMARY, log_time, summary)?;
        self.flush()
    }

    /// Writes the episode's [`SetupRecord`] (at t = 0) and flushes.
    pub fn log_setup(&mut self, setup: &SetupRecord) -> Result<(), McapLogError> {
        self.write_json(self.channels.setup, TOPIC_SETUP, 0, setup)?;
        self.flush()
    }

    /// Writes one step's [`ReplayRecord`]; the next [`McapLogger::log_step`] flushes it.
    pub fn log_replay(&mut self, t_s: f64, record: &ReplayRecord) -> Result<(), McapLogError> {
        self.write_json(self.channels.replay, TOPIC_REPLAY, sim_time_ns(t_s), record)
    }

    /// Closes the current chunk and writes everything to the file.
    pub fn flush(&mut self) -> Result<(), McapLogError> {
        let writer =
            self.writer.as_mut().ok_or_else(|| McapLogError::Finished { path: self.path.clone() })?;
        if let Err(source) = writer.flush() {
            return Err(self.stop(McapLogError::Write { path: self.path.clone(), source }));
        }
        match self.cut_back.metadata() {
            Ok(m) => self.good_len = m.len(),
            Err(source) => return Err(self.stop(McapLogError::Close { path: self.path.clone(), source })),
        }
        Ok(())
    }

    /// Writes the summary section and footer and closes the file. Calling it
    /// again (or after a write failure) is a no-op.
    pub fn finish(&mut self) -> Result<(), McapLogError> {
        let Some(mut writer) = self.writer.take() else { return Ok(()) };
        if let Err(source) = writer.finish() {
            self.writer = Some(writer);
            return Err(self.stop(McapLogError::Write { path: self.path.clone(), source }));
        }
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| McapLogError::Close { path: self.path.clone(), source: e.into_error() })?;
        file.file.sync_all().map_err(|source| McapLogError::Close { path: self.path.clone(), source })
    }

    /// After a failed write: refuses every later write (the writer's own final
    /// ones included), drops the writer and cuts the file back to its last flushed
    /// step. Returns `error` for the caller to pass on.
    fn stop(&mut self, error: McapLogError) -> McapLogError {
        self.stopped.store(true, Ordering::Relaxed);
        drop(self.writer.take());
        if let Err(e) = self.cut_back.set_len(self.good_len) {
            tracing::warn!("cannot cut {} back to its last complete step: {e}", self.path.display());
        }
        error
    }

    fn write_json<T: Serialize + ?Sized>(
        &mut self,
        channel_id: u16,
        topic: &'static str,
        log_time: u64,
        message: &T,
    ) -> Result<(), McapLogError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message)
            .map_err(|source| McapLogError::Encode { topic, source })?;
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time, publish_time: log_time };
        let writer =
            self.writer.as_mut().ok_or_else(|| McapLogError::Finished { path: self.path.clone() })?;
        if let Err(source) = writer.write_to_known_channel(&header, &self.buf) {
            return Err(self.stop(McapLogError::Write { path: self.path.clone(), source }));
        }
        self.sequence = self.sequence.wrapping_add(1);
        self.last_log_time = self.last_log_time.max(log_time);
        Ok(())
    }
}

impl Drop for McapLogger {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::warn!("{e}");
        }
    }
}

/// One message read back from a log.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedMessage {
    pub topic: String,
    pub log_time_ns: u64,
    pub json: Value,
}

/// Reads every message of `topic` (all topics if `None`) in file order with a
/// streaming reader that needs neither the summary section nor the end magic,
/// so it also recovers the flushed part of a file cut short by a crash or a full
/// disk: reading stops at the first record that cannot be read (a cut or
/// half-written one) and returns every message before it. Use [`read_log`] to
/// learn whether and where the file was cut.
pub fn read_topic(path: impl AsRef<Path>, topic: Option<&str>) -> Result<Vec<LoggedMessage>, McapLogError> {
    read_log(path, topic).map(|log| log.messages)
}

/// What [`read_log`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRead {
    pub messages: Vec<LoggedMessage>,
    /// Why reading stopped before the end of the file (`None`: the file is whole).
    pub cut: Option<String>,
}

/// [`read_topic`], also saying whether the file ends in a cut or broken record.
pub fn read_log(path: impl AsRef<Path>, topic: Option<&str>) -> Result<LogRead, McapLogError> {
    let path = path.as_ref();
    let read_err = |reason: String| McapLogError::Read { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| read_err(e.to_string()))?;
    if bytes.is_empty() {
        return Err(read_err("the file is empty (a run that ended before its first record?)".into()));
    }
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(read_err("not an MCAP file (it does not start with the MCAP magic bytes)".into()));
    }
    // Only whole records reach the mcap reader: a record with a cut body or a
    // placeholder length (a writer that died inside a chunk) would make it fail or panic.
    let whole = whole_records_len(&bytes);
    let reader = mcap::io::MessageReader::new_with_options(
        std::io::Cursor::new(&bytes[..whole]),
        LinearReaderOptions::default().with_skip_end_magic(true),
    );
    let mut out = Vec::new();
    let mut cut = None;
    for message in reader {
        let message = match message {
            Ok(m) => m,
            // A cut or half-written tail: everything before it is intact.
            Err(e) => {
                cut = Some(e.to_string());
                break;
            }
        };
        if topic.is_some_and(|t| t != message.channel.topic) {
            continue;
        }
        let json = serde_json::from_slice(&message.data)
            .map_err(|e| read_err(format!("message on {} is not JSON: {e}", message.channel.topic)))?;
        out.push(LoggedMessage { topic: message.channel.topic.clone(), log_time_ns: message.log_time, json });
    }
    if cut.is_none() && whole < bytes.len() {
        cut = Some(format!("incomplete record at byte {whole} of {}", bytes.len()));
    }
    Ok(LogRead { messages: out, cut })
}

/// Length of the longest prefix of an MCAP file made of the magic and whole
/// top-level records (opcode, u64 length, body); the end magic counts as whole.
fn whole_records_len(bytes: &[u8]) -> usize {
    const MAGIC: usize = 8;
    if bytes.len() < MAGIC {
        return 0;
    }
    let mut at = MAGIC;
    while bytes.len() - at >= 9 {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        match usize::try_from(len).ok().and_then(|l| (at + 9).checked_add(l)) {
            Some(end) if end <= bytes.len() => at = end,
            _ => break,
        }
    }
    if bytes.len() - at == MAGIC && bytes[at..] == bytes[..MAGIC] {
        at = bytes.len();
    }
    at
}

/// Simulated seconds to MCAP nanoseconds (negative or NaN times map to 0).
fn sim_time_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

fn scene_frames(record: &StepRecord, log_time: u64) -> FrameTransforms {
    let frame = |child: &'static str, p: [f64; 3], q_wxyz: [f64; 4]| FrameTransform {
        timestamp: Time::from_ns(log_time),
        parent_frame_id: WORLD_FRAME,
        child_frame_id: child,
        translation: p.into(),
        rotation: Quaternion::from_wxyz(q_wxyz),
    };
    FrameTransforms {
        transforms: [
            frame("object", record.object_pos, record.object_quat),
            frame("target", record.target_pos, record.target_quat),
            frame("gripper", record.gripper_pos, [1.0, 0.0, 0.0, 0.0]),
        ],
    }
}

fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nulls_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

/// The JSON schema of a record type, derived from its definition (schemars), so
/// it cannot drift from what is written.
pub fn json_schema<T: JsonSchema>() -> Value {
    serde_json::to_value(schemars::schema_for!(T)).expect("a JSON schema always serializes")
}
