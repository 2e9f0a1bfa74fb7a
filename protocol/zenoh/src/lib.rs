//! The Zenoh transport of pgcem: the same planner and workers as over iceoryx2,
//! with the workers on any hosts that reach the planner over TCP (or QUIC/TLS
//! with the crate's features), through Zenoh's peer-to-peer links or its routers.
//!
//! # Key layout (all under `pgcem/<run id>/`, so two runs on one network never mix)
//! | key expression                      | what                                       | from -> to |
//! |-------------------------------------|--------------------------------------------|------------|
//! | `pgcem/<run>/plan`                  | plan frames ([`pgcem_protocol::frame`])    | planner -> every worker |
//! | `pgcem/<run>/result/<slot>`         | result frames                              | worker of slot -> planner |
//! | `pgcem/<run>/alive/planner/<pid>`   | liveliness token of the planner            | |
//! | `pgcem/<run>/alive/worker-<slot>/<pid>` | liveliness token of a worker           | |
//! | `pgcem/<run>/bye/worker-<slot>/<pid>`   | a worker's clean exit, just before it leaves | worker -> planner |
//! | `pgcem/<run>/plant/...`             | a plant in another process ([`plant`])      | |
//!
//! A worker slot is `domain * W + shard`, as over iceoryx2. Plans are published
//! with congestion control `Drop` (a worker that stops reading never stalls the
//! planner; it only misses batches), results with `Block`. Inside a run, the
//! planner's random run nonce (in every header) keeps two planners that share a
//! run id by mistake apart, as over iceoryx2.
//!
//! # Presence
//! A liveliness token lives as long as its session: it disappears when the process
//! exits, is SIGKILLed (its TCP link closes), or its host stops answering (after
//! the session lease, 10 s by default). A worker that leaves cleanly says `bye`
//! first, so the planner can tell an exit ([`Presence::Absent`](pgcem_protocol::transport::Presence::Absent)) from a death
//! ([`Presence::Dead`](pgcem_protocol::transport::Presence::Dead)); workers end when the planner's token goes.
//! A token that went while its owner was silent only because the other side was
//! paused is given [`REJOIN`] to come back ([`silence`]): a planner stopped for
//! longer than the lease goes on with the same workers.
//!
//! # Sessions
//! [`ZenohOptions`] builds the session config: peer mode, multicast scouting off
//! (explicit endpoints only: closed networks, and no stray peer joins a run), the
//! `listen` and `connect` endpoints given and no other (a worker given only
//! `--connect` opens no listening socket); or a full Zenoh config file (routers,
//! TLS, ...) with the endpoints added to it. Connections are retried in the
//! background, so start order does not matter.

mod planner;
pub mod plant;
mod silence;
mod slots;
mod worker;

pub use planner::ZenohPlanner;
pub use silence::REJOIN;
pub use worker::{ZenohPlan, ZenohWorker};

use std::path::PathBuf;

use pgcem_protocol::ipc::RunId;
use pgcem_protocol::transport::TransportError;
use zenoh::Wait;

/// The default TCP port of a pgcem planner (Zenoh's own default port).
pub const DEFAULT_PORT: u16 = 7447;

/// Where a session listens and what it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ZenohOptions {
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447` (the planner's usual role).
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/planner-host:7447` or a router's.
    pub connect: Vec<String>,
    /// A Zenoh config file (JSON5) to start from instead of pgcem's defaults.
    pub config_file: Option<PathBuf>,
}

/// Errors of the Zenoh transport.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("zenoh {what} failed: {detail}")]
    Zenoh { what: String, detail: String },
}

impl ZenohError {
    fn zenoh(what: impl Into<String>, detail: impl core::fmt::Display) -> Self {
        ZenohError::Zenoh { what: what.into(), detail: detail.to_string() }
    }
}

impl From<ZenohError> for TransportError {
    fn from(e: ZenohError) -> Self {
        TransportError::Failed(e.to_string())
    }
}

impl ZenohOptions {
    /// The Zenoh session config these options describe.
    pub fn config(&self) -> Result<zenoh::Config, ZenohError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| ZenohError::Config(format!("cannot load {}: {e}", path.display())))?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", "\"peer\"")?;
                set(&mut c, "scouting/multicast/enabled", "false")?;
                c
            }
        };
        for endpoint in self.listen.iter().chain(&self.connect) {
            check_endpoint(endpoint)?;
        }
        // Without a config file a session listens on the endpoints given and on no
        // other: Zenoh's own default (a peer listening on every interface, on a
        // random port) would open a port per worker that nobody asked for.
        if !self.listen.is_empty() || self.config_file.is_none() {
            set(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        Ok(config)
    }

    fn open(&self) -> Result<zenoh::Session, ZenohError> {
        let config = self.config()?;
        zenoh::open(config).wait().map_err(|e| {
            let hint = if e.to_string().contains("Address already in use") {
                " (another planner on this port? give another --listen port)"
            } else {
                ""
            };
            ZenohError::zenoh(format!("opening a session ({}){hint}", self.describe()), e)
        })
    }

    /// "listening on ..., connecting to ...", for messages.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if !self.listen.is_empty() {
            parts.push(format!("listening on {}", self.listen.join(", ")));
        }
        if !self.connect.is_empty() {
            parts.push(format!("connecting to {}", self.connect.join(", ")));
        }
        if let Some(path) = &self.config_file {
            parts.push(format!("config {}", path.display()));
        }
        if parts.is_empty() {
            "no endpoint".into()
        } else {
            parts.join(", ")
        }
    }
}

/// The endpoint a process on this host connects to for a listen endpoint: a
/// wildcard host (`0.0.0.0`, `[::]`) becomes loopback; `tcp/0.0.0.0:7447` ->
/// `tcp/127.0.0.1:7447`.
pub fn on_loopback(listen: &str) -> String {
    let Some((proto, addr)) = listen.split_once('/') else { return listen.to_owned() };
    let addr = if let Some(port) = addr.strip_prefix("0.0.0.0:") {
        format!("127.0.0.1:{port}")
    } else if let Some(port) = addr.strip_prefix("[::]:") {
        format!("[::1]:{port}")
    } else {
        addr.to_owned()
    };
    format!("{proto}/{addr}")
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), ZenohError> {
    config.insert_json5(key, value).map_err(|e| ZenohError::Config(format!("{key} = {value}: {e}")))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// `proto/address`, e.g. `tcp/10.0.0.5:7447`: catches `10.0.0.5:7447` and friends
/// with a message that shows the form.
pub fn check_endpoint(endpoint: &str) -> Result<(), ZenohError> {
    match endpoint.split_once('/') {
        Some((proto, addr)) if !proto.is_empty() && !addr.is_empty() && !proto.contains(':') => Ok(()),
        _ => Err(ZenohError::Config(format!(
            "endpoint {endpoint:?} is not of the form <protocol>/<address>, e.g. tcp/192.168.1.5:{DEFAULT_PORT}"
        ))),
    }
}

fn key(run: &RunId, leaf: &str) -> String {
    format!("pgcem/{}/{leaf}", run.as_str())
}

/// The planner's liveliness token `pgcem/<run>/alive/planner/<pid>`, which workers and
/// plants follow.
fn planner_token(
    session: &zenoh::Session,
    run: &RunId,
) -> Result<zenoh::liveliness::LivelinessToken, ZenohError> {
    session
        .liveliness()
        .declare_token(key(run, &format!("alive/planner/{}", std::process::id())))
        .wait()
        .map_err(|e| ZenohError::zenoh("declaring the planner's liveliness token", e))
}

fn worker_name(slot: usize) -> String {
    format!("worker-{slot}")
}

/// `(slot, pid)` from the tail `worker-<slot>/<pid>` of a key.
fn parse_worker_key(key: &str) -> Option<(usize, u32)> {
    let mut parts = key.rsplit('/');
    let pid = parts.next()?.parse().ok()?;
    let slot = parts.next()?.strip_prefix("worker-")?.parse().ok()?;
    Some((slot, pid))
}

/// `pid` from the tail `planner/<pid>` of a key.
fn parse_planner_key(key: &str) -> Option<u32> {
    let mut parts = key.rsplit('/');
    let pid = parts.next()?.parse().ok()?;
    (parts.next()? == "planner").then_some(pid)
}

#[cfg(test)]
mod tests;
