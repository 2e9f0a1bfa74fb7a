//! Behaviour of the push scene against physics, and of the task's formulas
//! against hand-computed values.

use std::sync::Arc;

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::mujoco::{MjError, Model};
use pgcem_worker::rollout::RolloutEngine;
use pgcem_worker::task::cost::{
    approach_point, constraint, is_success, kl_penalty, orientation_error, position_error, stage_cost,
    PoseState,
};
use pgcem_worker::task::sampling::{yaw_quat, EpisodeInit};
use pgcem_worker::task::scripted::{action_toward, PusherGains};
use pgcem_worker::task::sim::PushSim;
use pgcem_worker::task::{Physics, PushModel};
use pgcem_worker::{CostParams, DomainParams, Workspace};

fn model(object: ObjectSpec) -> Arc<PushModel> {
    Arc::new(PushModel::load(&object).expect("scene loads"))
}

fn model_with(object: ObjectSpec, physics: Physics) -> Arc<PushModel> {
    Arc::new(PushModel::load_with(&object, physics).expect("scene loads"))
}

/// Every physics this build's engine runs: Euler + qfrc_bias on MuJoCo 2.2.2; on
/// MuJoCo 4 also implicitfast + gravcomp.
fn physics_modes() -> Vec<Physics> {
    Physics::available_modes()
}

fn cost_params() -> CostParams {
    CostParams {
        w_pos: 10.0,
        w_grip: 5.0,
        w_ori: 1.0,
        eta: 0.01,
        terminal_weight: 1.0,
        approach_offset: 0.1,
        workspace: Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 },
    }
}

/// Object in front of the gripper's push line, target further along +x.
fn push_init() -> EpisodeInit {
    EpisodeInit { object: [0.58, 0.0, 0.0], target: [0.68, 0.0, 0.0] }
}

fn grip_pos(sim: &PushSim) -> [f64; 3] {
    sim.poses().grip_pos
}

/// Drives the gripper behind the object, low, then pushes it along +x.
/// Returns the object's x displacement.
fn scripted_push(sim: &mut PushSim, init: &EpisodeInit, back_offset: f64) -> f64 {
    sim.reset(init);
    let x0 = sim.poses().obj_pos[0];
    let g = PusherGains::default();
    let behind = init.object[0] - back_offset;
    let z = 0.04;
    let mut t = 0.0;
    while t < 5.0 {
        let p_des = if t < 1.0 {
            [behind - 0.05, init.object[1], 0.2]
        } else if t < 2.0 {
            [behind - 0.05, init.object[1], z]
        } else {
            // advance 0.1 m/s beyond the object's back face
            [behind - 0.05 + 0.1 * (t - 2.0), init.object[1], z]
        };
        let a = action_toward(sim, p_des, &g);
        assert!(sim.step(&a), "simulation diverged at t = {t}");
        t += 0.02;
    }
    let p = sim.poses();
    eprintln!("pushed {}: dx {:.4} m, gripper at {:?}", sim.pm.object, p.obj_pos[0] - x0, p.grip_pos);
    p.obj_pos[0] - x0
}

#[test]
fn gravity_compensation_holds_the_arm_still() {
    for physics in physics_modes() {
        let pm = model_with(ObjectSpec::Prism, physics);
        let mut sim = PushSim::new(pm.clone());
        // object far away so nothing touches the arm
        sim.reset(&EpisodeInit { object: [0.6, 0.4, 0.0], target: [0.6, 0.4, 0.0] });
        let start = grip_pos(&sim);
        let q0: Vec<f64> = pm.arm_qpos.iter().map(|&a| sim.data.qpos()[a]).collect();
        for _ in 0..100 {
            assert!(sim.step(&[0.0; 7]));
        }
        let end = grip_pos(&sim);
        let drift = ((0..3).map(|k| (end[k] - start[k]).powi(2)).sum::<f64>()).sqrt();
        let joint_drift =
            pm.arm_qpos.iter().zip(&q0).map(|(&a, q)| (sim.data.qpos()[a] - q).abs()).fold(0.0, f64::max);
        eprintln!("{physics}: gripper drift {drift:.2e} m, largest joint drift {joint_drift:.2e} rad");
        assert!(drift < 1e-3, "{physics}: gripper drifted {drift} m in 2 s with zero action");
        assert!(joint_drift < 1e-3, "{physics}: a joint drifted {joint_drift} rad in 2 s");
    }
}

#[test]
fn the_physics_is_compiled_into_the_scene() {
    for physics in Physics::ALL {
        let loaded = PushModel::load_with(&ObjectSpec::Prism, physics);
        if !physics.available() {
            let err = loaded.err().expect("MuJoCo 2.2.2 has no implicitfast or gravcomp");
            assert!(err.to_string().contains("needs MuJoCo 4"), "{err}");
            continue;
        }
        let pm = loaded.unwrap();
        assert_eq!(pm.physics, physics);
        let gravcomp = if physics == Physics::ImplicitGravcomp { 1.0 } else { 0.0 };
        for name in pgcem_worker::task::physics::COMPENSATED_BODIES {
            let b = pm.model.id(pgcem_worker::mujoco::ObjType::Body, name).unwrap();
            assert_eq!(pm.model.body_gravcomp(b), gravcomp, "{physics}: {name}");
        }
        assert_eq!(pm.model.body_gravcomp(pm.object_body), 0.0, "the object is never compensated");
        assert_eq!(pm.model.is_implicitfast(), physics == Physics::ImplicitGravcomp);
        // The flat state holds everything MuJoCo integrates (checked at load too).
        assert_eq!(pm.model.uncaptured_state_len(), 0);
    }
    assert!(Physics::engine_default().available());
}

#[test]
fn without_compensation_the_arm_would_fall() {
    // Sanity check that the hold test above is meaningful: the same arm without the
    // environment's compensation (and without gravcomp) moves by centimetres.
    let pm = model_with(ObjectSpec::Prism, Physics::EulerBias);
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&EpisodeInit { object: [0.6, 0.4, 0.0], target: [0.6, 0.4, 0.0] });
    let start = grip_pos(&sim);
    for _ in 0..400 {
        sim.data.step(&pm.model);
    }
    sim.data.kinematics(&pm.model);
    let end = grip_pos(&sim);
    let drift = ((0..3).map(|k| (end[k] - start[k]).powi(2)).sum::<f64>()).sqrt();
    assert!(drift > 0.02, "uncompensated arm moved only {drift} m");
}

#[test]
fn a_scripted_push_moves_each_object() {
    for physics in physics_modes() {
        for (object, back) in
            [(ObjectSpec::Prism, 0.0755), (ObjectSpec::Cube, 0.05), (ObjectSpec::TBlock, 0.12)]
        {
            let mut sim = PushSim::new(model_with(object.clone(), physics));
            let dx = scripted_push(&mut sim, &push_init(), back);
            assert!(dx > 0.03, "{physics}, {object}: pushed only {dx} m");
        }
    }
}

#[test]
fn stage_cost_matches_a_hand_computed_state() {
    // object at (0.5, 0.1, 0.05), yaw 30 deg; target at (0.6, 0.1), yaw 0;
    // gripper at (0.35, 0.12, 0.08).
    let p = PoseState {
        obj_pos: [0.5, 0.1, 0.05],
        obj_quat: yaw_quat(30f64.to_radians()),
        grip_pos: [0.35, 0.12, 0.08],
        target_pos: [0.6, 0.1, 0.05],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    // position error 0.1 -> 10 * 0.01 = 0.1
    // p_app = obj + 0.1 * unit(obj - tar) = (0.4, 0.1, 0.05); |grip - app|^2 = 0.0025 + 0.0004 + 0.0009 = 0.0038 -> 5 * 0.0038 = 0.019
    // e_theta = 30 deg = pi/6 -> 1 * (pi/6)^2 = 0.274155677...
    let expected = 0.1 + 0.019 + (std::f64::consts::PI / 6.0).powi(2);
    let c = cost_params();
    assert!((position_error(&p) - 0.1).abs() < 1e-12);
    let app = approach_point(&p, 0.1);
    assert!((app[0] - 0.4).abs() < 1e-12 && (app[1] - 0.1).abs() < 1e-12 && (app[2] - 0.05).abs() < 1e-12);
    assert!((stage_cost(&p, &c) - expected).abs() < 1e-9, "{} vs {expected}", stage_cost(&p, &c));
}

#[test]
fn orientation_error_of_a_known_yaw() {
    for deg in [0.0, 10.0, 45.0, 90.0, 170.0] {
        let e = orientation_error(&yaw_quat(f64::to_radians(deg)), &yaw_quat(0.0)).to_degrees();
        assert!((e - deg).abs() < 1e-9, "yaw {deg}: error {e}");
    }
    // 190 deg one way is 170 deg the other way
    let e = orientation_error(&yaw_quat(190f64.to_radians()), &yaw_quat(0.0)).to_degrees();
    assert!((e - 170.0).abs() < 1e-9);
    // a quaternion and its negative are the same rotation
    let q = yaw_quat(0.7);
    let e = orientation_error(&q, &[-q[0], -q[1], -q[2], -q[3]]);
    assert!(e.abs() < 1e-9);
}

#[test]
fn constraint_flips_exactly_at_the_bounds() {
    let w = Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 };
    let at = |x: f64, y: f64| {
        let mut p = PoseState {
            obj_pos: [x, y, 0.05],
            obj_quat: [1.0, 0.0, 0.0, 0.0],
            grip_pos: [0.0; 3],
            target_pos: [0.5, 0.0, 0.05],
            target_quat: [1.0, 0.0, 0.0, 0.0],
        };
        p.obj_pos[2] = 0.05;
        constraint(&p, &w)
    };
    assert_eq!(at(0.75, 0.0), 0.0);
    assert_eq!(at(0.75 + 1e-12, 0.0), 1.0);
    assert_eq!(at(0.3, 0.0), 0.0);
    assert_eq!(at(0.3 - 1e-12, 0.0), 1.0);
    assert_eq!(at(0.5, 0.7), 0.0);
    assert_eq!(at(0.5, 0.7 + 1e-12), 1.0);
    assert_eq!(at(0.5, -0.5), 0.0);
    assert_eq!(at(0.5, -0.5 - 1e-12), 1.0);
}

#[test]
fn success_test_uses_the_papers_thresholds() {
    let mk = |dx: f64, yaw_deg: f64| PoseState {
        obj_pos: [0.5 + dx, 0.0, 0.05],
        obj_quat: yaw_quat(yaw_deg.to_radians()),
        grip_pos: [0.0; 3],
        target_pos: [0.5, 0.0, 0.05],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    assert!(is_success(&mk(0.049, 14.9)));
    assert!(!is_success(&mk(0.051, 0.0)));
    assert!(!is_success(&mk(0.0, 15.1)));
}

#[test]
fn kl_penalty_is_the_mahalanobis_form() {
    // Sigma = diag(0.04, 0.25, 1): du = (0.1, -0.5, 2)
    // du^T Sigma^-1 du = 0.01/0.04 + 0.25/0.25 + 4/1 = 0.25 + 1 + 4 = 5.25
    let v = kl_penalty(0.01, &[0.1, -0.5, 2.0], &[25.0, 4.0, 1.0]);
    assert!((v - 0.0525).abs() < 1e-7, "{v}");
}

#[test]
fn mass_and_friction_scaling_change_the_response() {
    let nominal = model(ObjectSpec::Prism);
    let heavy =
        Arc::new(nominal.with_domain(&DomainParams { mass_scale: 2.0, friction_scale: 1.0 }).unwrap());
    let slippery =
        Arc::new(nominal.with_domain(&DomainParams { mass_scale: 1.0, friction_scale: 0.3 }).unwrap());
    let b = nominal.object_body;
    assert!((heavy.model.body_mass()[b] - 2.0 * nominal.model.body_mass()[b]).abs() < 1e-12);
    assert!((heavy.model.body_inertia()[3 * b] - 2.0 * nominal.model.body_inertia()[3 * b]).abs() < 1e-12);
    // mj_setConst recomputed the derived subtree mass of the object's body.
    let subtree = |pm: &PushModel| unsafe { *pm.model.raw().body_subtreemass.add(b) };
    assert!(
        (subtree(&heavy) - 2.0 * subtree(&nominal)).abs() < 1e-9,
        "subtree mass not updated: mj_setConst missing"
    );
    let g = nominal.object_geoms[0];
    assert!(
        (slippery.model.geom_friction()[3 * g] - 0.3 * nominal.model.geom_friction()[3 * g]).abs() < 1e-12
    );

    // Same scripted push: a slippery object slides further after the push than a nominal
    // one; a heavy one responds differently from the nominal.
    let run = |pm: &Arc<PushModel>| scripted_push(&mut PushSim::new(pm.clone()), &push_init(), 0.0755);
    let (dn, dh, ds) = (run(&nominal), run(&heavy), run(&slippery));
    assert!((dn - dh).abs() > 1e-4, "heavy object moved like the nominal one: {dn} vs {dh}");
    assert!((dn - ds).abs() > 1e-4, "slippery object moved like the nominal one: {dn} vs {ds}");
}

#[test]
fn rollout_from_restored_state_reproduces_direct_simulation() {
    for physics in physics_modes() {
        restored_rollout_reproduces_direct_simulation(model_with(ObjectSpec::Prism, physics));
    }
}

fn restored_rollout_reproduces_direct_simulation(pm: Arc<PushModel>) {
    let mut sim = PushSim::new(pm.clone());
    let init = push_init();
    sim.reset(&init);
    let g = PusherGains::default();
    // get into contact: a realistic pushing state
    for i in 0..150 {
        let p_des = if i < 60 { [0.45, 0.0, 0.2] } else { [0.45 + 0.003 * (i - 60) as f64, 0.0, 0.04] };
        let a = action_toward(&mut sim, p_des, &g);
        sim.step(&a);
    }
    let x0 = sim.state();
    // direct: continue the plant with a fixed control sequence
    let horizon = 10;
    let controls: Vec<f32> = (0..horizon * 7).map(|k| ((k as f32) * 0.37).sin() * 0.3).collect();
    let c = cost_params();
    let mut direct_cost = stage_cost(&sim.poses(), &c);
    let mut direct_viol = 0.0;
    for t in 0..horizon {
        let u: [f64; 7] = std::array::from_fn(|k| controls[t * 7 + k] as f64);
        sim.step(&u);
        direct_viol += constraint(&sim.poses(), &c.workspace);
        direct_cost += if t + 1 < horizon {
            stage_cost(&sim.poses(), &c)
        } else {
            pgcem_worker::task::cost::terminal_cost(&sim.poses(), &c)
        };
    }
    let engine = RolloutEngine::new(1).unwrap();
    let mut out = Vec::new();
    engine.rollout(&pm, &x0, &controls, 1, horizon, None, &c, &mut out).unwrap();
    assert_eq!(out[0].cost, direct_cost, "rollout cost differs from the direct simulation");
    assert_eq!(out[0].violation, direct_viol);
    // and the final state matches bit for bit
    let mut sim2 = PushSim::new(pm.clone());
    sim2.restore(&x0);
    for t in 0..horizon {
        let u: [f64; 7] = std::array::from_fn(|k| controls[t * 7 + k] as f64);
        sim2.step(&u);
    }
    assert_eq!(sim2.state(), sim.state());
}

#[test]
fn results_are_identical_for_one_and_two_threads() {
    for physics in physics_modes() {
        results_are_identical_for_one_and_two_threads_with(model_with(ObjectSpec::Prism, physics));
    }
}

fn results_are_identical_for_one_and_two_threads_with(pm: Arc<PushModel>) {
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&push_init());
    let x0 = sim.state();
    let (n, horizon) = (12, 8);
    let controls: Vec<f32> = (0..n * horizon * 7).map(|k| ((k as f32) * 0.731).sin()).collect();
    let c = cost_params();
    let mut a = Vec::new();
    let mut b = Vec::new();
    RolloutEngine::new(1).unwrap().rollout(&pm, &x0, &controls, n, horizon, None, &c, &mut a).unwrap();
    RolloutEngine::new(2).unwrap().rollout(&pm, &x0, &controls, n, horizon, None, &c, &mut b).unwrap();
    assert_eq!(a, b);
    // samples differ from each other (the test is not vacuous)
    assert!(a.iter().any(|o| o.cost != a[0].cost));
}

#[test]
fn bad_asset_path_and_malformed_mjcf_name_the_file() {
    let missing = std::path::PathBuf::from("/nonexistent/object.xml");
    let err = PushModel::load(&ObjectSpec::Path(missing.clone())).err().expect("must fail");
    assert!(err.to_string().contains("/nonexistent/object.xml"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.xml");
    std::fs::write(&bad, "<mujoco><worldbody><body><geom type='box' size='0.1 0.1'></worldbody></mujoco>")
        .unwrap();
    let err = Model::from_xml(&bad).err().expect("must fail");
    assert!(matches!(err, MjError::Load { .. }));
    assert!(err.to_string().contains("broken.xml"), "{err}");

    // a user object without a free joint is refused with a clear message
    let nofree = dir.path().join("nofree.xml");
    std::fs::write(&nofree, "<mujoco><worldbody><body name='o' pos='0.5 0 0.05'><geom type='box' size='0.05 0.05 0.05'/></body></worldbody></mujoco>").unwrap();
    let err = PushModel::load(&ObjectSpec::Path(nofree)).err().expect("must fail");
    assert!(err.to_string().contains("exactly one body with a free joint"), "{err}");
}

#[test]
fn a_user_object_file_works_like_the_builtin_ones() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cylinder.xml");
    std::fs::write(
        &path,
        "<mujoco><worldbody><body name='puck' pos='0.5 0 0.03'><freejoint/>\
         <geom type='cylinder' size='0.06 0.03' mass='0.2' priority='1' friction='0.6 0.005 0.0001' contype='1' conaffinity='3'/>\
         </body></worldbody></mujoco>",
    )
    .unwrap();
    let pm = model(ObjectSpec::Path(path));
    assert!((pm.object_rest_z - 0.03).abs() < 1e-12);
    let mut sim = PushSim::new(pm);
    let dx = scripted_push(&mut sim, &push_init(), 0.06);
    assert!(dx > 0.03, "user object pushed only {dx} m");
}

#[test]
fn euler_stays_stable_while_the_gripper_presses_the_object() {
    // Press the gripper down onto the prism's top face (target 5 cm inside it) for 3 s:
    // no divergence, the object stays on the floor and does not sink through it.
    let pm = model(ObjectSpec::Prism);
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&EpisodeInit { object: [0.55, 0.0, 0.0], target: [0.55, 0.0, 0.0] });
    let g = PusherGains::default();
    for i in 0..150 {
        let z = if i < 50 { 0.25 } else { 0.05 };
        let a = action_toward(&mut sim, [0.55, 0.0, z], &g);
        assert!(sim.step(&a), "diverged at step {i}");
    }
    let p = sim.poses();
    assert!(p.grip_pos[2] > 0.1, "the gripper went through the object: z = {}", p.grip_pos[2]);
    assert!(
        (p.obj_pos[2] - pm.object_rest_z).abs() < 0.01,
        "object z {} (rest {})",
        p.obj_pos[2],
        pm.object_rest_z
    );
    assert!(sim.data.qvel().iter().all(|v| v.abs() < 5.0), "velocities blew up: {:?}", sim.data.qvel());
}
