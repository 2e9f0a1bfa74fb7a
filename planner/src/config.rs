//! The planner's configuration: one TOML file, validated on load.
//!
//! `configs/default.toml` is the shipped file; it carries the values of Table I
//! of the paper and equals [`PlannerConfig::default`] (a test checks it). Every
//! section may be left out of a user file, and every field of a section too: what
//! is missing takes its default. Unknown sections and fields are errors, so a typo
//! never silently falls back to a default.

use std::fmt;
use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use pgcem_protocol::{TaskParams, MAX_DOMAINS};
use pgcem_worker::task::plant::{PlantTask, Workspace};
use pgcem_worker::task::registry::task_names;
use pgcem_worker::with_task;
use serde::{Deserialize, Serialize};

use crate::names::named_enum;
pub use crate::names::UnknownName;
use crate::risk::RiskAggregator;
use crate::task_spec::{DomainSpec, TaskSpec};

/// Why a configuration could not be used.
/// Every message is one line and, for a file, names it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// `reason` is TOML's message with its position, on one line.
    #[error("cannot parse config file {path}: {reason}")]
    Parse { path: PathBuf, reason: String },
    #[error("invalid config{}: {field} = {value}: {reason}", in_file(path.as_deref()))]
    Invalid { field: String, value: String, reason: String, path: Option<PathBuf> },
}

fn in_file(path: Option<&Path>) -> String {
    path.map(|p| format!(" file {}", p.display())).unwrap_or_default()
}

/// A TOML error on one line: `line L, column C: message`.
fn toml_reason(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    match e.span() {
        Some(span) => {
            let before = &text.as_bytes()[..span.start.min(text.len())];
            let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
            let column = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

/// Most bytes the planner may allocate for the buffers of one plan step
/// ([`PlannerConfig::plan_buffer_bytes`]); larger `n_samples` x horizon are refused.
pub const PLAN_BUFFER_BUDGET_BYTES: u64 = 1 << 30;

named_enum! {
    /// Which controller picks the applied action.
    ControllerKind, "controller" {
        /// The RL prior alone: u = mu_pi(x0), no rollouts.
        Policy => "policy",
        /// Algorithm 1: CEM over raw controls.
        Cem => "cem",
        /// Algorithm 2: CEM over residuals added to the prior.
        PgCem => "pg-cem",
        /// Algorithm 2 ranked by the feasibility-aware score of Eq. (14).
        PgCcem => "pg-ccem",
    }
}

named_enum! {
    /// How the D per-domain values of a sample are combined (Section III-D).
    RiskKind, "risk strategy" {
        /// One nominal domain (D = 1, theta = nominal): no randomization.
        Nominal => "nominal",
        /// Eq. (15).
        Average => "average",
        /// Eq. (17).
        Cvar => "cvar",
        /// Eq. (16).
        WorstCase => "worst-case",
        /// Eq. (18).
        ExpWeight => "exp-weight",
    }
}

named_enum! {
    /// Where rollouts run.
    BackendKind, "backend" {
        /// Rayon threads inside the planner process.
        InProcess => "in-process",
        /// One worker process per domain over iceoryx2 shared memory (this host).
        Iceoryx2 => "iceoryx2",
        /// One worker process per domain over Zenoh (workers on any host).
        Zenoh => "zenoh",
    }
}

named_enum! {
    /// What the plant's time follows (`[episode] clock`).
    Clock, "clock" {
        /// The plant waits for every plan step: an episode is a function of its seed.
        LockStep => "lock-step",
        /// The plant steps on the wall clock at the control period, the planner plans
        /// from its newest state as fast as it can (`pgcem episode --clock wall`).
        Wall => "wall",
    }
}

named_enum! {
    /// What the planner does when a domain's worker stops answering.
    WorkerLossPolicy, "worker-loss policy" {
        /// Score the surviving domains and go on.
        Continue => "continue",
        /// End the episode with an error.
        Stop => "stop",
    }
}

/// `[planner]`: the sampling controller (Table I).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerSection {
    pub controller: ControllerKind,
    /// N: candidates per iteration.
    pub n_samples: usize,
    /// floor(zeta N): elites per iteration.
    pub n_elites: usize,
    /// K: CEM iterations per control step.
    pub iterations: u32,
    /// Standard deviation of a fresh sampling distribution, and of exploration samples.
    pub sigma_start: f64,
    /// Lower clamp of the elite standard deviation.
    pub sigma_min: f64,
    /// Upper clamp of the elite standard deviation.
    pub sigma_max: f64,
    /// Share of the N samples drawn at sigma_start around the mean, whatever the
    /// current sigma (keeps exploring after sigma has shrunk).
    pub explore_fraction: f64,
    /// `false`: sigma carries over between control steps (hydrax behaviour);
    /// `true`: sigma restarts at sigma_start at every control step.
    pub reset_sigma: bool,
    /// Residual samples du are clipped to [-residual_limit, residual_limit]; the
    /// rollout clips the applied u = mu_pi(x) + du to [-1, 1].
    pub residual_limit: f64,
    /// Planning horizon in seconds.
    pub horizon_s: f64,
    /// Control period in seconds; T = horizon_s / control_dt.
    pub control_dt: f64,
}

impl Default for PlannerSection {
    fn default() -> Self {
        Self {
            controller: ControllerKind::PgCem,
            n_samples: 96,
            n_elites: 8,
            iterations: 1,
            sigma_start: 0.1,
            sigma_min: 0.05,
            sigma_max: 0.5,
            explore_fraction: 0.0,
            reset_sigma: false,
            residual_limit: 2.0,
            horizon_s: 0.5,
            control_dt: 0.02,
        }
    }
}

/// `[task]`: which registered task the planner, its workers and the plant run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskSection {
    /// A registered task (`pgcem_worker::task::registry`): `push` (the paper's), ...
    pub name: String,
}

impl Default for TaskSection {
    fn default() -> Self {
        Self { name: "push".into() }
    }
}

/// `[cost]`: the KL weight of Eq. (12) (the algorithm's) and the task's own weights
/// (the push task: those of Eq. (19), the terminal weight and the approach offset),
/// each defaulting to the task's value ([`PlantTask::COST_WEIGHTS`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CostSection {
    /// eta of Eq. (12); 0 disables the KL penalty.
    pub eta: f64,
    /// phi(x_T) of Eqs. (2)/(19): `task` (the task's terminal cost, the default),
    /// `value` (`value_weight` V(x_T), the learned value of `value_file`) or `task+value`
    /// (the sum of both).
    #[serde(skip_serializing_if = "TerminalCost::is_task")]
    pub terminal: TerminalCost,
    /// w of w V(x_T) with `terminal = "value"` or `"task+value"` (default 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value_weight: Option<f64>,
    /// The learned value (a `pgcem-value` safetensors file) with `terminal = "value"` or
    /// `"task+value"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value_file: Option<std::path::PathBuf>,
    /// The task's weights that the file sets, by name; checked against the task.
    #[serde(flatten)]
    pub weights: BTreeMap<String, f64>,
}

impl Default for CostSection {
    fn default() -> Self {
        Self {
            eta: 0.01,
            terminal: TerminalCost::Task,
            value_weight: None,
            value_file: None,
            weights: BTreeMap::new(),
        }
    }
}

/// `[cost] terminal`: what phi(x_T) is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalCost {
    /// The task's terminal cost (the push task: Eq. (19) with its terminal weight).
    #[default]
    Task,
    /// `value_weight` V(x_T), a learned value ([`pgcem_worker::value`]).
    Value,
    /// `task+value`: the task's terminal cost plus `value_weight` V(x_T).
    #[serde(rename = "task+value")]
    TaskPlusValue,
}

impl TerminalCost {
    pub fn is_task(&self) -> bool {
        *self == TerminalCost::Task
    }
}

impl CostSection {
    /// The batch's `value_weight`: w with `terminal = "value"`, else 0.
    pub fn value_weight(&self) -> f64 {
        match self.terminal {
            TerminalCost::Task => 0.0,
            TerminalCost::Value | TerminalCost::TaskPlusValue => self.value_weight.unwrap_or(1.0),
        }
    }
}

/// `[constraints]`: the workspace of Eq. (20) and the scoring of Eq. (14). A bound
/// that the file leaves out is the task's ([`PlantTask::WORKSPACE`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstraintsSection {
    /// Rank by the Eq. (14) score with `cem` / `pg-cem` too (`pg-ccem` always does).
    pub enabled: bool,
    /// rho of Eq. (14): margin between the worst feasible and any infeasible score.
    pub rho: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_max: Option<f64>,
}

impl Default for ConstraintsSection {
    fn default() -> Self {
        Self { enabled: false, rho: 1.0e-3, x_min: None, x_max: None, y_min: None, y_max: None }
    }
}

/// `[randomization]`: online domain randomization (Section III-D).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationSection {
    /// D: physics domains per iteration.
    pub domains: usize,
    pub risk: RiskKind,
    /// beta of Eq. (17), in [0, 1).
    pub cvar_beta: f64,
    /// alpha of Eq. (18), >= 0 (0 is the average).
    pub exp_alpha: f64,
    /// Range of the task's domain parameter `mass_scale` (object mass multiplier),
    /// drawn U(mass_range); other domain parameters keep the range their task declares.
    pub mass_range: [f64; 2],
    /// Range of the task's `friction_scale` (sliding friction multiplier).
    pub friction_range: [f64; 2],
    /// Seed of the domain draws; absent: the episode seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl Default for RandomizationSection {
    fn default() -> Self {
        Self {
            domains: 1,
            risk: RiskKind::Nominal,
            cvar_beta: 0.5,
            exp_alpha: 1.0,
            mass_range: [0.5, 2.0],
            friction_range: [0.3, 2.0],
            seed: None,
        }
    }
}

/// `[episode]`: one closed-loop run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeSection {
    pub duration_s: f64,
    pub seed: u64,
    /// `lock-step` (the default) or `wall`. Written out only when not the default, so
    /// a lock-step run's stored config is what it was before the wall clock existed.
    #[serde(skip_serializing_if = "Clock::is_lock_step")]
    pub clock: Clock,
    /// Wall clock only: a delay (ms) added to every plan step before its plan is sent,
    /// standing in for a slower planner (the latency study).
    #[serde(skip_serializing_if = "is_zero")]
    pub plan_delay_ms: f64,
}

impl Default for EpisodeSection {
    fn default() -> Self {
        // Seed 4: the object starts 17 cm and 34 deg from its target (the policy alone
        // ends 7 cm off), so the default episode shows a push and a turn.
        Self { duration_s: 10.0, seed: 4, clock: Clock::LockStep, plan_delay_ms: 0.0 }
    }
}

impl Clock {
    fn is_lock_step(&self) -> bool {
        *self == Clock::LockStep
    }
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// `[runtime]`: where rollouts run and what happens when a worker dies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeSection {
    pub backend: BackendKind,
    /// How long the planner waits for a worker's answer to one batch.
    pub worker_deadline_ms: u64,
    pub on_worker_loss: WorkerLossPolicy,
    /// W, worker processes per domain (iceoryx2 and zenoh backends): each rolls out
    /// one contiguous shard of the N samples; the results are the unsharded ones.
    pub workers_per_domain: usize,
    /// Zenoh backend: endpoints the planner listens on; workers `--connect` to them.
    pub zenoh_listen: Vec<String>,
    /// Zenoh backend: endpoints the planner connects to (a Zenoh router, or workers
    /// that listen).
    pub zenoh_connect: Vec<String>,
    /// Zenoh backend: a Zenoh config file (JSON5: routers, TLS, scouting) to start
    /// from instead of pgcem's defaults (peer mode, no multicast scouting).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<std::path::PathBuf>,
}

impl Default for RuntimeSection {
    fn default() -> Self {
        Self {
            backend: BackendKind::InProcess,
            worker_deadline_ms: 2000,
            on_worker_loss: WorkerLossPolicy::Continue,
            workers_per_domain: 1,
            zenoh_listen: vec![format!("tcp/0.0.0.0:{}", pgcem_zenoh::DEFAULT_PORT)],
            zenoh_connect: Vec::new(),
            zenoh_config: None,
        }
    }
}

/// The whole configuration file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    pub task: TaskSection,
    pub planner: PlannerSection,
    pub cost: CostSection,
    pub constraints: ConstraintsSection,
    pub randomization: RandomizationSection,
    pub episode: EpisodeSection,
    pub runtime: RuntimeSection,
}

/// Relative tolerance for horizon_s / control_dt being a whole number.
const HORIZON_RATIO_TOL: f64 = 1e-6;

impl PlannerConfig {
    /// Reads, parses and validates a TOML file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Io { path: path.to_owned(), source })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Parse { reason, .. } => ConfigError::Parse { path: path.to_owned(), reason },
            ConfigError::Invalid { field, value, reason, .. } => {
                ConfigError::Invalid { field, value, reason, path: Some(path.to_owned()) }
            }
            other => other,
        })
    }

    /// Parses and validates TOML text (errors name the path `<string>`).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::from("<string>"),
            reason: toml_reason(text, &e),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML (to store next to a run's results), [resolved]
    /// (every task default written out).
    ///
    /// [resolved]: PlannerConfig::resolved
    pub fn to_toml_string(&self) -> String {
        // Every field is a number, bool, string, array or table: serialization cannot fail.
        toml::to_string(&self.clone().resolved())
            .unwrap_or_else(|e| format!("# config not serializable: {e}\n"))
    }

    /// The config with every value its task supplies made explicit: the `[cost]`
    /// weights and `[constraints]` bounds the file left out take the task's defaults.
    /// (Unresolved, they take them too, wherever they are read; resolved, a stored
    /// config says what ran whatever a later build's defaults.) An unknown task is
    /// left as it is, for [`PlannerConfig::validate`] to refuse.
    pub fn resolved(mut self) -> Self {
        if let Ok((weights, w)) = with_task!(&self.task.name, T => (T::COST_WEIGHTS, T::WORKSPACE)) {
            for &(name, value) in weights {
                self.cost.weights.entry(name.to_owned()).or_insert(value);
            }
            let k = &mut self.constraints;
            k.x_min.get_or_insert(w.x_min);
            k.x_max.get_or_insert(w.x_max);
            k.y_min.get_or_insert(w.y_min);
            k.y_max.get_or_insert(w.y_max);
        }
        self
    }

    /// Checks every field; call it again after changing fields (CLI overrides).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let p = &self.planner;
        check(p.n_samples >= 1, "planner.n_samples", p.n_samples, "must be at least 1")?;
        check(
            (1..=p.n_samples).contains(&p.n_elites),
            "planner.n_elites",
            p.n_elites,
            &format!("must be in 1..={} (planner.n_samples)", p.n_samples),
        )?;
        check(p.iterations >= 1, "planner.iterations", p.iterations, "must be at least 1")?;
        positive("planner.sigma_start", p.sigma_start)?;
        positive("planner.sigma_min", p.sigma_min)?;
        positive("planner.sigma_max", p.sigma_max)?;
        check(
            p.sigma_min <= p.sigma_max,
            "planner.sigma_min",
            p.sigma_min,
            &format!("must not exceed planner.sigma_max ({})", p.sigma_max),
        )?;
        check(
            (p.sigma_min..=p.sigma_max).contains(&p.sigma_start),
            "planner.sigma_start",
            p.sigma_start,
            &format!(
                "must lie in [planner.sigma_min, planner.sigma_max] = [{}, {}]",
                p.sigma_min, p.sigma_max
            ),
        )?;
        check(
            (0.0..=1.0).contains(&p.explore_fraction),
            "planner.explore_fraction",
            p.explore_fraction,
            "must lie in [0, 1]",
        )?;
        positive("planner.residual_limit", p.residual_limit)?;
        positive("planner.horizon_s", p.horizon_s)?;
        positive("planner.control_dt", p.control_dt)?;
        let task = &self.task.name;
        let control_dt = with_task!(task, T => T::CONTROL_DT).map_err(|_| ConfigError::Invalid {
            field: "task.name".into(),
            value: format!("{task:?}"),
            reason: format!("is not a registered task (known: {})", task_names().join(", ")),
            path: None,
        })?;
        // The task's control step is fixed (the push task: 4 physics steps of 5 ms).
        check(
            (p.control_dt - control_dt).abs() < 1e-12,
            "planner.control_dt",
            p.control_dt,
            &format!("is fixed by the task {task} at {control_dt} s"),
        )?;
        let ratio = p.horizon_s / p.control_dt;
        check(
            ratio >= 1.0 - HORIZON_RATIO_TOL && (ratio - ratio.round()).abs() <= HORIZON_RATIO_TOL * ratio,
            "planner.horizon_s",
            p.horizon_s,
            &format!("must be a whole multiple (>= 1) of planner.control_dt ({})", p.control_dt),
        )?;

        let c = &self.cost;
        non_negative("cost.eta", c.eta)?;
        match c.terminal {
            TerminalCost::Value | TerminalCost::TaskPlusValue => {
                let w = c.value_weight();
                check(w.is_finite() && w > 0.0, "cost.value_weight", w, "must be a finite number > 0")?;
                check(
                    c.value_file.is_some(),
                    "cost.value_file",
                    "(none)",
                    "terminal = \"value\" or \"task+value\" needs the learned value's file",
                )?;
            }
            TerminalCost::Task => {
                if let Some(w) = c.value_weight {
                    check(false, "cost.value_weight", w, "is set but cost.terminal is \"task\"")?;
                }
                if let Some(f) = &c.value_file {
                    check(false, "cost.value_file", f.display(), "is set but cost.terminal is \"task\"")?;
                }
            }
        }
        let known = with_task!(task, T => T::COST_WEIGHTS).expect("the task name was checked above");
        for (name, &value) in &c.weights {
            check(
                known.iter().any(|(k, _)| k == name),
                format!("cost.{name}"),
                value,
                &format!(
                    "is not a weight of the task {task} (its weights: eta, {})",
                    known.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
                ),
            )?;
            non_negative(format!("cost.{name}"), value)?;
        }

        let k = &self.constraints;
        positive("constraints.rho", k.rho)?;
        let w = self.workspace();
        finite("constraints.x_min", w.x_min)?;
        finite("constraints.x_max", w.x_max)?;
        finite("constraints.y_min", w.y_min)?;
        finite("constraints.y_max", w.y_max)?;
        let k = w;
        check(
            k.x_min < k.x_max,
            "constraints.x_min",
            k.x_min,
            &format!("must be below constraints.x_max ({})", k.x_max),
        )?;
        check(
            k.y_min < k.y_max,
            "constraints.y_min",
            k.y_min,
            &format!("must be below constraints.y_max ({})", k.y_max),
        )?;

        let r = &self.randomization;
        check(
            (1..=MAX_DOMAINS).contains(&r.domains),
            "randomization.domains",
            r.domains,
            &format!("must be in 1..={MAX_DOMAINS}"),
        )?;
        check(
            r.risk != RiskKind::Nominal || r.domains == 1,
            "randomization.risk",
            r.risk,
            &format!(
                "`nominal` plans in one nominal domain, but randomization.domains is {}; \
                 for D > 1 choose average, cvar, worst-case or exp-weight (--risk)",
                r.domains
            ),
        )?;
        check(
            r.cvar_beta.is_finite() && (0.0..1.0).contains(&r.cvar_beta),
            "randomization.cvar_beta",
            r.cvar_beta,
            "must lie in [0, 1)",
        )?;
        non_negative("randomization.exp_alpha", r.exp_alpha)?;
        scale_range("randomization.mass_range", r.mass_range)?;
        scale_range("randomization.friction_range", r.friction_range)?;

        let bytes = self.plan_buffer_bytes();
        // Blame the horizon when N is no larger than the default: then T is what grew.
        let (field, value) = if p.n_samples <= PlannerSection::default().n_samples {
            ("planner.horizon_s", p.horizon_s.to_string())
        } else {
            ("planner.n_samples", p.n_samples.to_string())
        };
        check(
            bytes <= PLAN_BUFFER_BUDGET_BYTES,
            field,
            value,
            &format!(
                "the buffers of one plan step would need {bytes} bytes (N x T x 7 f32 samples, \
                 and per domain N costs and violations), above the budget of {PLAN_BUFFER_BUDGET_BYTES} bytes; \
                 lower planner.n_samples or planner.horizon_s"
            ),
        )?;

        positive("episode.duration_s", self.episode.duration_s)?;
        let delay = self.episode.plan_delay_ms;
        check(delay.is_finite() && delay >= 0.0, "episode.plan_delay_ms", delay, "must be a number >= 0")?;
        check(
            delay == 0.0 || self.episode.clock == Clock::Wall,
            "episode.plan_delay_ms",
            delay,
            "delays plans on the wall clock only; set episode.clock = \"wall\" (--clock wall)",
        )?;
        check(
            self.episode.duration_s >= p.control_dt * (1.0 - 1e-9),
            "episode.duration_s",
            self.episode.duration_s,
            &format!("must be at least one control step ({} s)", p.control_dt),
        )?;
        check(
            self.runtime.worker_deadline_ms >= 1,
            "runtime.worker_deadline_ms",
            self.runtime.worker_deadline_ms,
            "must be at least 1",
        )?;
        let w = self.runtime.workers_per_domain;
        check(
            w >= 1 && w * r.domains <= MAX_DOMAINS,
            "runtime.workers_per_domain",
            w,
            &format!("must be at least 1, with domains x workers_per_domain at most {MAX_DOMAINS}"),
        )?;
        check(
            w <= p.n_samples,
            "runtime.workers_per_domain",
            w,
            &format!("each worker needs at least one of the {} samples (planner.n_samples)", p.n_samples),
        )?;
        if self.runtime.backend == BackendKind::Zenoh {
            let rt = &self.runtime;
            check(
                !rt.zenoh_listen.is_empty() || !rt.zenoh_connect.is_empty() || rt.zenoh_config.is_some(),
                "runtime.zenoh_listen",
                "[]",
                "the zenoh backend needs an endpoint: runtime.zenoh_listen, runtime.zenoh_connect or runtime.zenoh_config",
            )?;
            for (field, endpoints) in
                [("runtime.zenoh_listen", &rt.zenoh_listen), ("runtime.zenoh_connect", &rt.zenoh_connect)]
            {
                for e in endpoints {
                    let reason = pgcem_zenoh::check_endpoint(e).err().map(|m| m.to_string());
                    check(reason.is_none(), field, e, reason.as_deref().unwrap_or_default())?;
                }
            }
        }
        Ok(())
    }

    /// Bytes of the per-step buffers that grow with N, T and D: the N x T x 7 `f32`
    /// samples (held by the controller and, once more, by the shared-memory pool or
    /// a worker) and per domain the N costs and violations (`f64`), plus the
    /// aggregated J, C and scores. Saturates instead of overflowing.
    pub fn plan_buffer_bytes(&self) -> u64 {
        let n = self.planner.n_samples as u64;
        let t = ((self.planner.horizon_s / self.planner.control_dt).round().max(1.0)) as u64;
        let d = self.randomization.domains.max(1) as u64;
        let action_dim = with_task!(&self.task.name, T => T::ACTION_DIM).unwrap_or(0) as u64;
        let samples = n.saturating_mul(t).saturating_mul(action_dim * 4);
        let per_sample = n.saturating_mul(8 * (2 * d + 3));
        samples.saturating_mul(2).saturating_add(per_sample)
    }

    /// T: control steps per rollout.
    pub fn horizon_steps(&self) -> usize {
        // validate() guarantees a positive whole ratio; max(1) keeps unvalidated configs usable.
        ((self.planner.horizon_s / self.planner.control_dt).round() as usize).max(1)
    }

    /// Whether samples are ranked by the feasibility-aware score of Eq. (14).
    pub fn constraint_scoring(&self) -> bool {
        self.planner.controller == ControllerKind::PgCcem || self.constraints.enabled
    }

    /// The workspace of Eq. (20): the file's bounds, the task's where it sets none.
    /// (An unknown task, refused by [`PlannerConfig::validate`], has no default: NaN.)
    pub fn workspace(&self) -> Workspace {
        let k = &self.constraints;
        let d = with_task!(&self.task.name, T => T::WORKSPACE).unwrap_or(Workspace {
            x_min: f64::NAN,
            x_max: f64::NAN,
            y_min: f64::NAN,
            y_max: f64::NAN,
        });
        Workspace {
            x_min: k.x_min.unwrap_or(d.x_min),
            x_max: k.x_max.unwrap_or(d.x_max),
            y_min: k.y_min.unwrap_or(d.y_min),
            y_max: k.y_max.unwrap_or(d.y_max),
        }
    }

    /// The task's `[cost]` weights in its order: the file's, the task's defaults for
    /// the rest.
    pub fn cost_weights<T: PlantTask>(&self) -> Vec<f64> {
        T::COST_WEIGHTS
            .iter()
            .map(|&(name, default)| *self.cost.weights.get(name).unwrap_or(&default))
            .collect()
    }

    /// What every rollout needs to compute J and C besides the KL weight (`cost.eta`):
    /// the task's parameter block, which travels with each batch.
    pub fn task_params<T: PlantTask>(&self) -> TaskParams {
        T::task_params(&self.cost_weights::<T>(), &self.workspace())
    }

    /// What the controllers need to know of the task `T`: its action length, its
    /// parameters and its domain parameters with their ranges (those of
    /// `[randomization]` for `mass_scale` and `friction_scale`, the declared ones else).
    pub fn task_spec<T: PlantTask>(&self) -> TaskSpec {
        let r = &self.randomization;
        let range = |p: &pgcem_worker::task::DomainParamSpec| match p.name {
            "mass_scale" => r.mass_range,
            "friction_scale" => r.friction_range,
            _ => p.range,
        };
        TaskSpec {
            action_dim: T::ACTION_DIM,
            params: self.task_params::<T>(),
            domain: DomainSpec {
                names: T::DOMAIN_PARAMS.iter().map(|p| p.name).collect(),
                nominal: T::DOMAIN_PARAMS.iter().map(|p| p.nominal).collect(),
                ranges: T::DOMAIN_PARAMS.iter().map(range).collect(),
            },
        }
    }

    /// The aggregator A of Section III-D selected by `[randomization]`.
    pub fn risk_aggregator(&self) -> RiskAggregator {
        let r = &self.randomization;
        match r.risk {
            RiskKind::Nominal => RiskAggregator::Nominal,
            RiskKind::Average => RiskAggregator::Average,
            RiskKind::WorstCase => RiskAggregator::WorstCase,
            RiskKind::Cvar => RiskAggregator::Cvar { beta: r.cvar_beta },
            RiskKind::ExpWeight => RiskAggregator::ExpWeight { alpha: r.exp_alpha },
        }
    }
}

fn check(
    ok: bool,
    field: impl Into<String>,
    value: impl fmt::Display,
    reason: &str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason: reason.to_owned(),
            path: None,
        })
    }
}

fn finite(field: &'static str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite(), field, v, "must be a finite number")
}

fn positive(field: &'static str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v > 0.0, field, v, "must be a finite number > 0")
}

fn non_negative(field: impl Into<String>, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v >= 0.0, field, v, "must be a finite number >= 0")
}

fn scale_range(field: &'static str, r: [f64; 2]) -> Result<(), ConfigError> {
    check(
        r[0].is_finite() && r[1].is_finite() && r[0] > 0.0 && r[0] <= r[1],
        field,
        format!("[{}, {}]", r[0], r[1]),
        "must be [low, high] with 0 < low <= high",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml")
    }

    /// Parses `base` with `extra` TOML lines appended into the right section.
    fn with(section: &str, line: &str) -> Result<PlannerConfig, ConfigError> {
        PlannerConfig::from_toml_str(&format!("[{section}]\n{line}\n"))
    }

    fn invalid_field(r: Result<PlannerConfig, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn shipped_file_loads_and_equals_default() {
        let cfg = PlannerConfig::load(shipped_path()).expect("configs/default.toml must load");
        assert_eq!(cfg.clone().resolved(), PlannerConfig::default().resolved());
        // and it writes out every value of the push task
        assert_eq!(cfg, PlannerConfig::default().resolved());
    }

    #[test]
    fn defaults_are_table_one() {
        let cfg = PlannerConfig::default();
        cfg.validate().unwrap();
        assert_eq!(cfg.planner.n_samples, 96);
        assert_eq!(cfg.planner.n_elites, 8);
        assert_eq!(cfg.planner.iterations, 1);
        assert_eq!(cfg.planner.sigma_start, 0.1);
        assert_eq!(cfg.horizon_steps(), 25);
        let c = pgcem_worker::task::push::params::CostParams::decode(
            &cfg.task_params::<pgcem_worker::task::push::PushModel>(),
        )
        .unwrap();
        assert_eq!((c.w_pos, c.w_grip, c.w_ori, cfg.cost.eta), (10.0, 5.0, 1.0, 0.01));
        assert_eq!(c.workspace, Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 });
        assert!(!cfg.constraint_scoring());
    }

    #[test]
    fn empty_file_is_default_and_round_trips() {
        let cfg = PlannerConfig::from_toml_str("").unwrap();
        assert_eq!(cfg, PlannerConfig::default());
        let mut other = cfg.clone();
        other.randomization.seed = Some(7);
        other.randomization.domains = 4;
        other.randomization.risk = RiskKind::Cvar;
        let back = PlannerConfig::from_toml_str(&other.to_toml_string()).unwrap();
        assert_eq!(back, other.resolved());
    }

    #[test]
    fn partial_file_overrides_only_its_fields() {
        let cfg = PlannerConfig::from_toml_str(
            "[planner]\ncontroller = \"pg-ccem\"\nn_samples = 32\n[randomization]\ndomains = 4\nrisk = \"cvar\"\ncvar_beta = 0.75\n",
        )
        .unwrap();
        assert_eq!(cfg.planner.controller, ControllerKind::PgCcem);
        assert_eq!(cfg.planner.n_samples, 32);
        assert_eq!(cfg.planner.n_elites, 8);
        assert!(cfg.constraint_scoring());
        assert_eq!(cfg.risk_aggregator(), RiskAggregator::Cvar { beta: 0.75 });
    }

    #[test]
    fn the_terminal_value_is_off_by_default_and_checked_when_on() {
        let d = PlannerConfig::default();
        assert_eq!((d.cost.terminal, d.cost.value_weight()), (TerminalCost::Task, 0.0));
        // the default stores no terminal keys (stored configs of earlier runs stay the same)
        let stored = toml::to_string(&d).unwrap();
        assert!(!stored.contains("terminal") && !stored.contains("value_"), "{stored}");
        let on = PlannerConfig::from_toml_str(
            "[cost]\nterminal = \"value\"\nvalue_file = \"v.safetensors\"\nvalue_weight = 2.5\n",
        )
        .unwrap();
        assert_eq!(on.cost.value_weight(), 2.5);
        let unit =
            PlannerConfig::from_toml_str("[cost]\nterminal = \"value\"\nvalue_file = \"v.safetensors\"\n")
                .unwrap();
        assert_eq!(unit.cost.value_weight(), 1.0);
        let sum = PlannerConfig::from_toml_str(
            "[cost]\nterminal = \"task+value\"\nvalue_file = \"v.safetensors\"\nvalue_weight = 0.5\n",
        )
        .unwrap();
        assert_eq!((sum.cost.terminal, sum.cost.value_weight()), (TerminalCost::TaskPlusValue, 0.5));
        assert!(toml::to_string(&sum).unwrap().contains("terminal = \"task+value\""));
        assert_eq!(invalid_field(with("cost", "terminal = \"task+value\"")), "cost.value_file");
        assert_eq!(invalid_field(with("cost", "terminal = \"value\"")), "cost.value_file");
        assert_eq!(invalid_field(with("cost", "value_weight = 2.0")), "cost.value_weight");
        assert_eq!(invalid_field(with("cost", "value_file = \"v.safetensors\"")), "cost.value_file");
        let negative = "terminal = \"value\"\nvalue_file = \"v\"\nvalue_weight = -1.0";
        assert_eq!(invalid_field(with("cost", negative)), "cost.value_weight");
        // the cost weights of the task are still checked beside the new keys
        assert_eq!(invalid_field(with("cost", "w_nonsense = 1.0")), "cost.w_nonsense");
    }

    #[test]
    fn enum_spellings_round_trip() {
        for k in ControllerKind::ALL {
            assert_eq!(k.to_string().parse::<ControllerKind>().unwrap(), *k);
        }
        for k in RiskKind::ALL {
            assert_eq!(k.to_string().parse::<RiskKind>().unwrap(), *k);
        }
        assert_eq!("pg-ccem".parse::<ControllerKind>().unwrap(), ControllerKind::PgCcem);
        assert_eq!("worst-case".parse::<RiskKind>().unwrap(), RiskKind::WorstCase);
        assert_eq!("exp-weight".parse::<RiskKind>().unwrap(), RiskKind::ExpWeight);
        assert_eq!("iceoryx2".parse::<BackendKind>().unwrap(), BackendKind::Iceoryx2);
        assert_eq!("stop".parse::<WorkerLossPolicy>().unwrap(), WorkerLossPolicy::Stop);
        let err = "mppi".parse::<ControllerKind>().unwrap_err();
        assert!(err.to_string().contains("mppi") && err.to_string().contains("pg-ccem"), "{err}");
    }

    #[test]
    fn unknown_names_are_parse_errors_naming_the_value() {
        for (section, line, needle) in [
            ("planner", "controller = \"mppi\"", "mppi"),
            ("randomization", "risk = \"median\"", "median"),
            ("runtime", "backend = \"tcp\"", "tcp"),
            ("runtime", "on_worker_loss = \"retry\"", "retry"),
            ("planner", "n_sample = 96", "n_sample"),
            ("nonsense", "x = 1", "nonsense"),
        ] {
            match with(section, line) {
                Err(ConfigError::Parse { reason, .. }) => {
                    assert!(reason.contains(needle), "{line}: {reason}");
                    assert!(!reason.contains('\n'), "one line: {reason}");
                    assert!(reason.starts_with("line ") && reason.contains(", column "), "{reason}");
                }
                other => panic!("{line}: expected a parse error, got {other:?}"),
            }
        }
    }

    #[test]
    fn bad_planner_fields_are_named() {
        assert_eq!(invalid_field(with("planner", "n_samples = 0")), "planner.n_samples");
        assert_eq!(invalid_field(with("planner", "n_elites = 0")), "planner.n_elites");
        assert_eq!(invalid_field(with("planner", "n_samples = 8\nn_elites = 9")), "planner.n_elites");
        assert_eq!(invalid_field(with("planner", "iterations = 0")), "planner.iterations");
        assert_eq!(invalid_field(with("planner", "sigma_start = -0.1")), "planner.sigma_start");
        assert_eq!(invalid_field(with("planner", "sigma_min = -0.01")), "planner.sigma_min");
        assert_eq!(invalid_field(with("planner", "sigma_max = nan")), "planner.sigma_max");
        assert_eq!(invalid_field(with("planner", "sigma_min = 0.3\nsigma_max = 0.2")), "planner.sigma_min");
        assert_eq!(invalid_field(with("planner", "sigma_start = 0.9")), "planner.sigma_start");
        assert_eq!(invalid_field(with("planner", "explore_fraction = 1.5")), "planner.explore_fraction");
        assert_eq!(invalid_field(with("planner", "residual_limit = 0.0")), "planner.residual_limit");
        assert_eq!(invalid_field(with("planner", "horizon_s = 0.0")), "planner.horizon_s");
        assert_eq!(invalid_field(with("planner", "control_dt = -0.02")), "planner.control_dt");
        assert_eq!(invalid_field(with("planner", "horizon_s = 0.51")), "planner.horizon_s");
        assert_eq!(invalid_field(with("planner", "horizon_s = 0.01")), "planner.horizon_s");
        assert!(with("planner", "horizon_s = 0.06").is_ok(), "0.06/0.02 is 3 up to rounding");
        assert_eq!(invalid_field(with("planner", "control_dt = 0.01")), "planner.control_dt");
    }

    #[test]
    fn bad_cost_and_constraint_fields_are_named() {
        assert_eq!(invalid_field(with("cost", "w_pos = -1.0")), "cost.w_pos");
        assert_eq!(invalid_field(with("cost", "w_grip = inf")), "cost.w_grip");
        assert_eq!(invalid_field(with("cost", "w_ori = -1.0")), "cost.w_ori");
        assert_eq!(invalid_field(with("cost", "eta = -0.01")), "cost.eta");
        assert_eq!(invalid_field(with("cost", "terminal_weight = -1.0")), "cost.terminal_weight");
        assert_eq!(invalid_field(with("cost", "approach_offset = -0.1")), "cost.approach_offset");
        assert_eq!(invalid_field(with("constraints", "rho = 0.0")), "constraints.rho");
        assert_eq!(invalid_field(with("constraints", "x_min = 0.8")), "constraints.x_min");
        assert_eq!(invalid_field(with("constraints", "y_max = -0.6")), "constraints.y_min");
        assert_eq!(invalid_field(with("constraints", "x_max = inf")), "constraints.x_max");
    }

    #[test]
    fn bad_randomization_fields_are_named() {
        assert_eq!(
            invalid_field(with("randomization", "domains = 0\nrisk = \"average\"")),
            "randomization.domains"
        );
        let too_many = format!("domains = {}\nrisk = \"average\"", MAX_DOMAINS + 1);
        assert_eq!(invalid_field(with("randomization", &too_many)), "randomization.domains");
        assert_eq!(invalid_field(with("randomization", "domains = 4")), "randomization.risk");
        assert_eq!(invalid_field(with("randomization", "cvar_beta = 1.0")), "randomization.cvar_beta");
        assert_eq!(invalid_field(with("randomization", "cvar_beta = -0.1")), "randomization.cvar_beta");
        assert_eq!(invalid_field(with("randomization", "exp_alpha = -1.0")), "randomization.exp_alpha");
        assert_eq!(
            invalid_field(with("randomization", "mass_range = [2.0, 0.5]")),
            "randomization.mass_range"
        );
        assert_eq!(
            invalid_field(with("randomization", "friction_range = [0.0, 1.0]")),
            "randomization.friction_range"
        );
        assert!(with("randomization", "domains = 4\nrisk = \"worst-case\"").is_ok());
        assert!(with("randomization", "domains = 1\nrisk = \"average\"").is_ok());
    }

    #[test]
    fn sizes_beyond_the_buffer_budget_are_refused_with_the_bytes_needed() {
        let e = with("planner", "n_samples = 10000000").unwrap_err();
        assert!(matches!(&e, ConfigError::Invalid { field, .. } if field == "planner.n_samples"), "{e}");
        // 1e7 x 25 x 7 x 4 bytes of samples, twice, plus 8 (2 + 3) bytes per sample
        assert!(e.to_string().contains("14400000000 bytes"), "{e}");
        assert_eq!(PlannerConfig::default().plan_buffer_bytes(), 2 * 96 * 25 * 7 * 4 + 96 * 8 * 5);
        assert!(with("planner", "n_samples = 100000").is_ok(), "a large but affordable N is fine");
        let huge = format!("n_samples = {}", u64::MAX);
        assert!(with("planner", &huge).is_err(), "no overflow");
    }

    #[test]
    fn bad_episode_and_runtime_fields_are_named() {
        assert_eq!(invalid_field(with("episode", "duration_s = 0.0")), "episode.duration_s");
        assert_eq!(invalid_field(with("episode", "duration_s = 0.001")), "episode.duration_s");
        assert!(with("episode", "duration_s = 0.02").is_ok(), "one control step");
        assert_eq!(
            invalid_field(with("episode", "plan_delay_ms = 50.0")),
            "episode.plan_delay_ms",
            "lock-step"
        );
        assert_eq!(
            invalid_field(with("episode", "clock = \"wall\"\nplan_delay_ms = -1.0")),
            "episode.plan_delay_ms"
        );
        assert!(with("episode", "clock = \"wall\"\nplan_delay_ms = 50.0").is_ok());
        assert_eq!(invalid_field(with("runtime", "worker_deadline_ms = 0")), "runtime.worker_deadline_ms");
        assert_eq!(invalid_field(with("runtime", "workers_per_domain = 0")), "runtime.workers_per_domain");
        // D = 1 by default: 17 workers exceed the 16 a run has.
        assert_eq!(invalid_field(with("runtime", "workers_per_domain = 17")), "runtime.workers_per_domain");
    }

    #[test]
    fn a_lock_step_config_is_stored_as_before_the_wall_clock_and_a_wall_one_says_so() {
        let lock_step = PlannerConfig::default().to_toml_string();
        assert!(!lock_step.contains("clock") && !lock_step.contains("plan_delay_ms"), "{lock_step}");
        let wall = with("episode", "clock = \"wall\"\nplan_delay_ms = 30.0").unwrap();
        let text = wall.to_toml_string();
        assert!(text.contains("clock = \"wall\"") && text.contains("plan_delay_ms = 30.0"), "{text}");
        assert_eq!(PlannerConfig::from_toml_str(&text).unwrap(), wall.resolved());
    }

    #[test]
    fn errors_read_well() {
        let e = with("planner", "n_samples = 8\nn_elites = 9").unwrap_err().to_string();
        assert_eq!(e, "invalid config: planner.n_elites = 9: must be in 1..=8 (planner.n_samples)");
        let missing = PlannerConfig::load("/nonexistent/pgcem.toml").unwrap_err().to_string();
        assert!(missing.contains("/nonexistent/pgcem.toml"), "{missing}");
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, "[planner]\nn_samples = 0\n").unwrap();
        let e = PlannerConfig::load(&file).unwrap_err().to_string();
        assert_eq!(
            e,
            format!("invalid config file {}: planner.n_samples = 0: must be at least 1", file.display())
        );
    }
}
