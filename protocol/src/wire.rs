//! The messages exchanged between the planner and its workers.
//!
//! Two publish-subscribe services carry everything (see [`crate::ipc`] for names):
//!
//! * **plan** (planner -> every worker): user header [`PlanHeader`], payload `[f32]`.
//!   For a [`PlanKind::Batch`] the payload is the `n_samples x horizon x action_dim`
//!   control (or residual) tensor, sample-major, then time, then action
//!   (element `(i, t, a)` at `(i * horizon + t) * action_dim + a`). The start state
//!   x0 travels bit-exact as `f64` in the header (`x0[..state_len]`), together with
//!   theta_d of all D domains, the task's parameters and the KL weight. `Hello` and
//!   `Shutdown` carry an empty payload.
//! * **result** (each worker -> planner): user header [`ResultHeader`], payload
//!   `[f64]`. For a [`ResultKind::Result`] the payload holds `2 * n_samples` values:
//!   J of every sample, then C of every sample (see [`split_result_payload`]).
//!   `Ready` and `Failure` carry an empty payload.
//!
//! Every header starts with the sender's [`PROTOCOL_VERSION`]; a receiver checks it
//! with [`check_version`] before it reads anything else. The handshake (`Hello`,
//! `Ready`) also carries each side's physics engine (MuJoCo version and physics
//! mode, see `pgcem_worker::engine`): costs of different engines must not mix, so
//! both sides refuse a peer whose engine differs ([`check_engine`]).
//!
//! The planner is the one source of the run: its `Hello` carries a
//! [`RunDescription`] (the task and the layout of its parameters, the object, the
//! content hash of the model it compiled, where its prior is and the prior's
//! checksum). A worker sets itself up from it, or checks the set-up it was started
//! with against it, and refuses with one line naming what differs; its `Ready`
//! states its own model hash and prior checksum, which the planner checks too. The
//! task's parameters, N, T and the action size travel with every batch.
//!
//! Every header also carries the planner's **run nonce**, a random number the
//! planner draws at start-up: a worker binds to the nonce of the first `Hello` it
//! answers and ignores plans with another one; results echo the nonce of the plan
//! they answer and the planner drops results with another one. Two runs that share
//! a run id by mistake therefore never answer each other's batches.

use bytemuck::Zeroable;
use iceoryx2::prelude::ZeroCopySend;

use crate::batch::Batch;
use crate::dims::MAX_DOMAINS;
use crate::params::{DomainParams, TaskParams};

/// Version of the planner <-> worker protocol. Bump it whenever a wire type
/// changes layout or meaning; peers with different versions refuse each other.
pub const PROTOCOL_VERSION: u32 = 6;

/// Largest flat simulation state (x0) a batch can carry.
pub const MAX_STATE_LEN: usize = 256;
/// Bytes reserved for the run id in a [`PlanHeader`] (NUL padded UTF-8).
pub const RUN_ID_BYTES: usize = 40;
/// Bytes reserved for a worker's error text in a [`ResultHeader`] (NUL padded UTF-8).
pub const MESSAGE_BYTES: usize = 192;
/// Bytes reserved for the engine of the handshake (NUL padded UTF-8).
pub const ENGINE_BYTES: usize = 64;
/// Bytes reserved for each path or name of a [`RunDescription`] (NUL padded UTF-8).
pub const RUN_TEXT_BYTES: usize = 512;
/// Bytes reserved for the task's name in a `Hello` (NUL padded UTF-8).
pub const TASK_NAME_BYTES: usize = 32;

/// What a plan message asks the workers to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanKind {
    /// "Who is there?": every worker answers with [`ResultKind::Ready`].
    Hello = 1,
    /// Evaluate the batch in the payload.
    Batch = 2,
    /// The planner is done: workers exit.
    Shutdown = 3,
}

/// What a result message reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResultKind {
    /// The worker is up (answer to [`PlanKind::Hello`]).
    Ready = 1,
    /// Per-sample J and C of one batch in the payload.
    Result = 2,
    /// The worker could not evaluate a batch; see `failure_code` and `message`.
    Failure = 3,
}

/// Why a worker answered [`ResultKind::Failure`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureCode {
    /// The batch does not fit the worker (version, state or action length, policy, domain index).
    Protocol = 1,
    /// The rollouts themselves failed.
    Compute = 2,
}

macro_rules! u32_enum_conversion {
    ($ty:ident { $($variant:ident),+ }) => {
        impl TryFrom<u32> for $ty {
            type Error = u32;
            fn try_from(value: u32) -> Result<Self, u32> {
                $(if value == $ty::$variant as u32 { return Ok($ty::$variant); })+
                Err(value)
            }
        }
    };
}
u32_enum_conversion!(PlanKind { Hello, Batch, Shutdown });
u32_enum_conversion!(ResultKind { Ready, Result, Failure });
u32_enum_conversion!(FailureCode { Protocol, Compute });

/// Errors found while building or checking a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error(
        "protocol version mismatch: this {ours_role} speaks pgcem protocol v{ours}, \
         the {peer} speaks v{theirs}; rebuild both from the same sources"
    )]
    VersionMismatch { ours: u32, theirs: u32, ours_role: &'static str, peer: String },
    #[error(
        "engine mismatch: this {ours_role} runs {ours}, the {peer} {theirs:?}; \
         costs of different engines must not mix"
    )]
    EngineMismatch { ours: String, theirs: String, ours_role: &'static str, peer: String },
    #[error("state length {0} exceeds the protocol limit MAX_STATE_LEN = {MAX_STATE_LEN}")]
    StateTooLong(usize),
    #[error("{0} domains given; the protocol supports 1..={MAX_DOMAINS}")]
    DomainCount(usize),

    #[error("payload holds {found} values, the header announces {expected}")]
    PayloadLength { expected: usize, found: usize },
    #[error("the batch announces an action length of 0")]
    NoActions,
    #[error("unknown message kind {0}")]
    UnknownKind(u32),
    #[error("the run's {field} is {len} bytes long; the protocol carries at most {max}: {text:?}")]
    TextTooLong { field: &'static str, len: usize, max: usize, text: String },
}

/// What a planner tells its workers about the run in its `Hello`: everything a
/// worker needs to set itself up, and what its set-up must match.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunDescription {
    /// The task's registered name (e.g. `push`).
    pub task: String,
    /// The task's own description of the layout of its parameters and domain
    /// parameters (names and version); the worker's task must describe itself alike.
    pub task_layout: String,
    /// The object as the planner names it: one its task ships, or the absolute path
    /// of an MJCF file.
    pub object: String,
    /// Content hash of the nominal model the planner compiled for it (the MJB bytes,
    /// `pgcem_worker::mujoco::Model::content_hash`); the worker's must be equal.
    pub scene_hash: u64,
    /// Absolute path of the planner's prior (safetensors); empty without one.
    pub policy_path: String,
    /// Checksum of the planner's prior (`Prior::checksum`); 0 without one.
    pub policy_checksum: u64,
    /// Absolute path of the planner's learned terminal value (`pgcem-value` safetensors);
    /// empty without one.
    pub value_path: String,
    /// Checksum of that value (`TerminalValue::checksum`); 0 without one.
    pub value_checksum: u64,
    /// W: workers per domain, each rolling out one contiguous shard of the samples
    /// ([`crate::shard_range`]); 1 without sharding.
    pub shards_per_domain: u32,
}

/// Header of every plan message (planner -> workers).
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("pgcem::PlanHeader")]
pub struct PlanHeader {
    /// [`PROTOCOL_VERSION`] of the sender; always the first field.
    pub version: u32,
    /// A [`PlanKind`] as `u32`.
    pub kind: u32,
    /// Planner-assigned counter, unique per batch within a run; results echo it.
    pub batch_id: u64,
    /// Plan step of the episode.
    pub step: u64,
    /// CEM iteration within the step.
    pub iteration: u32,
    /// 1: the payload holds residuals added to mu_pi(x_t); 0: raw controls.
    pub residual: u32,
    /// N.
    pub n_samples: u32,
    /// T.
    pub horizon: u32,
    /// Number of valid entries of `x0`.
    pub state_len: u32,
    /// D: number of valid entries of `domains`.
    pub domain_count: u32,
    /// W: [`RunDescription::shards_per_domain`] (0 reads as 1).
    pub shards_per_domain: u32,
    /// Length of one action (the task's).
    pub action_dim: u32,
    /// Checksum of the planner's policy ([`crate`] users compute it with
    /// `Prior::checksum`); 0 when the planner has none.
    pub policy_checksum: u64,
    /// The planner's random per-run nonce (see the module documentation).
    pub run_nonce: u64,
    /// The run id (NUL padded UTF-8).
    pub run_id: [u8; RUN_ID_BYTES],
    /// The planner's engine, in a `Hello` (NUL padded UTF-8).
    pub engine: [u8; ENGINE_BYTES],
    /// [`RunDescription::scene_hash`] (in every message of the planner).
    pub scene_hash: u64,
    /// [`RunDescription::object`], in a `Hello` (NUL padded UTF-8).
    pub object: [u8; RUN_TEXT_BYTES],
    /// [`RunDescription::policy_path`], in a `Hello` (NUL padded UTF-8).
    pub policy_path: [u8; RUN_TEXT_BYTES],
    /// [`RunDescription::value_path`], in a `Hello` (NUL padded UTF-8).
    pub value_path: [u8; RUN_TEXT_BYTES],
    /// [`RunDescription::task`], in a `Hello` (NUL padded UTF-8).
    pub task: [u8; TASK_NAME_BYTES],
    /// [`RunDescription::task_layout`], in a `Hello` (NUL padded UTF-8).
    pub task_layout: [u8; RUN_TEXT_BYTES],
    /// The task's parameters for every domain.
    pub task_params: TaskParams,
    /// eta of Eq. (12).
    pub kl_weight: f64,
    /// [`Batch::value_weight`]: w of phi(x_T) = w V(x_T); 0: the task's terminal cost.
    pub value_weight: f64,
    /// [`RunDescription::value_checksum`], in a `Hello`.
    pub value_checksum: u64,
    /// [`Batch::value_adds`] as `u32` (1: w V(x_T) is added to the task's terminal cost).
    pub value_adds: u32,
    /// Zero (keeps the header free of implicit padding).
    pub reserved: u32,
    /// theta_d of domain d at index d.
    pub domains: [DomainParams; MAX_DOMAINS],
    /// The start state, bit-exact.
    pub x0: [f64; MAX_STATE_LEN],
}

impl Default for PlanHeader {
    fn default() -> Self {
        Self {
            version: PROTOCOL_VERSION,
            kind: 0,
            batch_id: 0,
            step: 0,
            iteration: 0,
            residual: 0,
            n_samples: 0,
            horizon: 0,
            state_len: 0,
            domain_count: 0,
            shards_per_domain: 1,
            action_dim: 0,
            policy_checksum: 0,
            run_nonce: 0,
            run_id: [0; RUN_ID_BYTES],
            engine: [0; ENGINE_BYTES],
            scene_hash: 0,
            object: [0; RUN_TEXT_BYTES],
            policy_path: [0; RUN_TEXT_BYTES],
            value_path: [0; RUN_TEXT_BYTES],
            task: [0; TASK_NAME_BYTES],
            task_layout: [0; RUN_TEXT_BYTES],
            task_params: TaskParams::EMPTY,
            kl_weight: 0.0,
            value_weight: 0.0,
            value_checksum: 0,
            value_adds: 0,
            reserved: 0,
            domains: [DomainParams::zeroed(); MAX_DOMAINS],
            x0: [0.0; MAX_STATE_LEN],
        }
    }
}

/// What a [`PlanHeader`] carries besides the [`Batch`]: which batch it is, of
/// which planner, and the prior residual batches are meant for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BatchTag {
    pub batch_id: u64,
    pub policy_checksum: u64,
    /// [`RunDescription::scene_hash`].
    pub scene_hash: u64,
    /// [`RunDescription::shards_per_domain`].
    pub shards_per_domain: u32,
    /// The planner's run nonce.
    pub run_nonce: u64,
}

impl PlanHeader {
    /// A payload-less control message (`Hello` or `Shutdown`) of the planner with `run_nonce`.
    pub fn control(kind: PlanKind, run_id: &str, run_nonce: u64) -> Self {
        Self { kind: kind as u32, run_id: encode_text(run_id), run_nonce, ..Self::default() }
    }

    /// The planner's `Hello`: its engine and the run its workers must serve. Paths
    /// too long for the header are refused, never cut.
    pub fn hello(
        run_id: &str,
        run_nonce: u64,
        engine: &str,
        run: &RunDescription,
    ) -> Result<Self, WireError> {
        Ok(Self {
            scene_hash: run.scene_hash,
            task: whole_text("task name", &run.task)?,
            task_layout: whole_text("task layout", &run.task_layout)?,
            object: whole_text("object", &run.object)?,
            policy_path: whole_text("policy path", &run.policy_path)?,
            policy_checksum: run.policy_checksum,
            value_path: whole_text("value path", &run.value_path)?,
            value_checksum: run.value_checksum,
            shards_per_domain: run.shards_per_domain,
            ..Self::control(PlanKind::Hello, run_id, run_nonce).with_engine(engine)
        })
    }

    /// The run a `Hello` describes.
    pub fn run_description(&self) -> RunDescription {
        RunDescription {
            task: decode_text(&self.task).to_owned(),
            task_layout: decode_text(&self.task_layout).to_owned(),
            object: decode_text(&self.object).to_owned(),
            scene_hash: self.scene_hash,
            policy_path: decode_text(&self.policy_path).to_owned(),
            policy_checksum: self.policy_checksum,
            value_path: decode_text(&self.value_path).to_owned(),
            value_checksum: self.value_checksum,
            shards_per_domain: self.shards(),
        }
    }

    /// The header of a batch; checks the limits of the fixed-size fields.
    /// (The samples travel as the payload.)
    pub fn batch(run_id: &str, batch: &Batch<'_>, tag: BatchTag) -> Result<Self, WireError> {
        if batch.x0.len() > MAX_STATE_LEN {
            return Err(WireError::StateTooLong(batch.x0.len()));
        }
        if batch.domains.is_empty() || batch.domains.len() > MAX_DOMAINS {
            return Err(WireError::DomainCount(batch.domains.len()));
        }
        let mut header = Self {
            kind: PlanKind::Batch as u32,
            batch_id: tag.batch_id,
            step: batch.step,
            iteration: batch.iteration,
            residual: u32::from(batch.residual),
            n_samples: to_u32(batch.n_samples),
            horizon: to_u32(batch.horizon),
            action_dim: to_u32(batch.action_dim),
            state_len: batch.x0.len() as u32,
            domain_count: batch.domains.len() as u32,
            policy_checksum: tag.policy_checksum,
            scene_hash: tag.scene_hash,
            shards_per_domain: tag.shards_per_domain,
            run_nonce: tag.run_nonce,
            run_id: encode_text(run_id),
            task_params: batch.task_params,
            kl_weight: batch.kl_weight,
            value_weight: batch.value_weight,
            value_adds: batch.value_adds as u32,
            ..Self::default()
        };
        header.x0[..batch.x0.len()].copy_from_slice(batch.x0);
        header.domains[..batch.domains.len()].copy_from_slice(batch.domains);
        Ok(header)
    }

    /// The [`Batch`] this header describes, with `samples` (its payload), read in place.
    pub fn as_batch<'a>(&'a self, samples: &'a [f32]) -> Batch<'a> {
        Batch {
            step: self.step,
            iteration: self.iteration,
            x0: self.x0(),
            samples,
            n_samples: self.n_samples as usize,
            horizon: self.horizon as usize,
            action_dim: self.action_dim as usize,
            residual: self.residual != 0,
            domains: self.domains(),
            task_params: self.task_params,
            kl_weight: self.kl_weight,
            value_weight: self.value_weight,
            value_adds: self.value_adds != 0,
        }
    }

    /// W, workers per domain (at least 1).
    pub fn shards(&self) -> u32 {
        self.shards_per_domain.max(1)
    }

    /// The message kind, if known.
    pub fn plan_kind(&self) -> Result<PlanKind, WireError> {
        PlanKind::try_from(self.kind).map_err(WireError::UnknownKind)
    }

    /// `x0[..state_len]` (clamped to the array).
    pub fn x0(&self) -> &[f64] {
        &self.x0[..(self.state_len as usize).min(MAX_STATE_LEN)]
    }

    /// theta_d of the first `domain_count` domains (clamped to the array).
    pub fn domains(&self) -> &[DomainParams] {
        &self.domains[..(self.domain_count as usize).min(MAX_DOMAINS)]
    }

    /// Number of `f32` the payload of this batch must hold: N x T x action length.
    pub fn sample_len(&self) -> usize {
        self.n_samples as usize * self.horizon as usize * self.action_dim as usize
    }

    /// The run id the header carries.
    pub fn run_id(&self) -> &str {
        decode_text(&self.run_id)
    }

    /// The same header stating the sender's engine (for a `Hello`).
    pub fn with_engine(self, engine: &str) -> Self {
        Self { engine: encode_text(engine), ..self }
    }

    /// The engine the header states (empty if none).
    pub fn engine(&self) -> &str {
        decode_text(&self.engine)
    }

    /// Checks a received batch: declared sizes within limits and the payload
    /// length matching N x T x action length. (The version is checked separately.)
    pub fn check_batch(&self, payload_len: usize) -> Result<(), WireError> {
        if self.action_dim == 0 {
            return Err(WireError::NoActions);
        }
        if self.state_len as usize > MAX_STATE_LEN {
            return Err(WireError::StateTooLong(self.state_len as usize));
        }
        if self.domain_count == 0 || self.domain_count as usize > MAX_DOMAINS {
            return Err(WireError::DomainCount(self.domain_count as usize));
        }
        if payload_len != self.sample_len() {
            return Err(WireError::PayloadLength { expected: self.sample_len(), found: payload_len });
        }
        Ok(())
    }
}

/// Header of every result message (worker -> planner).
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("pgcem::ResultHeader")]
pub struct ResultHeader {
    /// [`PROTOCOL_VERSION`] of the sender; always the first field.
    pub version: u32,
    /// A [`ResultKind`] as `u32`.
    pub kind: u32,
    /// `batch_id` of the plan this answers (0 for `Ready`).
    pub batch_id: u64,
    /// Echo of the plan's step.
    pub step: u64,
    /// Echo of the plan's iteration.
    pub iteration: u32,
    /// The worker's domain index d.
    pub domain: u32,
    /// The worker's process id.
    pub worker_pid: u32,
    /// N: the payload holds 2 N values.
    pub n_samples: u32,
    /// Number of samples whose rollout diverged (their J = C = +inf).
    pub diverged: u32,
    /// A [`FailureCode`] as `u32` for `Failure`, else 0.
    pub failure_code: u32,
    /// Seconds the worker spent on the rollouts of this batch.
    pub compute_s: f64,
    /// Checksum of the worker's policy (0: none loaded).
    pub policy_checksum: u64,
    /// Content hash of the worker's compiled nominal model (see [`RunDescription`]).
    pub scene_hash: u64,
    /// Echo of the run nonce of the plan this answers (0 when it answers none).
    pub run_nonce: u64,
    /// Length of the worker's simulation state.
    pub state_len: u32,
    /// The worker's shard k of its domain (0 without sharding); the payload holds the
    /// samples `shard_range(N, W, k)`.
    pub shard: u32,
    /// The worker's engine, in a `Ready` (NUL padded UTF-8).
    pub engine: [u8; ENGINE_BYTES],
    /// Error text of a `Failure` (NUL padded UTF-8).
    pub message: [u8; MESSAGE_BYTES],
}

impl Default for ResultHeader {
    fn default() -> Self {
        Self {
            version: PROTOCOL_VERSION,
            kind: 0,
            batch_id: 0,
            step: 0,
            iteration: 0,
            domain: 0,
            worker_pid: 0,
            n_samples: 0,
            diverged: 0,
            failure_code: 0,
            compute_s: 0.0,
            policy_checksum: 0,
            scene_hash: 0,
            run_nonce: 0,
            state_len: 0,
            shard: 0,
            engine: [0; ENGINE_BYTES],
            message: [0; MESSAGE_BYTES],
        }
    }
}

/// Who a worker is; copied into every [`ResultHeader`] it sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WorkerIdentity {
    pub domain: u32,
    /// Shard k of the domain this worker rolls out (0 without sharding).
    pub shard: u32,
    pub pid: u32,
    /// The set-up's state length, model hash and prior checksum (0 before the
    /// worker is set up, or without a prior).
    pub state_len: u32,
    pub scene_hash: u64,
    pub policy_checksum: u64,
}

impl ResultHeader {
    fn from_worker(kind: ResultKind, who: &WorkerIdentity) -> Self {
        Self {
            kind: kind as u32,
            domain: who.domain,
            shard: who.shard,
            worker_pid: who.pid,
            state_len: who.state_len,
            scene_hash: who.scene_hash,
            policy_checksum: who.policy_checksum,
            ..Self::default()
        }
    }

    /// The answer to the `Hello` `hello`.
    pub fn ready(who: &WorkerIdentity, hello: &PlanHeader) -> Self {
        Self { run_nonce: hello.run_nonce, ..Self::from_worker(ResultKind::Ready, who) }
    }

    /// The header of a batch result for `n_samples` samples (the worker's shard of the
    /// plan's); the payload must hold `2 * n_samples` values.
    pub fn result(
        who: &WorkerIdentity,
        plan: &PlanHeader,
        n_samples: usize,
        diverged: u32,
        compute_s: f64,
    ) -> Self {
        Self {
            batch_id: plan.batch_id,
            step: plan.step,
            iteration: plan.iteration,
            n_samples: to_u32(n_samples),
            run_nonce: plan.run_nonce,
            diverged,
            compute_s,
            ..Self::from_worker(ResultKind::Result, who)
        }
    }

    /// A refusal or failure; `plan` is the message it answers, if any.
    pub fn failure(
        who: &WorkerIdentity,
        plan: Option<&PlanHeader>,
        code: FailureCode,
        message: &str,
    ) -> Self {
        let mut header = Self {
            failure_code: code as u32,
            message: encode_text(message),
            ..Self::from_worker(ResultKind::Failure, who)
        };
        if let Some(plan) = plan {
            header.batch_id = plan.batch_id;
            header.step = plan.step;
            header.iteration = plan.iteration;
            header.run_nonce = plan.run_nonce;
        }
        header
    }

    /// The message kind, if known.
    pub fn result_kind(&self) -> Result<ResultKind, WireError> {
        ResultKind::try_from(self.kind).map_err(WireError::UnknownKind)
    }

    /// The failure code of a `Failure`, if known.
    pub fn failure_kind(&self) -> Option<FailureCode> {
        FailureCode::try_from(self.failure_code).ok()
    }

    /// The error text of a `Failure`.
    pub fn message(&self) -> &str {
        decode_text(&self.message)
    }

    /// The same header stating the worker's engine (for a `Ready`).
    pub fn with_engine(self, engine: &str) -> Self {
        Self { engine: encode_text(engine), ..self }
    }

    /// The engine the header states (empty if none).
    pub fn engine(&self) -> &str {
        decode_text(&self.engine)
    }
}

/// Checks the version field of a received header. `ours_role` names this side
/// ("planner", "worker"), `peer` the sender, both only for the error text.
pub fn check_version(theirs: u32, ours_role: &'static str, peer: &str) -> Result<(), WireError> {
    if theirs == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(WireError::VersionMismatch { ours: PROTOCOL_VERSION, theirs, ours_role, peer: peer.to_owned() })
    }
}

/// Checks the engine a peer stated in the handshake against ours (see [`check_version`]).
pub fn check_engine(ours: &str, theirs: &str, ours_role: &'static str, peer: &str) -> Result<(), WireError> {
    // Compare what fits the header: an engine text longer than ENGINE_BYTES is cut.
    let ours_sent: [u8; ENGINE_BYTES] = encode_text(ours);
    if theirs == decode_text(&ours_sent) {
        Ok(())
    } else {
        Err(WireError::EngineMismatch {
            ours: ours.to_owned(),
            theirs: theirs.to_owned(),
            ours_role,
            peer: peer.to_owned(),
        })
    }
}

/// Number of `f64` in the payload of a result for `n_samples` samples: J then C.
pub fn result_payload_len(n_samples: usize) -> usize {
    2 * n_samples
}

/// Splits a result payload into (J, C) of `n_samples` each.
pub fn split_result_payload(payload: &[f64], n_samples: usize) -> Result<(&[f64], &[f64]), WireError> {
    if payload.len() != result_payload_len(n_samples) {
        return Err(WireError::PayloadLength {
            expected: result_payload_len(n_samples),
            found: payload.len(),
        });
    }
    Ok(payload.split_at(n_samples))
}

fn to_u32(value: usize) -> u32 {
    u32::try_from(value).unwrap_or(u32::MAX)
}

/// `value` as a NUL padded text field of `N` bytes; refused, never cut, when too long.
fn whole_text<const N: usize>(field: &'static str, value: &str) -> Result<[u8; N], WireError> {
    if value.len() > N {
        return Err(WireError::TextTooLong { field, len: value.len(), max: N, text: value.to_owned() });
    }
    Ok(encode_text(value))
}

/// UTF-8 text into a NUL padded fixed buffer, cut at a character boundary.
pub fn encode_text<const N: usize>(text: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

/// The text of a NUL padded buffer written by [`encode_text`] (empty if not UTF-8).
pub fn decode_text(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    core::str::from_utf8(&bytes[..end]).unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task_params() -> TaskParams {
        TaskParams::new(2, &[1.0, 0.5, 0.1, 10.0, 0.05, -1.0, 1.0, -0.5, 0.5]).unwrap()
    }

    fn nominal() -> DomainParams {
        DomainParams::new(&[1.0, 1.0]).unwrap()
    }

    #[test]
    fn batch_header_round_trips_x0_bit_exact_and_counts_samples() {
        let x0 = [0.1, -0.0, f64::MIN_POSITIVE, 1e300, f64::from_bits(0x7ff8_0000_0000_1234)];
        let domains = [DomainParams::new(&[1.5, 0.7]).unwrap(), nominal()];
        let samples = vec![0.5f32; 140];
        let batch = Batch {
            step: 3,
            iteration: 2,
            x0: &x0,
            samples: &samples,
            n_samples: 4,
            horizon: 5,
            action_dim: 7,
            residual: true,
            domains: &domains,
            task_params: task_params(),
            kl_weight: 0.01,
            value_weight: 0.0,
            value_adds: false,
        };
        let tag =
            BatchTag { batch_id: 9, policy_checksum: 77, scene_hash: 6, shards_per_domain: 2, run_nonce: 5 };
        let h = PlanHeader::batch("run-1", &batch, tag).unwrap();
        assert_eq!((h.batch_id, h.policy_checksum, h.scene_hash, h.shards()), (9, 77, 6, 2));
        assert_eq!(h.plan_kind(), Ok(PlanKind::Batch));
        assert_eq!(h.run_id(), "run-1");
        assert_eq!(h.run_nonce, 5);
        let who =
            WorkerIdentity { domain: 0, shard: 0, pid: 1, state_len: 5, scene_hash: 0, policy_checksum: 77 };
        assert_eq!(ResultHeader::result(&who, &h, 4, 0, 0.0).run_nonce, 5, "results echo the nonce");
        assert_eq!(h.x0().len(), 5);
        for (a, b) in h.x0().iter().zip(&x0) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(h.domains(), &domains);
        // 4 samples x 5 steps x 7 joints
        assert_eq!(h.sample_len(), 140);
        assert!(h.check_batch(140).is_ok());
        assert_eq!(PlanHeader { action_dim: 0, ..h }.check_batch(0), Err(WireError::NoActions));
        assert_eq!(h.check_batch(139), Err(WireError::PayloadLength { expected: 140, found: 139 }));
        // The worker reads the same batch back.
        let back = h.as_batch(&samples);
        assert_eq!((back.step, back.iteration, back.n_samples, back.horizon), (3, 2, 4, 5));
        assert!(back.residual);
        assert_eq!((back.task_params, back.kl_weight, back.action_dim), (task_params(), 0.01, 7));
        assert_eq!(back.domains, &domains);
        assert!(back.x0.iter().zip(&x0).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn batch_header_rejects_oversized_state_and_bad_domain_counts() {
        let x0 = vec![0.0; MAX_STATE_LEN + 1];
        let one = [nominal()];
        let mut batch = Batch {
            step: 0,
            iteration: 0,
            x0: &x0,
            samples: &[],
            n_samples: 1,
            horizon: 1,
            action_dim: 7,
            residual: false,
            domains: &one,
            task_params: task_params(),
            kl_weight: 0.0,
            value_weight: 0.0,
            value_adds: false,
        };
        let tag = BatchTag::default();
        assert_eq!(PlanHeader::batch("r", &batch, tag).unwrap_err(), WireError::StateTooLong(257));
        batch.x0 = &x0[..3];
        batch.domains = &[];
        assert_eq!(PlanHeader::batch("r", &batch, tag).unwrap_err(), WireError::DomainCount(0));
        let many = [nominal(); MAX_DOMAINS + 1];
        batch.domains = &many;
        assert_eq!(PlanHeader::batch("r", &batch, tag).unwrap_err(), WireError::DomainCount(17));
    }

    #[test]
    fn version_check_names_both_versions() {
        assert!(check_version(PROTOCOL_VERSION, "planner", "worker 0").is_ok());
        let err = check_version(PROTOCOL_VERSION + 1, "planner", "worker 0").unwrap_err();
        let text = err.to_string();
        assert!(text.contains(&format!("v{}", PROTOCOL_VERSION)), "{text}");
        assert!(text.contains(&format!("v{}", PROTOCOL_VERSION + 1)), "{text}");
    }

    #[test]
    fn the_handshake_carries_the_engine_and_mismatches_are_refused() {
        let ours = "MuJoCo 2.2.2 (euler-bias)";
        let hello = PlanHeader::control(PlanKind::Hello, "r", 1).with_engine(ours);
        assert_eq!(hello.engine(), ours);
        let who =
            WorkerIdentity { domain: 0, shard: 0, pid: 1, state_len: 3, scene_hash: 0, policy_checksum: 0 };
        let ready = ResultHeader::ready(&who, &hello).with_engine("MuJoCo 4.1.0 (implicitfast-gravcomp)");
        assert!(check_engine(ours, hello.engine(), "worker", "planner").is_ok());
        let err = check_engine(ours, ready.engine(), "planner", "worker 0").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("engine mismatch") && text.contains("4.1.0") && text.contains("2.2.2"),
            "{text}"
        );
        // a peer that states no engine is refused too
        assert!(
            check_engine(ours, ResultHeader::ready(&who, &hello).engine(), "planner", "worker 0").is_err()
        );
        // an engine text longer than the field compares by what fits
        let long = "x".repeat(ENGINE_BYTES + 10);
        assert!(check_engine(&long, PlanHeader::default().with_engine(&long).engine(), "w", "p").is_ok());
    }

    #[test]
    fn the_hello_carries_the_run_description_and_refuses_to_cut_paths() {
        let run = RunDescription {
            task: "stack".into(),
            task_layout: "stack params v2 (w_height, w_tilt); domain (block_mass)".into(),
            object: "/data/objects/my block é.xml".into(),
            scene_hash: 0xfeed_beef_0123_4567,
            policy_path: "/opt/pgcem/assets/policy/stack.safetensors".into(),
            policy_checksum: 0xd78f_1a23_7f91_c4d0,
            value_path: "/opt/pgcem/assets/policy/stack_value.safetensors".into(),
            value_checksum: 0x0edb_d0b0_83b8_5e9d,
            shards_per_domain: 3,
        };
        let hello = PlanHeader::hello("r", 7, "MuJoCo 2.2.2 (euler-bias)", &run).unwrap();
        assert_eq!(hello.plan_kind(), Ok(PlanKind::Hello));
        assert_eq!((hello.run_nonce, hello.engine()), (7, "MuJoCo 2.2.2 (euler-bias)"));
        assert_eq!(hello.run_description(), run);
        let none =
            RunDescription { object: "block".into(), shards_per_domain: 1, ..RunDescription::default() };
        assert_eq!(PlanHeader::hello("r", 7, "e", &none).unwrap().run_description(), none);
        let long = RunDescription { policy_path: "/a".repeat(RUN_TEXT_BYTES), ..run };
        let err = PlanHeader::hello("r", 7, "e", &long).unwrap_err();
        assert!(matches!(err, WireError::TextTooLong { field: "policy path", len: 1024, .. }), "{err}");
        let long = RunDescription { task: "t".repeat(TASK_NAME_BYTES + 1), ..none };
        let err = PlanHeader::hello("r", 7, "e", &long).unwrap_err();
        assert!(
            matches!(err, WireError::TextTooLong { field: "task name", max: TASK_NAME_BYTES, .. }),
            "{err}"
        );
    }

    #[test]
    fn result_payload_is_costs_then_violations() {
        let payload = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0];
        let (j, c) = split_result_payload(&payload, 3).unwrap();
        assert_eq!(j, &[1.0, 2.0, 3.0]);
        assert_eq!(c, &[10.0, 20.0, 30.0]);
        assert!(split_result_payload(&payload, 2).is_err());
    }

    #[test]
    fn failure_header_carries_text_and_echoes_the_plan() {
        let who =
            WorkerIdentity { domain: 2, shard: 0, pid: 42, state_len: 31, scene_hash: 0, policy_checksum: 5 };
        let plan = PlanHeader { batch_id: 11, step: 4, iteration: 1, run_nonce: 3, ..PlanHeader::default() };
        let h = ResultHeader::failure(&who, Some(&plan), FailureCode::Protocol, "état too long");
        assert_eq!(h.result_kind(), Ok(ResultKind::Failure));
        assert_eq!(h.failure_kind(), Some(FailureCode::Protocol));
        assert_eq!(h.message(), "état too long");
        assert_eq!((h.batch_id, h.step, h.iteration, h.domain, h.worker_pid), (11, 4, 1, 2, 42));
        assert_eq!(h.run_nonce, 3);
    }

    #[test]
    fn text_is_cut_at_a_char_boundary() {
        let buf: [u8; 3] = encode_text("aé€");
        // "a" (1 byte) + "é" (2 bytes) fit, "€" (3 bytes) does not.
        assert_eq!(decode_text(&buf), "aé");
        let buf: [u8; 2] = encode_text("aé");
        assert_eq!(decode_text(&buf), "a");
    }

    #[test]
    fn unknown_kinds_are_reported() {
        let h = PlanHeader { kind: 99, ..PlanHeader::default() };
        assert_eq!(h.plan_kind(), Err(WireError::UnknownKind(99)));
    }
}
