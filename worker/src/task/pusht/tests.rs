//! Push-T against its physics: the scene, a push that moves the block, the costs by
//! hand, rollouts that reproduce the plant bit for bit, and its scripted pusher.

use std::sync::Arc;

use pgcem_protocol::Batch;
use crate::rollout::RolloutEngine;
use crate::task::plant::{EpisodeInit, PlantTask, TargetSampling};
use crate::task::pose::{orientation_error, position_error};
use crate::task::pusht::expert::{action, ExpertConfig};
use crate::task::pusht::params::{DomainScales, PushTParams, COST_WEIGHTS, TABLE};
use crate::task::pusht::PushTModel;
use crate::task::Task;
use crate::task::plant::Sim;
use rand::SeedableRng;


fn model() -> Arc<PushTModel> {
    Arc::new(PushTModel::load(&PushTModel::DEFAULT_OBJECT).expect("the Push-T scene loads"))
}

fn default_params() -> PushTParams {
    let w: Vec<f64> = COST_WEIGHTS.iter().map(|w| w.1).collect();
    PushTParams::from_weights(&w, &TABLE)
}

/// The block 8 cm right of the central target, the pusher 15 cm further right.
fn init() -> EpisodeInit {
    EpisodeInit { object: [0.08, 0.0, 0.3], target: [0.0, 0.0, 0.0] }
}

#[test]
fn the_scene_loads_for_the_t_block_only_and_resets_to_the_episode_start() {
    let pm = model();
    assert!(PushTModel::load(&crate::assets::ObjectSpec::Prism).is_err());
    let mut sim = Sim::new(pm.clone());
    sim.reset(&init());
    let p = sim.poses();
    assert_eq!(&p.obj_pos[..2], &[0.08, 0.0]);
    assert!((orientation_error(&p.obj_quat, &p.target_quat) - 0.3).abs() < 1e-12);
    assert!((p.grip_pos[0] - 0.23).abs() < 1e-12 && p.grip_pos[1].abs() < 1e-12, "{:?}", p.grip_pos);
    assert_eq!(sim.state().len(), pm.state_len());
}

#[test]
fn a_pushed_block_moves_with_the_pusher_and_an_untouched_one_stays() {
    let pm = model();
    let mut sim = Sim::new(pm.clone());
    sim.reset(&init());
    // Pusher drives left (toward the block and the target) for 1 s.
    for _ in 0..50 {
        assert!(sim.step(&[-1.0, 0.0]));
    }
    let p = sim.poses();
    assert!(p.obj_pos[0] < 0.06, "the block was pushed left: {:?}", p.obj_pos);
    assert!(sim.robot_touches_object() || p.grip_pos[0] - p.obj_pos[0] < 0.1);
    // Pusher drives away: the block, no longer pushed, comes to rest and stays.
    for _ in 0..25 {
        sim.step(&[1.0, 0.0]);
    }
    let rest = sim.poses().obj_pos;
    for _ in 0..50 {
        sim.step(&[1.0, 0.0]);
    }
    let later = sim.poses().obj_pos;
    assert!((later[0] - rest[0]).abs() < 1e-4 && (later[1] - rest[1]).abs() < 1e-4, "{rest:?} -> {later:?}");
}

#[test]
fn a_heavier_block_moves_less_under_the_same_push() {
    let pm = model();
    let heavy = Arc::new(pm.with_scales(&DomainScales { mass_scale: 2.0, friction_scale: 1.5 }).unwrap());
    let travel = |m: &Arc<PushTModel>| {
        let mut sim = Sim::new(m.clone());
        sim.reset(&init());
        for _ in 0..40 {
            sim.step(&[-1.0, 0.0]);
        }
        0.08 - sim.poses().obj_pos[0]
    };
    let (nominal, scaled) = (travel(&pm), travel(&heavy));
    assert!(nominal > 0.0 && scaled < nominal, "nominal {nominal}, heavy and sticky {scaled}");
    assert_eq!(heavy.model.body_mass()[heavy.block_body], 2.0 * pm.model.body_mass()[pm.block_body]);
}

#[test]
fn the_stage_cost_and_the_table_constraint_are_the_formula_by_hand() {
    let pm = model();
    let mut sim = Sim::new(pm.clone());
    sim.reset(&init());
    sim.step(&[0.5, -0.25]);
    let p = default_params();
    let terms = pm.running(&sim.data, &p);
    let poses = sim.poses();
    let e_pos = position_error(&poses);
    let e_ori = orientation_error(&poses.obj_quat, &poses.target_quat);
    let gap = (poses.grip_pos[0] - poses.obj_pos[0]).hypot(poses.grip_pos[1] - poses.obj_pos[1]);
    let by_hand = 10.0 * e_pos * e_pos
        + 0.5 * e_ori * e_ori
        + 2.0 * (gap - 0.08).max(0.0).powi(2)
        + 0.01 * (0.5f64.powi(2) + 0.25f64.powi(2));
    assert!((terms.cost - by_hand).abs() < 1e-12, "{} vs {by_hand}", terms.cost);
    assert!(gap > 0.08, "the proximity term is active here ({gap})");
    assert_eq!(terms.violation, 0.0);
    let terminal = pm.terminal(&sim.data, &PushTParams { terminal_weight: 3.0, ..p });
    assert!((terminal.cost - 3.0 * terms.cost).abs() < 1e-12);
    // The block's centre off a (narrowed) table: c = 1.
    let narrow = PushTParams { table: crate::task::plant::Workspace { x_max: 0.05, ..TABLE }, ..p };
    assert_eq!(pm.running(&sim.data, &narrow).violation, 1.0);
}

#[test]
fn a_rollout_from_the_plants_state_reproduces_the_plant_bit_for_bit() {
    let pm = model();
    let mut plant = Sim::new(pm.clone());
    plant.reset(&init());
    for _ in 0..10 {
        plant.step(&[-0.8, 0.1]);
    }
    let x0 = plant.state();
    let horizon = 12;
    let controls: Vec<f32> = (0..horizon * 2).map(|k| ((k as f32) * 0.61).sin() * 0.9).collect();
    let p = default_params();
    let batch = Batch {
        x0: &x0,
        samples: &controls,
        n_samples: 1,
        horizon,
        action_dim: 2,
        residual: false,
        task_params: p.encode(),
        kl_weight: 0.0,
        value_weight: 0.0,
        value_adds: false,
        ..Batch::EMPTY
    };
    let mut out = Vec::new();
    RolloutEngine::new(1).unwrap().rollout(&*pm, &batch, None, &mut out).unwrap();
    // J = l(x_0) + l(x_1) + ... + l(x_{T-1}) + phi(x_T).
    let mut cost = pm.running(&plant.data, &p).cost;
    for t in 0..horizon {
        plant.step(&[controls[2 * t] as f64, controls[2 * t + 1] as f64]);
        let terms =
            if t + 1 == horizon { pm.terminal(&plant.data, &p) } else { pm.running(&plant.data, &p) };
        cost += terms.cost;
    }
    assert_eq!(out[0].cost, cost, "the rollout's J is the plant's summed cost, bit for bit");
}

#[test]
fn the_scripted_pusher_moves_blocks_toward_their_target() {
    let pm = model();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut closer, mut wins, n) = (0, 0, 20);
    for _ in 0..n {
        let init = PushTModel::sample_episode(&mut rng, &TargetSampling::Standard);
        let mut sim = Sim::new(pm.clone());
        sim.reset(&init);
        let start = position_error(&sim.poses());
        let mut success = false;
        for _ in 0..500 {
            success |= PushTModel::TOLERANCE.met_by(&sim.poses());
            let a = action(&pm, &sim.data, &ExpertConfig::default());
            assert!(sim.step(&a), "diverged");
        }
        closer += (position_error(&sim.poses()) < start) as usize;
        wins += success as usize;
    }
    // Measured at the commit that added it: 13 of 20 closer, 3 of 20 successes (a weak
    // teacher: its turning pushes are crude; docs/tasks.md).
    eprintln!("scripted pusher: {wins} of {n} successes, {closer} of {n} ended closer");
    assert!(closer * 5 >= 3 * n, "{closer} of {n} ended closer to the target");
}
