//! `pgcem bench-rollout`: rollout-engine throughput against raw `mj_step` on the
//! same model, state and cores, measured in one run; and the files that let another
//! engine or MuJoCo's Python `rollout` run the raw benchmark on the same model and
//! state ([`export_peer_input`], [`read_state`]; see results/bench/engines.sh).

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::mujoco::{Data, Model};
use crate::policy::Prior;
use crate::rollout::{RolloutEngine, RolloutError};
use crate::task::{state, PushModel, SUBSTEPS};
use pgcem_protocol::{CostParams, ACTION_DIM};

/// Figures printed by `pgcem bench-rollout --json`.
#[derive(Clone, Debug, Serialize)]
pub struct RolloutBench {
    /// The engine measured (see [`crate::engine`]).
    pub engine: String,
    pub n_samples: usize,
    pub horizon: usize,
    pub threads: usize,
    pub repeats: usize,
    /// Raw `mj_step` from the same state, one thread (median of repeats).
    pub raw_steps_per_s_1thread: f64,
    /// Raw `mj_step` on all `threads` (one mjData per thread).
    pub raw_steps_per_s_all_cores: f64,
    /// The engine without a prior (raw controls), physics steps per second.
    pub engine_steps_per_s: f64,
    /// The engine with the prior evaluated at every control step.
    pub engine_with_policy_steps_per_s: Option<f64>,
    /// engine / raw on the same cores.
    pub ratio: f64,
    /// engine with policy / raw on the same cores.
    pub ratio_with_policy: Option<f64>,
}

/// Raw `mj_step` throughput: `n` rollouts of `steps` physics steps from `x0`, each
/// restored first, with the state's controls and (with manual compensation) the
/// arm's gravity load of x0 applied as a constant force (so the arm stays up and
/// the contact load is the engine's), on `threads` threads.
/// The start of one raw rollout: `x0` restored, derived quantities computed and,
/// with manual compensation, the arm's gravity load of x0 as a constant applied force.
fn raw_start(pm: &PushModel, d: &mut Data, x0: &[f64]) {
    state::restore(&pm.model, d, x0);
    d.forward(&pm.model);
    if pm.physics.manual_compensation() {
        for &dof in &pm.arm_dof {
            let bias = d.qfrc_bias()[dof];
            d.qfrc_applied_mut()[dof] = bias;
        }
    }
}

fn raw_steps_per_s(
    pm: &PushModel,
    x0: &[f64],
    n: usize,
    steps: usize,
    threads: usize,
) -> Result<f64, RolloutError> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RolloutError::Pool(e.to_string()))?;
    let t0 = Instant::now();
    pool.install(|| {
        (0..n).into_par_iter().for_each_init(
            || Data::new(&pm.model),
            |d, _| {
                raw_start(pm, d, x0);
                for _ in 0..steps {
                    d.step(&pm.model);
                }
            },
        )
    });
    Ok((n * steps) as f64 / t0.elapsed().as_secs_f64())
}

/// Measures raw and engine throughput for `n` samples of `horizon` control steps
/// from `x0`, `repeats` times each, interleaved so that machine noise hits all alike.
pub fn bench_rollout(
    pm: Arc<PushModel>,
    x0: &[f64],
    n: usize,
    horizon: usize,
    threads: usize,
    repeats: usize,
    prior: Option<&dyn Prior>,
    cost: &CostParams,
) -> Result<RolloutBench, RolloutError> {
    let engine = RolloutEngine::new(threads)?;
    let threads = engine.threads();
    let steps = horizon * SUBSTEPS;
    let controls: Vec<f32> =
        (0..n * horizon * ACTION_DIM).map(|k| 0.3 * ((k as f32) * 0.618).sin()).collect();
    let mut out = Vec::new();
    // warm-up: page in the model and the data pool
    engine.rollout(&pm, x0, &controls, n, horizon, prior, cost, &mut out)?;
    let (mut raw1, mut rawn, mut eng, mut engp) = (vec![], vec![], vec![], vec![]);
    for _ in 0..repeats.max(1) {
        raw1.push(raw_steps_per_s(&pm, x0, n, steps, 1)?);
        rawn.push(raw_steps_per_s(&pm, x0, n, steps, threads)?);
        let t0 = Instant::now();
        engine.rollout(&pm, x0, &controls, n, horizon, None, cost, &mut out)?;
        eng.push((n * steps) as f64 / t0.elapsed().as_secs_f64());
        if let Some(p) = prior {
            let t0 = Instant::now();
            engine.rollout(&pm, x0, &controls, n, horizon, Some(p), cost, &mut out)?;
            engp.push((n * steps) as f64 / t0.elapsed().as_secs_f64());
        }
    }
    let raw_all = crate::stats::median(&rawn);
    let engine_sps = crate::stats::median(&eng);
    let with_policy = prior.map(|_| crate::stats::median(&engp));
    Ok(RolloutBench {
        engine: crate::engine_of(pm.physics),
        n_samples: n,
        horizon,
        threads,
        repeats: repeats.max(1),
        raw_steps_per_s_1thread: crate::stats::median(&raw1),
        raw_steps_per_s_all_cores: raw_all,
        engine_steps_per_s: engine_sps,
        engine_with_policy_steps_per_s: with_policy,
        ratio: engine_sps / raw_all,
        ratio_with_policy: with_policy.map(|w| w / raw_all),
    })
}

/// What [`export_peer_input`] writes to `state.json`: the flat state x and the raw
/// benchmark's start data by field, as MuJoCo's `mj_setState` takes them.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct PeerState {
    /// The engine that wrote it (see [`crate::engine`]).
    pub engine: String,
    /// The task's flat state (see [`state`]); `--state` reads this field.
    pub x: Vec<f64>,
    pub time: f64,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub act: Vec<f64>,
    pub ctrl: Vec<f64>,
    pub qacc_warmstart: Vec<f64>,
    pub mocap_pos: Vec<f64>,
    pub mocap_quat: Vec<f64>,
    /// The constant applied force of the raw benchmark (zero without manual compensation).
    pub qfrc_applied: Vec<f64>,
}

/// Writes `dir/model.mjb` (the compiled model, `mj_saveModel`: readable by the same
/// MuJoCo version only) and `dir/state.json` ([`PeerState`] of `x0`).
pub fn export_peer_input(pm: &PushModel, x0: &[f64], dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    pm.model.save_mjb(dir.join("model.mjb")).map_err(|e| e.to_string())?;
    let mut d = Data::new(&pm.model);
    raw_start(pm, &mut d, x0);
    let peer = PeerState {
        engine: crate::engine_of(pm.physics),
        x: x0.to_vec(),
        time: d.time(),
        qpos: d.qpos().to_vec(),
        qvel: d.qvel().to_vec(),
        act: d.act().to_vec(),
        ctrl: d.ctrl().to_vec(),
        qacc_warmstart: d.qacc_warmstart().to_vec(),
        mocap_pos: d.mocap_pos().to_vec(),
        mocap_quat: d.mocap_quat().to_vec(),
        qfrc_applied: d.qfrc_applied().to_vec(),
    };
    let path = dir.join("state.json");
    let text = serde_json::to_string_pretty(&peer).map_err(|e| e.to_string())?;
    std::fs::write(&path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The flat state `x` of a `state.json` written by [`export_peer_input`], checked against `model`.
pub fn read_state(path: &Path, model: &Model) -> Result<Vec<f64>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let peer: PeerState = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a bench state file: {e}", path.display()))?;
    if peer.x.len() != state::state_len(model) {
        return Err(format!(
            "{}: the state has {} values, this scene's has {}",
            path.display(),
            peer.x.len(),
            state::state_len(model)
        ));
    }
    Ok(peer.x)
}
