//! `pgcem replay DIR/plan.mcap --step K`: re-plans step K of a logged episode
//! from what the log holds and checks that it gives the logged action bit for bit.
//!
//! Inputs, all from the log: the effective config and its checksum, the seed and
//! the engine version (`/episode/setup`); per step the full state x0, the prior's
//! action mu_pi(x0), the controller's warm-start distribution before the step
//! (mean, std, step of the last update) and the seeds of the sample and domain
//! streams (`/plan/replay`). The policy file must be the episode's (its checksum
//! is compared); the scene is loaded from the logged object. Rollouts run
//! in-process: the iceoryx2 backend computes the same costs bit for bit, so
//! steps of either backend replay. A step that missed a domain's results (a late
//! or lost worker) cannot be replayed: replay would evaluate every domain.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::with_task;

use crate::backend::in_process::InProcessBackend;
use crate::config::PlannerConfig;
use crate::controller::{build_controller, PlanContext};
use crate::mcap_log::{
    read_log, McapLogError, ReplayRecord, SetupRecord, TOPIC_REPLAY, TOPIC_SETUP, TOPIC_STEP,
};

/// Why a step cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Read(#[from] McapLogError),
    #[error("{path} lacks {what}, which replay needs (logs written before replay support do not have it)")]
    Missing { path: PathBuf, what: String },
    #[error("{path} has no plan step {step} ({})", held_steps(.have))]
    NoStep { path: PathBuf, step: u64, have: Vec<u64> },
    #[error("{path}: a {topic} message is malformed: {reason}")]
    Malformed { path: PathBuf, topic: &'static str, reason: String },
    #[error("the logged config does not match its checksum {logged} (found {found}): the log was altered")]
    ConfigChecksum { logged: String, found: String },
    #[error("the episode ran with the policy of checksum {logged}; {path} has {found}: pass the episode's --policy")]
    PolicyMismatch { path: PathBuf, logged: String, found: String },
    #[error(
        "plan step {step} was planned without the results of domains {domains:?} (a late or lost worker); \
         replay evaluates every domain, so it cannot reproduce that step"
    )]
    MissedDomains { step: u64, domains: Vec<usize> },
    #[error("cannot replay: {0}")]
    Setup(String),
}

/// "it holds steps 0 to 4" for a lock-step log of 5 plan steps; a wall-clock log
/// plans for some steps only: "it holds plan steps 1, 35, 48".
fn held_steps(have: &[u64]) -> String {
    const SHOWN: usize = 8;
    let contiguous = have.iter().enumerate().all(|(i, &s)| s == i as u64);
    match have {
        [] => "it holds no plan step".into(),
        [only] => format!("it holds step {only} only"),
        [.., last] if contiguous => format!("it holds steps 0 to {last}"),
        _ => {
            let shown: Vec<String> = have.iter().take(SHOWN).map(u64::to_string).collect();
            let more =
                if have.len() > SHOWN { format!(", ... ({} in all)", have.len()) } else { String::new() };
            format!("it holds plan steps {}{more}", shown.join(", "))
        }
    }
}

/// The result of a replay.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayOutcome {
    pub step: u64,
    pub logged: Vec<f64>,
    pub replayed: Vec<f64>,
    /// Engine that wrote the log, if it differs from this one.
    pub other_engine: Option<String>,
}

impl ReplayOutcome {
    /// Whether every component is bit-identical.
    pub fn identical(&self) -> bool {
        self.logged.iter().zip(&self.replayed).all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

/// The engine version a log records: what decides whether a replay can be bit-exact.
pub fn engine_version() -> String {
    format!(
        "pgcem {} (protocol v{}, {})",
        env!("CARGO_PKG_VERSION"),
        pgcem_protocol::PROTOCOL_VERSION,
        pgcem_worker::engine()
    )
}

/// 64-bit FNV-1a of `bytes`, hex: a checksum of logged text (not a security measure).
pub fn checksum_hex(bytes: &[u8]) -> String {
    let mut hash = pgcem_worker::checksum::Fnv1a::default();
    hash.update(bytes);
    format!("{:016x}", hash.finish())
}

fn parse<T: serde::de::DeserializeOwned>(
    path: &Path,
    topic: &'static str,
    json: serde_json::Value,
) -> Result<T, ReplayError> {
    serde_json::from_value(json).map_err(|e| ReplayError::Malformed {
        path: path.to_owned(),
        topic,
        reason: e.to_string(),
    })
}

/// Re-plans step `step` of the log at `mcap`; `policy` overrides the shipped default.
pub fn replay_step(
    mcap: &Path,
    step: u64,
    policy: Option<&Path>,
    threads: usize,
) -> Result<ReplayOutcome, ReplayError> {
    let log = read_log(mcap, None)?;
    let missing = |what: &str| ReplayError::Missing { path: mcap.to_owned(), what: what.to_owned() };
    let mut setup: Option<SetupRecord> = None;
    let (mut record, mut logged, mut steps) = (None, None, Vec::new());
    for m in log.messages {
        match m.topic.as_str() {
            TOPIC_SETUP => setup = Some(parse(mcap, TOPIC_SETUP, m.json)?),
            TOPIC_REPLAY if m.json["step"] == step => {
                record = Some(parse::<ReplayRecord>(mcap, TOPIC_REPLAY, m.json)?)
            }
            TOPIC_STEP => {
                steps.extend(m.json["step"].as_u64());
                if m.json["step"] == step {
                    logged = Some(m.json);
                }
            }
            _ => {}
        }
    }
    let setup =
        setup.ok_or_else(|| missing("the episode setup (/episode/setup: config, seed, engine version)"))?;
    let Some(logged) = logged else {
        return Err(ReplayError::NoStep { path: mcap.to_owned(), step, have: steps });
    };
    let record = record.ok_or_else(|| {
        missing(&format!("the inputs of plan step {step} (/plan/replay: x0, warm start, seeds)"))
    })?;
    let logged_action: Vec<f64> = parse(mcap, TOPIC_STEP, logged["control"].clone())?;
    if !record.missing_domains.is_empty() {
        return Err(ReplayError::MissedDomains { step, domains: record.missing_domains });
    }

    let found = checksum_hex(setup.config_toml.as_bytes());
    if found != setup.config_checksum {
        return Err(ReplayError::ConfigChecksum { logged: setup.config_checksum, found });
    }
    let cfg = PlannerConfig::from_toml_str(&setup.config_toml)
        .map_err(|e| ReplayError::Setup(format!("the logged config does not load: {e}")))?;
    let task = setup.task.clone();
    with_task!(&task, T => replan::<T>(mcap, step, policy, threads, setup, record, cfg, logged_action))
        .map_err(|e| ReplayError::Setup(e.to_string()))?
}

/// [`replay_step`] on the logged task `T`, once the log is read and checked.
#[allow(clippy::too_many_arguments)]
fn replan<T: PlantTask>(
    mcap: &Path,
    step: u64,
    policy: Option<&Path>,
    threads: usize,
    setup: SetupRecord,
    record: ReplayRecord,
    cfg: PlannerConfig,
    logged_action: Vec<f64>,
) -> Result<ReplayOutcome, ReplayError> {
    let missing = |what: &str| ReplayError::Missing { path: mcap.to_owned(), what: what.to_owned() };
    let object: ObjectSpec = setup.object.parse().unwrap_or_else(|never| match never {});
    let nominal = Arc::new(
        T::load(&object).map_err(|e| ReplayError::Setup(format!("loading the {object} scene: {e}")))?,
    );
    if nominal.state_len() != setup.state_len || record.x0.len() != setup.state_len {
        return Err(ReplayError::Setup(format!(
            "the {object} scene has a state of {} values, the log's x0 has {} (another scene file?)",
            nominal.state_len(),
            record.x0.len()
        )));
    }
    let prior = match &setup.policy_checksum {
        None => None,
        Some(logged_sum) => {
            let path = policy.map(Path::to_path_buf).or_else(T::default_prior).unwrap_or_default();
            let p = pgcem_worker::task::prior::load_task_prior::<T>(&path)
                .map_err(|e| ReplayError::Setup(e.to_string()))?;
            let found = format!("{:016x}", p.checksum());
            if &found != logged_sum {
                return Err(ReplayError::PolicyMismatch { path, logged: logged_sum.clone(), found });
            }
            Some(Arc::new(p) as Arc<dyn Prior>)
        }
    };

    let mut controller = build_controller(&cfg, &cfg.task_spec::<T>(), setup.seed);
    controller.reset(setup.seed);
    if controller.uses_prior() && record.prior_action.is_none() {
        return Err(missing(&format!("the prior action mu_pi(x0) of plan step {step}")));
    }
    if let Some(warm) = &record.warm_start {
        controller.restore_warm_start(warm).map_err(|e| ReplayError::Setup(e.to_string()))?;
    } else if controller.warm_start().is_some() {
        return Err(missing(&format!("the warm-start distribution of plan step {step}")));
    }
    let value = crate::terminal_value::load_terminal_value::<T>(&cfg).map_err(ReplayError::Setup)?;
    let mut backend = InProcessBackend::new(nominal, prior, threads)
        .map_err(|e| ReplayError::Setup(e.to_string()))?
        .with_value(value);
    // The logged f64 is the f32 action widened: narrowing gives it back exactly.
    let prior_action: Option<Vec<f32>> = record.prior_action.map(|a| a.iter().map(|&v| v as f32).collect());
    let out = controller
        .plan(&PlanContext { step, x0: &record.x0, prior_action: prior_action.as_deref() }, &mut backend)
        .map_err(|e| ReplayError::Setup(format!("re-planning step {step}: {e}")))?;
    let engine = engine_version();
    Ok(ReplayOutcome {
        step,
        logged: logged_action,
        replayed: out.action.iter().map(|&a| f64::from(a)).collect(),
        other_engine: (setup.engine != engine).then_some(setup.engine),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_is_fnv1a() {
        assert_eq!(checksum_hex(b""), "cbf29ce484222325");
        assert_eq!(checksum_hex(b"a"), "af63dc4c8601ec8c");
    }
}
