//! The per-episode record: `summary.json` of `pgcem episode`, and one line of an
//! evaluation suite's `episodes.jsonl`. Scripts depend on these key names.

use pgcem_worker::assets::ObjectSpec;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::condition::Condition;
use crate::config::{ControllerKind, RiskKind};

/// Outcome and metrics of one closed-loop episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeSummary {
    /// `policy`, `cem`, `pg-cem` or `pg-ccem`.
    pub controller: ControllerKind,
    /// `prism`, `cube`, `tblock` or the path of a user object.
    #[schemars(with = "String")]
    pub object: ObjectSpec,
    /// Plant condition: `nominal`, `light`, `heavy`, `slippery`, `sticky`, `light-slippery`.
    pub condition: Condition,
    /// Number of planner domains D.
    pub domains: usize,
    /// Risk aggregator: `nominal`, `average`, `cvar`, `worst-case`, `exp-weight`.
    pub risk: RiskKind,
    /// Backend that ran the rollouts (`in-process`, `iceoryx2`).
    pub backend: String,
    /// Physics engine of the plant and the rollouts, e.g. `MuJoCo 2.2.2 (euler-bias)`
    /// (`pgcem_worker::engine`); empty in records written before it was recorded.
    #[serde(default)]
    pub engine: String,
    pub seed: u64,
    /// Final position error < 0.05 m and orientation error < 15 deg.
    pub success: bool,
    /// Final planar object-to-target distance (m).
    pub final_pos_err_m: f64,
    /// Final orientation error (deg).
    pub final_ori_err_deg: f64,
    /// Sum over the episode's control steps of the stage cost of Eq. (19).
    #[schemars(with = "Option<f64>")]
    pub total_cost: f64,
    /// First time (s) the success test held, `null` if never.
    pub time_to_success_s: Option<f64>,
    /// Percentage of control steps with c(x) > 0 (Eq. (20)).
    pub violation_pct: f64,
    /// Number of plan steps (control steps) taken.
    pub plan_steps: u64,
    /// Median and 99th percentile of the plan-step wall time (ms).
    pub plan_ms_median: f64,
    pub plan_ms_p99: f64,
    /// Share of the plan-step time spent outside rollouts (transport, waiting), percent.
    pub ipc_overhead_pct: f64,
    /// Episode length simulated (s).
    pub duration_s: f64,
    /// Domains whose worker never answered again: no result from some plan step
    /// to the end of the episode (a dead worker, or one that hung for good).
    pub lost_domains: Vec<usize>,
    /// Per domain d: plan steps without d's result (a late, stopped or lost worker).
    /// A domain that came back has missed steps but is not lost.
    #[serde(default)]
    pub missed_steps: Vec<u64>,
    /// Position error (m) every `trace_dt_s` seconds, starting at t = 0.
    pub pos_err_trace: Vec<f64>,
    /// Orientation error (deg) at the same times.
    pub ori_err_trace: Vec<f64>,
    /// Sampling interval of the traces (s).
    pub trace_dt_s: f64,
    /// Initial and target object poses of the episode: [x, y, yaw].
    pub initial_pose: [f64; 3],
    pub target_pose: [f64; 3],
    /// Wall time of the episode (s).
    pub wall_s: f64,
    /// The wall clock's figures; absent in lock-step (`[episode] clock`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeSummary>,
}

/// How a wall-clock episode kept up ([`EpisodeSummary::realtime`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RealtimeSummary {
    /// Plans sent to the plant.
    pub plans: u64,
    /// Plans per second of wall time.
    pub replan_hz: f64,
    /// From a state's measurement to its plan's dispatch (ms): median and 99th percentile.
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    /// Mean control steps the planner predicted the state ahead over.
    pub lead_steps_mean: f64,
    /// Percent of control steps whose action was not fresh (a later action of a
    /// plan, or a hold), and those that were holds.
    pub stale_pct: f64,
    pub hold_pct: f64,
    /// The injected plan delay (ms).
    pub plan_delay_ms: f64,
    /// How late the plant started its control steps against their deadlines (ms):
    /// 99th percentile and worst; steps started more than half a period late.
    pub plant_late_ms_p99: f64,
    pub plant_late_ms_max: f64,
    pub plant_overruns: u64,
}

/// Table VI's constraint violation of one episode: the percentage of its control steps
/// at which c(x) > 0 (Eq. (20)), 0 for an episode without steps. The tables report its
/// median (IQR) over a cell's episodes.
pub fn violation_pct(violating_steps: u64, steps: u64) -> f64 {
    if steps == 0 {
        0.0
    } else {
        100.0 * violating_steps as f64 / steps as f64
    }
}
