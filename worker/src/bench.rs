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
use crate::task::push::control::control_step;
use crate::task::push::{PushModel, ACTION_DIM, SUBSTEPS};
use crate::task::state;
use pgcem_protocol::Batch;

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
    /// The with-policy batch's own physics alone: the actions it applied replayed through the
    /// control step (same trajectories, no prior, observations or costs), on all `threads`.
    pub policy_physics_steps_per_s: Option<f64>,
    /// engine with policy / its own physics replayed: 1 minus pgcem's share outside the physics.
    pub ratio_with_policy_to_its_physics: Option<f64>,
}

/// The start of one raw rollout: `x0` restored, derived quantities computed and,
/// with manual compensation, the arm's gravity load of x0 as a constant applied force.
fn raw_start(pm: &PushModel, d: &mut Data, x0: &[f64]) {
    state::restore(&pm.model, d, x0, &mut [0.0; ACTION_DIM]);
    d.forward(&pm.model);
    if pm.physics.manual_compensation() {
        for &dof in &pm.arm_dof {
            let bias = d.qfrc_bias()[dof];
            d.qfrc_applied_mut()[dof] = bias;
        }
    }
}

/// One `mjData` per thread, each used once so that its memory is paged in before any
/// clock starts (a fresh mjData's first steps also pay for its page faults).
fn warm_datas(pm: &PushModel, x0: &[f64], threads: usize) -> Vec<Data> {
    (0..threads.max(1))
        .map(|_| {
            let mut d = Data::new(&pm.model);
            raw_start(pm, &mut d, x0);
            d.step(&pm.model);
            d
        })
        .collect()
}

/// Runs `work(d, i)` for every sample i in 0..n on one thread per `datas` entry, each
/// with its own mjData, the samples handed out one at a time (as a thread pool with
/// small chunks does); returns the elapsed seconds.
fn timed_samples(datas: &mut [Data], n: usize, work: impl Fn(&mut Data, usize) + Sync) -> f64 {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let (next, work) = (&next, &work);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for d in datas.iter_mut() {
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                work(d, i);
            });
        }
    });
    t0.elapsed().as_secs_f64()
}

/// Raw `mj_step` throughput: `n` rollouts of `steps` physics steps from `x0`, each
/// restored first, with the state's controls and (with manual compensation) the
/// arm's gravity load of x0 applied as a constant force (so the arm stays up and
/// the contact load is the engine's), on one thread per entry of `datas`.
fn raw_steps_per_s(pm: &PushModel, x0: &[f64], n: usize, steps: usize, datas: &mut [Data]) -> f64 {
    let secs = timed_samples(datas, n, |d, _| {
        raw_start(pm, d, x0);
        for _ in 0..steps {
            d.step(&pm.model);
        }
    });
    (n * steps) as f64 / secs
}

/// Replays recorded actions (n x horizon x 7, from [`RolloutEngine::rollout_recorded`])
/// from `x0` through the control step alone, on one thread per entry of `datas`: the
/// physics of a batch, the same trajectories, without its prior, observations and costs.
fn replay_steps_per_s(
    pm: &PushModel,
    x0: &[f64],
    applied: &[f64],
    horizon: usize,
    datas: &mut [Data],
) -> f64 {
    let seq_len = horizon * ACTION_DIM;
    let n = applied.len() / seq_len;
    let secs = timed_samples(datas, n, |d, i| {
        state::restore(&pm.model, d, x0, &mut [0.0; ACTION_DIM]);
        for u in applied[i * seq_len..(i + 1) * seq_len].chunks_exact(ACTION_DIM) {
            control_step(pm, d, u.try_into().expect("chunks of ACTION_DIM"));
        }
    });
    (n * horizon * SUBSTEPS) as f64 / secs
}

/// The benchmark's control sequences (residuals when a prior is given): n x horizon x 7.
pub fn bench_controls(n: usize, horizon: usize) -> Vec<f32> {
    (0..n * horizon * ACTION_DIM).map(|k| 0.3 * ((k as f32) * 0.618).sin()).collect()
}

/// Measures raw and engine throughput for the `n_samples` control sequences of
/// `horizon` steps of `batch` (its samples: [`bench_controls`]) from its x0, `repeats`
/// times each, interleaved so that machine noise hits all alike; with `prior`, also
/// the same batch as residuals.
pub fn bench_rollout(
    pm: Arc<PushModel>,
    batch: &Batch<'_>,
    threads: usize,
    repeats: usize,
    prior: Option<&dyn Prior>,
) -> Result<RolloutBench, RolloutError> {
    let engine = RolloutEngine::new(threads)?;
    let threads = engine.threads();
    let (x0, n, horizon) = (batch.x0, batch.n_samples, batch.horizon);
    let steps = horizon * SUBSTEPS;
    let raw = Batch { residual: false, ..*batch };
    let residual = Batch { residual: true, ..*batch };
    let (mut out, mut applied) = (Vec::new(), Vec::new());
    // warm-up: page in the model and the data pool; record the with-prior batch's actions
    match prior {
        Some(p) => engine.rollout_recorded(&*pm, &residual, Some(p), &mut out, &mut applied)?,
        None => engine.rollout_recorded(&*pm, &raw, None, &mut out, &mut applied)?,
    }
    let mut datas = warm_datas(&pm, x0, threads);
    let (mut raw1, mut rawn, mut eng, mut engp, mut phys) = (vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..repeats.max(1) {
        raw1.push(raw_steps_per_s(&pm, x0, n, steps, &mut datas[..1]));
        rawn.push(raw_steps_per_s(&pm, x0, n, steps, &mut datas));
        let t0 = Instant::now();
        engine.rollout(&*pm, &raw, None, &mut out)?;
        eng.push((n * steps) as f64 / t0.elapsed().as_secs_f64());
        if let Some(p) = prior {
            let t0 = Instant::now();
            engine.rollout(&*pm, &residual, Some(p), &mut out)?;
            engp.push((n * steps) as f64 / t0.elapsed().as_secs_f64());
            phys.push(replay_steps_per_s(&pm, x0, &applied, horizon, &mut datas));
        }
    }
    let raw_all = crate::stats::median(&rawn);
    let engine_sps = crate::stats::median(&eng);
    let with_policy = prior.map(|_| crate::stats::median(&engp));
    let policy_physics = prior.map(|_| crate::stats::median(&phys));
    // Paired per repeat (the two runs are a moment apart), then the median.
    let paired: Vec<f64> = engp.iter().zip(&phys).map(|(e, p)| e / p).collect();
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
        policy_physics_steps_per_s: policy_physics,
        ratio_with_policy_to_its_physics: prior.map(|_| crate::stats::median(&paired)),
    })
}

/// [`bench_value`]: the with-prior batch with and without a learned terminal value.
#[derive(Clone, Debug, Serialize)]
pub struct ValueBench {
    pub repeats: usize,
    /// Median batch time (ms), the prior alone / the prior and phi(x_T) = w V(x_T).
    pub with_prior_ms: f64,
    pub with_prior_and_value_ms: f64,
    /// Median over repeats of (with value / without), the two a moment apart.
    pub ratio: f64,
}

/// Times the residual `batch` with `prior`, with and without `value` (weight 1),
/// alternating, after one warm-up of each.
pub fn bench_value(
    pm: Arc<PushModel>,
    batch: &Batch<'_>,
    threads: usize,
    repeats: usize,
    prior: &dyn Prior,
    value: &dyn crate::value::TerminalValue,
) -> Result<ValueBench, RolloutError> {
    let engine = RolloutEngine::new(threads)?;
    let plain = Batch { residual: true, value_weight: 0.0, ..*batch };
    let valued = Batch { value_weight: 1.0, ..plain };
    let mut out = Vec::new();
    engine.rollout(&*pm, &plain, Some(prior), &mut out)?;
    engine.rollout_with_value(&*pm, &valued, Some(prior), Some(value), &mut out)?;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        engine.rollout(&*pm, &plain, Some(prior), &mut out)?;
        a.push(t0.elapsed().as_secs_f64() * 1e3);
        let t0 = Instant::now();
        engine.rollout_with_value(&*pm, &valued, Some(prior), Some(value), &mut out)?;
        b.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let paired: Vec<f64> = b.iter().zip(&a).map(|(v, p)| v / p).collect();
    Ok(ValueBench {
        repeats: repeats.max(1),
        with_prior_ms: crate::stats::median(&a),
        with_prior_and_value_ms: crate::stats::median(&b),
        ratio: crate::stats::median(&paired),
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
    if peer.x.len() != state::state_len(model, ACTION_DIM) {
        return Err(format!(
            "{}: the state has {} values, this scene's has {}",
            path.display(),
            peer.x.len(),
            state::state_len(model, ACTION_DIM)
        ));
    }
    Ok(peer.x)
}

/// What [`export_replay`] writes to `replay.json`: the physics steps of one batch of
/// the engine's with-prior benchmark, for a peer to run exactly the same steps.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ReplayInfo {
    pub engine: String,
    pub n: usize,
    /// Physics steps per rollout (control steps x substeps).
    pub steps: usize,
    pub nu: usize,
    pub nq: usize,
    pub nv: usize,
    /// True with the environment's qfrc_bias compensation (euler-bias): the peer cannot
    /// reproduce it from controls alone, so its replay is not the same physics.
    pub manual_compensation: bool,
    /// `ctrl` of every physics step: n x steps x nu little-endian f64.
    pub ctrl_file: String,
    /// qpos then qvel of every rollout's final state: n x (nq + nv) little-endian f64.
    pub final_file: String,
}

fn write_f64s(path: &Path, values: &[f64]) -> Result<(), String> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Writes `dir/replay.json` ([`ReplayInfo`]), the torques of every physics step of one
/// with-prior batch of [`bench_rollout`] (`batch` as residuals on `prior`) and the final
/// states those steps reach (each rollout simulated once more on its own), so that a
/// peer can run the same physics steps and check that it ends in the same states.
pub fn export_replay(
    pm: Arc<PushModel>,
    batch: &Batch<'_>,
    threads: usize,
    prior: &dyn Prior,
    dir: &Path,
) -> Result<(), String> {
    use crate::task::push::control::action_to_torque;
    use crate::task::push::sim::PushSim;
    let engine = RolloutEngine::new(threads).map_err(|e| e.to_string())?;
    let (mut out, mut applied) = (Vec::new(), Vec::new());
    let (x0, n, horizon) = (batch.x0, batch.n_samples, batch.horizon);
    engine
        .rollout_recorded(&*pm, &Batch { residual: true, ..*batch }, Some(prior), &mut out, &mut applied)
        .map_err(|e| e.to_string())?;
    if out.iter().any(|o| o.diverged) {
        return Err("a benchmark rollout diverged; nothing to replay".into());
    }
    let (nu, nq, nv) = (pm.model.nu(), pm.model.nq(), pm.model.nv());
    let mut ctrl = Vec::with_capacity(n * horizon * SUBSTEPS * nu);
    let mut finals = Vec::with_capacity(n * (nq + nv));
    let mut sim = PushSim::new(pm.clone());
    for u_seq in applied.chunks_exact(horizon * ACTION_DIM) {
        sim.restore(x0);
        for u in u_seq.chunks_exact(ACTION_DIM) {
            let u: [f64; ACTION_DIM] = u.try_into().expect("chunks of ACTION_DIM");
            let tau = action_to_torque(&u);
            for _ in 0..SUBSTEPS {
                ctrl.extend_from_slice(&tau);
            }
            sim.step(&u);
        }
        finals.extend_from_slice(sim.data.qpos());
        finals.extend_from_slice(sim.data.qvel());
    }
    let info = ReplayInfo {
        engine: crate::engine_of(pm.physics),
        n,
        steps: horizon * SUBSTEPS,
        nu,
        nq,
        nv,
        manual_compensation: pm.physics.manual_compensation(),
        ctrl_file: "replay_ctrl.f64".into(),
        final_file: "replay_final.f64".into(),
    };
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    write_f64s(&dir.join(&info.ctrl_file), &ctrl)?;
    write_f64s(&dir.join(&info.final_file), &finals)?;
    let path = dir.join("replay.json");
    let text = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
    std::fs::write(&path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}
