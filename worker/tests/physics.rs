//! Behaviour of the push scene against physics, and of the task's formulas
//! against hand-computed values.

use std::path::Path;
use std::sync::Arc;

use pgcem_protocol::Batch;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::mujoco::{Data, MjError, Model, ObjType};
use pgcem_worker::policy::features::Features;
use pgcem_worker::policy::gaussian::ObsNormaliser;
use pgcem_worker::policy::mlp::Mlp;
use pgcem_worker::policy::Prior;
use pgcem_worker::rollout::{kl_penalty, RolloutEngine, SampleOutcome};
use pgcem_worker::task::push::cost::{
    approach_point, constraint, is_success, orientation_error, position_error, stage_cost, PoseState,
    SUCCESS_POS_M,
};
use pgcem_worker::task::push::observation::OBS_DIM;
use pgcem_worker::task::push::params::{CostParams, DomainScales, Workspace};
use pgcem_worker::task::push::sampling::{yaw_quat, EpisodeInit};
use pgcem_worker::task::push::scripted::{action_toward, PusherGains};
use pgcem_worker::task::push::sim::PushSim;
use pgcem_worker::task::push::{PushModel, ACTION_DIM};
use pgcem_worker::task::Physics;
use pgcem_worker::value::ValueNet;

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

/// eta of Eq. (12) in these tests.
const ETA: f64 = 0.01;

fn cost_params() -> CostParams {
    CostParams {
        w_pos: 10.0,
        w_grip: 5.0,
        w_ori: 1.0,
        terminal_weight: 1.0,
        approach_offset: 0.1,
        workspace: Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 },
    }
}

/// The push batch of `n` sequences of `horizon` steps of `controls` from `x0`, scored
/// with `c` and KL weight [`ETA`]: residuals on a prior when `residual`.
fn batch<'a>(
    x0: &'a [f64],
    controls: &'a [f32],
    n: usize,
    horizon: usize,
    c: &CostParams,
    residual: bool,
) -> Batch<'a> {
    Batch {
        x0,
        samples: controls,
        n_samples: n,
        horizon,
        action_dim: ACTION_DIM,
        residual,
        task_params: c.encode(),
        kl_weight: ETA,
        value_weight: 0.0,
        value_adds: false,
        ..Batch::EMPTY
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
    scripted_push_observed(sim, init, back_offset, &mut |_, _| {})
}

/// [`scripted_push`], calling `observe(t, sim)` after every step.
fn scripted_push_observed(
    sim: &mut PushSim,
    init: &EpisodeInit,
    back_offset: f64,
    observe: &mut dyn FnMut(f64, &PushSim),
) -> f64 {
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
        observe(t, sim);
    }
    let p = sim.poses();
    eprintln!("pushed {}: dx {:.4} m, gripper at {:?}", sim.pm.object, p.obj_pos[0] - x0, p.grip_pos);
    p.obj_pos[0] - x0
}

#[test]
fn the_model_hash_is_the_same_for_the_same_scene_and_differs_for_another() {
    let prism = model(ObjectSpec::Prism).model.content_hash();
    assert_eq!(prism, model(ObjectSpec::Prism).model.content_hash(), "compiling again gives the same hash");
    assert_ne!(prism, model(ObjectSpec::Cube).model.content_hash());
    assert_ne!(prism, model(ObjectSpec::TBlock).model.content_hash());
    let modes = physics_modes();
    let hashes: Vec<u64> =
        modes.iter().map(|&p| model_with(ObjectSpec::Prism, p).model.content_hash()).collect();
    for i in 0..hashes.len() {
        for j in 0..i {
            assert_ne!(hashes[i], hashes[j], "{:?} and {:?} compile to one hash", modes[i], modes[j]);
        }
    }
    // One parameter changed by the domain scaling changes it too.
    let mut cache = pgcem_worker::task::domain_cache::DomainCache::new(model(ObjectSpec::Prism), 1);
    let heavy =
        cache.get(&DomainScales { mass_scale: 1.5, friction_scale: 1.0 }.encode()).expect("scaled domain");
    assert_ne!(prism, heavy.model.content_hash());
}

#[test]
fn the_robot_touches_the_object_only_while_it_pushes() {
    for pm in [model(ObjectSpec::Prism), model(ObjectSpec::TBlock)] {
        let mut sim = PushSim::new(pm);
        let mut touching: Vec<(f64, bool)> = Vec::new();
        let dx = scripted_push_observed(&mut sim, &push_init(), 0.0755, &mut |t, s| {
            touching.push((t, s.robot_touches_object()))
        });
        let name = sim.pm.object.label();
        assert!(dx > 0.03, "{name}: pushed only {dx} m");
        // Lifted above and behind the object for the first second: no contact (the table's
        // contacts with the object do not count).
        assert!(touching.iter().filter(|(t, _)| *t < 0.9).all(|(_, c)| !c), "{name}: contact while lifted");
        let pushing: Vec<bool> = touching.iter().filter(|(t, _)| *t > 3.0).map(|(_, c)| *c).collect();
        let share = pushing.iter().filter(|&&c| c).count() as f64 / pushing.len() as f64;
        assert!(share > 0.5, "{name}: in contact on only {:.0} % of the pushing steps", 100.0 * share);
    }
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
    // object at (0.5, 0.1, 0.05), yaw 30 deg; target at (0.6, 0.1, 0.02), yaw 0;
    // gripper at (0.35, 0.12, 0.08). Object and target at different heights: the
    // position error is planar (a 3-D error would add 0.03^2).
    let p = PoseState {
        obj_pos: [0.5, 0.1, 0.05],
        obj_quat: yaw_quat(30f64.to_radians()),
        grip_pos: [0.35, 0.12, 0.08],
        target_pos: [0.6, 0.1, 0.02],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    // planar position error 0.1 -> 10 * 0.01 = 0.1
    // p_app = obj + 0.1 * unit_xy(obj - tar), at the object's height = (0.4, 0.1, 0.05); |grip - app|^2 = 0.0025 + 0.0004 + 0.0009 = 0.0038 -> 5 * 0.0038 = 0.019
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

/// The unit quaternion (w x y z) of a rotation by `angle` about `axis` (any length).
fn axis_angle(axis: [f64; 3], angle: f64) -> [f64; 4] {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let s = (angle / 2.0).sin() / n;
    [(angle / 2.0).cos(), axis[0] * s, axis[1] * s, axis[2] * s]
}

#[test]
fn orientation_error_about_any_axes_is_the_relative_rotation_angle() {
    let deg = f64::to_degrees;
    // the same axis: the difference of the angles
    let u = [1.0, 2.0, 2.0];
    let e = orientation_error(&axis_angle(u, 0.9), &axis_angle(u, 0.3));
    assert!((e - 0.6).abs() < 1e-12, "{e}");
    // 90 deg about x against 90 deg about y: cos(e/2) = q_a . q_b = 1/2, e = 120 deg
    let right = std::f64::consts::FRAC_PI_2;
    let e = orientation_error(&axis_angle([1.0, 0.0, 0.0], right), &axis_angle([0.0, 1.0, 0.0], right));
    assert!((deg(e) - 120.0).abs() < 1e-9, "{}", deg(e));
    // general pairs: e = 2 acos(|q_a . q_b|) for unit quaternions, by the dot product
    let pairs = [
        (axis_angle([0.3, -0.5, 0.8], 0.7), axis_angle([-0.2, 0.9, 0.4], 1.9)),
        (axis_angle([1.0, 0.1, -0.3], 2.5), axis_angle([0.6, 0.6, 0.5], -0.8)),
        (axis_angle([-0.4, 0.2, 0.7], 1.2), axis_angle([0.1, -0.8, 0.3], 0.4)),
    ];
    for (a, b) in pairs {
        let dot: f64 = (0..4).map(|k| a[k] * b[k]).sum();
        let expected = 2.0 * dot.abs().min(1.0).acos();
        let e = orientation_error(&a, &b);
        assert!((e - expected).abs() < 1e-9, "{a:?} vs {b:?}: {e} (expected {expected})");
        assert!((orientation_error(&b, &a) - expected).abs() < 1e-9, "the error is symmetric");
    }
}

#[test]
fn position_error_is_the_planar_distance() {
    let p = PoseState {
        obj_pos: [0.53, 0.14, 0.9],
        obj_quat: [1.0, 0.0, 0.0, 0.0],
        grip_pos: [0.0; 3],
        target_pos: [0.5, 0.1, 0.02],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    // dx = 0.03, dy = 0.04: 0.05 (the heights do not count)
    assert!((position_error(&p) - 0.05).abs() < 1e-12, "{}", position_error(&p));
}

/// Row `i` of a MuJoCo array of `k`-vectors.
fn row(values: &[f64], k: usize, i: usize) -> Vec<f64> {
    values.chunks_exact(k).nth(i).expect("row in range").to_vec()
}

/// The prism scene with one more site before the gripper's, so that the grip site's
/// index is 2 (in the shipped scenes it is 1, where 3 * s and 3 / s agree).
fn scene_with_a_site_first() -> Arc<PushModel> {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets");
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(assets.join("push_base.xml")).unwrap();
    let base = base.replacen(
        "<worldbody>",
        "<worldbody>\n    <site name=\"first\" pos=\"0 0 -1\" size=\"0.01\"/>",
        1,
    );
    std::fs::write(dir.path().join("push_base.xml"), base).unwrap();
    std::fs::create_dir(dir.path().join("objects")).unwrap();
    std::fs::copy(assets.join("objects/prism.xml"), dir.path().join("objects/prism.xml")).unwrap();
    std::fs::copy(assets.join("push_prism.xml"), dir.path().join("scene.xml")).unwrap();
    let physics = Physics::selected().unwrap();
    let m = Model::from_xml_with(dir.path().join("scene.xml"), &physics.scene_edits()).unwrap();
    Arc::new(PushModel::from_model(m, ObjectSpec::Prism, physics).unwrap())
}

#[test]
fn the_pose_state_reads_the_object_target_and_gripper_poses() {
    let pm = scene_with_a_site_first();
    let m = &pm.model;
    let grip = m.id(ObjType::Site, "grip").unwrap();
    assert_eq!((pm.grip_site, grip), (2, 2));
    let mut d = Data::new(m);
    // arm away from its default pose, then the poses for it
    for (k, q) in d.qpos_mut().iter_mut().enumerate() {
        *q += 0.01 * (k as f64 + 1.0);
    }
    d.kinematics(m);
    let expected_grip = row(d.site_xpos(), 3, grip);
    // every mocap body gets its own pose, the target one known values; the quaternions
    // are not unit (read normalizes them), with distinct entries none of which is 0 or 2
    // (where q * q = q + q) in the object's
    for i in 0..m.nmocap() {
        let f = 10.0 * (i as f64 + 1.0);
        d.mocap_pos_mut()[3 * i..3 * i + 3].copy_from_slice(&[f, f + 1.0, f + 2.0]);
        d.mocap_quat_mut()[4 * i..4 * i + 4].copy_from_slice(&[f, 0.0, f, 0.0]);
    }
    let t = pm.target_mocap;
    d.mocap_pos_mut()[3 * t..3 * t + 3].copy_from_slice(&[0.71, 0.12, 0.021]);
    d.mocap_quat_mut()[4 * t..4 * t + 4].copy_from_slice(&[2.0, 4.0, 5.0, 6.0]);
    let o = pm.object_qpos;
    d.qpos_mut()[o..o + 7].copy_from_slice(&[0.61, -0.07, 0.033, 1.0, 3.0, 5.0, 17.0]);
    let p = PoseState::read(&pm, &d);
    assert_eq!(p.obj_pos, [0.61, -0.07, 0.033]);
    // |(1, 3, 5, 17)| = 18, |(2, 4, 5, 6)| = 9
    assert_eq!(p.obj_quat, [1.0 / 18.0, 3.0 / 18.0, 5.0 / 18.0, 17.0 / 18.0]);
    assert_eq!(p.target_pos, [0.71, 0.12, 0.021]);
    assert_eq!(p.target_quat, [2.0 / 9.0, 4.0 / 9.0, 5.0 / 9.0, 6.0 / 9.0]);
    assert_eq!(p.grip_pos.to_vec(), expected_grip);
    // a zero quaternion reads as the identity
    d.qpos_mut()[o + 3..o + 7].copy_from_slice(&[0.0; 4]);
    d.mocap_quat_mut()[4 * t..4 * t + 4].copy_from_slice(&[0.0; 4]);
    let p = PoseState::read(&pm, &d);
    assert_eq!(p.obj_quat, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(p.target_quat, [1.0, 0.0, 0.0, 0.0]);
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
fn success_needs_errors_strictly_below_the_thresholds() {
    let at = |dx: f64, yaw: f64| PoseState {
        obj_pos: [dx, 0.0, 0.05],
        obj_quat: yaw_quat(yaw),
        grip_pos: [0.0; 3],
        target_pos: [0.0, 0.0, 0.05],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    // exactly 5 cm (sqrt(x * x) == x in binary floating point)
    let on_edge = at(SUCCESS_POS_M, 0.0);
    assert_eq!(position_error(&on_edge), SUCCESS_POS_M);
    assert!(!is_success(&on_edge));
    assert!(is_success(&at(0.0499, 0.0)));
    // (No orientation reads exactly 15 deg: to_degrees of the float below 15 deg in
    // radians gives 14.999999999999998, of the one above 15.000000000000002.)
    let just_below = 15f64.to_radians();
    assert_eq!(just_below.to_degrees(), 14.999999999999998);
    assert_eq!(just_below.next_up().to_degrees(), 15.000000000000002);
    assert!(!is_success(&at(0.0, 15.0000001f64.to_radians())));
    assert!(is_success(&at(0.0, 14.99f64.to_radians())));
}

#[test]
fn the_approach_point_lies_behind_the_object_along_the_push_direction() {
    let at = |obj: [f64; 2], tar: [f64; 2]| PoseState {
        obj_pos: [obj[0], obj[1], 0.05],
        obj_quat: [1.0, 0.0, 0.0, 0.0],
        grip_pos: [0.0; 3],
        target_pos: [tar[0], tar[1], 0.02],
        target_quat: [1.0, 0.0, 0.0, 0.0],
    };
    let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12);
    // obj - tar = (0.03, 0.04), |.| = 0.05: 0.1 m behind is (0.06, 0.08) further out
    let app = approach_point(&at([0.53, 0.14], [0.5, 0.1]), 0.1);
    assert!(close(app, [0.59, 0.22, 0.05]), "{app:?}");
    // on the target: the object's own position
    assert_eq!(approach_point(&at([0.5, 0.1], [0.5, 0.1]), 0.1), [0.5, 0.1, 0.05]);
    // 1e-9 m away is not "on the target" (the bound is strict)
    assert_eq!((1e-9f64 * 1e-9).sqrt(), 1e-9);
    let app = approach_point(&at([1e-9, 0.0], [0.0, 0.0]), 0.1);
    assert!(close(app, [0.1 + 1e-9, 0.0, 0.05]), "{app:?}");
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
        Arc::new(nominal.with_domain(&DomainScales { mass_scale: 2.0, friction_scale: 1.0 }).unwrap());
    let slippery =
        Arc::new(nominal.with_domain(&DomainScales { mass_scale: 1.0, friction_scale: 0.3 }).unwrap());
    let b = nominal.object_body;
    assert!((heavy.model.body_mass()[b] - 2.0 * nominal.model.body_mass()[b]).abs() < 1e-12);
    assert!((heavy.model.body_inertia()[3 * b] - 2.0 * nominal.model.body_inertia()[3 * b]).abs() < 1e-12);
    // mj_setConst recomputed the derived subtree mass of the object's body.
    // SAFETY: b < nbody (the object's body), and body_subtreemass holds nbody values of the live model.
    let subtree = |pm: &PushModel| unsafe { *pm.model.raw().body_subtreemass.add(b) };
    assert!(
        (subtree(&heavy) - 2.0 * subtree(&nominal)).abs() < 1e-9,
        "subtree mass not updated: mj_setConst missing"
    );
    let g = nominal.object_geoms[0];
    assert!(
        (slippery.model.geom_friction()[3 * g] - 0.3 * nominal.model.geom_friction()[3 * g]).abs() < 1e-12
    );

    // Same scripted push (torque-limited arm): the heavy object lags further behind
    // the gripper's path and moves less than the nominal one.
    let run = |pm: &Arc<PushModel>| scripted_push(&mut PushSim::new(pm.clone()), &push_init(), 0.0755);
    let (dn, dh) = (run(&nominal), run(&heavy));
    assert!(dh < dn - 1e-3, "the heavy object moved as far as the nominal one: {dh} vs {dn}");
    // Launched at 0.5 m/s along +x away from the arm, the slippery object slides
    // further before friction stops it (d = v^2 / (2 mu g): about 1/0.3 as far).
    let (cn, cs, ch) = (coast(&nominal), coast(&slippery), coast(&heavy));
    eprintln!("slid: nominal {cn:.4} m, slippery {cs:.4} m, heavy {ch:.4} m");
    assert!(cs > 2.0 * cn, "slippery object slid {cs} m, nominal {cn} m");
    assert!(cn > 0.005, "the nominal object barely slid: {cn} m");
    assert!((ch - cn).abs() < 0.25 * cn, "sliding distance should hardly depend on mass: {ch} vs {cn}");
}

/// x distance the object slides in 1 s with zero action after being launched at
/// 0.5 m/s along +x from (0.5, 0.4), clear of the arm.
fn coast(pm: &Arc<PushModel>) -> f64 {
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&EpisodeInit { object: [0.5, 0.4, 0.0], target: [0.5, 0.4, 0.0] });
    let mut x = sim.state();
    x[1 + pm.model.nq() + pm.object_dof] = 0.5;
    sim.restore(&x);
    let x_start = sim.poses().obj_pos[0];
    for _ in 0..50 {
        assert!(sim.step(&[0.0; 7]));
    }
    let v = sim.data.qvel()[pm.object_dof];
    assert!(v.abs() < 1e-3, "the object still moves at {v} m/s");
    sim.poses().obj_pos[0] - x_start
}

/// A prior with the same mean and Sigma^-1 for every observation.
struct ConstPrior {
    mean: [f32; 7],
    inv_var: [f32; 7],
}

impl Prior for ConstPrior {
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn eval_batch(&self, _obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        for r in 0..batch {
            mean[r * 7..(r + 1) * 7].copy_from_slice(&self.mean);
            inv_var[r * 7..(r + 1) * 7].copy_from_slice(&self.inv_var);
        }
    }
    fn checksum(&self) -> u64 {
        1
    }
}

/// A prior whose outputs depend on the observation row (its last action, arm
/// qpos/qvel and object position), so a rollout that mixes up the rows of a batch,
/// or feeds a stale or unclipped last action, gets other controls and costs.
struct ObsPrior;

impl Prior for ObsPrior {
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn eval_batch(&self, obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        for r in 0..batch {
            let o = &obs[r * OBS_DIM..(r + 1) * OBS_DIM];
            for k in 0..7 {
                mean[r * 7 + k] = (1.5 * o[9 + k] + 3.0 * (o[45] - 0.55) + 0.2 * o[23 + k]).tanh();
                inv_var[r * 7 + k] = 1.0 + 4.0 * o[16 + k] * o[16 + k];
            }
        }
    }
    fn checksum(&self) -> u64 {
        2
    }
}

/// One control (or residual) sequence simulated step by step with `PushSim`, with
/// the terms of J written out: the stage costs l(x_0..x_{T-1}), the terminal cost
/// w_T l(x_T), the KL terms eta du^T Sigma^-1 du (with u = clip(mu_pi + du)), and C.
struct Direct {
    /// sum_{t<T} l(x_t) + terminal_weight * l(x_T)
    state_cost: f64,
    kl: f64,
    violation: f64,
    final_state: Vec<f64>,
    /// The actions u_t applied, horizon x 7.
    applied: Vec<f64>,
    /// The terminal cost terminal_weight * l(x_T) (part of `state_cost`).
    terminal_cost: f64,
    /// The observation at x_{T-1} and at x_T.
    obs_before_last: Vec<f32>,
    final_obs: Vec<f32>,
}

fn simulate_directly(
    pm: &Arc<PushModel>,
    x0: &[f64],
    du: &[f32],
    prior: Option<&dyn Prior>,
    c: &CostParams,
) -> Direct {
    let mut sim = PushSim::new(pm.clone());
    sim.restore(x0);
    let horizon = du.len() / 7;
    let mut d = Direct {
        state_cost: stage_cost(&sim.poses(), c),
        kl: 0.0,
        violation: 0.0,
        final_state: vec![],
        applied: vec![],
        terminal_cost: 0.0,
        obs_before_last: vec![],
        final_obs: vec![],
    };
    for t in 0..horizon {
        if t + 1 == horizon {
            d.obs_before_last = vec![0f32; OBS_DIM];
            sim.observe(&mut d.obs_before_last);
        }
        let r = &du[t * 7..(t + 1) * 7];
        let (mut mean, mut inv_var) = ([0f32; 7], [0f32; 7]);
        if let Some(p) = prior {
            let mut o = [0f32; OBS_DIM];
            sim.observe(&mut o);
            p.eval_batch(&o, 1, &mut mean, &mut inv_var);
        }
        let u: [f64; 7] = std::array::from_fn(|k| (f64::from(mean[k]) + f64::from(r[k])).clamp(-1.0, 1.0));
        d.kl += ETA * (0..7).map(|k| f64::from(r[k]).powi(2) * f64::from(inv_var[k])).sum::<f64>();
        assert!(sim.step(&u), "the direct simulation diverged at step {t}");
        d.applied.extend_from_slice(&u);
        let p = sim.poses();
        d.violation += constraint(&p, &c.workspace);
        let weight = if t + 1 < horizon { 1.0 } else { c.terminal_weight };
        d.state_cost += weight * stage_cost(&p, c);
        if t + 1 == horizon {
            d.terminal_cost = weight * stage_cost(&p, c);
        }
    }
    d.final_state = sim.state();
    d.final_obs = vec![0f32; OBS_DIM];
    sim.observe(&mut d.final_obs);
    d
}

/// A realistic pushing state: the gripper driven behind the prism and into contact.
fn pushing_state(pm: &Arc<PushModel>) -> Vec<f64> {
    pushing_sim(pm).state()
}

/// The simulation that reaches [`pushing_state`].
fn pushing_sim(pm: &Arc<PushModel>) -> PushSim {
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&push_init());
    let g = PusherGains::default();
    for i in 0..150 {
        let p_des = if i < 60 { [0.45, 0.0, 0.2] } else { [0.45 + 0.003 * (i - 60) as f64, 0.0, 0.04] };
        let a = action_toward(&mut sim, p_des, &g);
        sim.step(&a);
    }
    sim
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn rollout_from_restored_state_reproduces_direct_simulation() {
    for physics in physics_modes() {
        restored_rollout_reproduces_direct_simulation(model_with(ObjectSpec::Prism, physics));
    }
}

fn restored_rollout_reproduces_direct_simulation(pm: Arc<PushModel>) {
    let x0 = pushing_state(&pm);
    let horizon = 10;
    let controls: Vec<f32> = (0..horizon * 7).map(|k| ((k as f32) * 0.37).sin() * 0.3).collect();
    // A terminal weight other than 1 (an ignored or misplaced terminal weight shows),
    // and a workspace the object (x = 0.58..) is outside of from x_1 on: C = T.
    // (Checked once by hand: dropping `terminal_weight` from `terminal_cost`, or
    // applying u = du without mu_pi in the rollout, makes this test fail.)
    let c = CostParams {
        terminal_weight: 2.5,
        workspace: Workspace { x_min: 0.0, x_max: 0.2, y_min: -0.5, y_max: 0.5 },
        ..cost_params()
    };
    let engine = RolloutEngine::new(1).unwrap();
    let mut out = Vec::new();

    // Without a prior: the controls are applied as they are, no KL term.
    let direct = simulate_directly(&pm, &x0, &controls, None, &c);
    engine.rollout(&*pm, &batch(&x0, &controls, 1, horizon, &c, false), None, &mut out).unwrap();
    assert_eq!(out[0].cost, direct.state_cost, "rollout cost differs from the direct simulation");
    assert_eq!(out[0].violation, horizon as f64, "the object is outside the workspace at x_1..x_T");
    assert_eq!(direct.violation, horizon as f64);
    assert!(!out[0].diverged);
    // The direct simulation restored x0; the simulation that produced x0, going on with
    // the same controls without a restore, ends in the same state: x0 holds everything
    // the dynamics read, so the rollout above started where the plant stood.
    let mut plant = pushing_sim(&pm);
    assert_eq!(plant.state(), x0);
    for t in 0..horizon {
        let u: [f64; 7] = std::array::from_fn(|k| controls[t * 7 + k] as f64);
        plant.step(&u);
    }
    assert_eq!(plant.state(), direct.final_state);

    // With a constant prior: u = clip(mu_pi + du) (Eq. (10); mu_pi,1 = 0.9 makes the
    // clip bite), and J gains eta * sum_t du_t^T Sigma^-1 du_t, here by hand:
    // Sigma^-1 = diag(1, 2, ..., 7).
    let prior =
        ConstPrior { mean: [0.2, 0.9, -0.3, 0.0, 0.5, -0.6, 0.1], inv_var: [1., 2., 3., 4., 5., 6., 7.] };
    let kl_by_hand: f64 = controls
        .chunks(7)
        .map(|du| {
            ETA * du.iter().enumerate().map(|(k, &v)| (k + 1) as f64 * f64::from(v).powi(2)).sum::<f64>()
        })
        .sum();
    let direct = simulate_directly(&pm, &x0, &controls, Some(&prior), &c);
    assert!(close(direct.kl, kl_by_hand), "{} vs {kl_by_hand}", direct.kl);
    engine.rollout(&*pm, &batch(&x0, &controls, 1, horizon, &c, true), Some(&prior), &mut out).unwrap();
    let want = direct.state_cost + kl_by_hand;
    assert!(close(out[0].cost, want), "J = {} but direct cost + KL = {want}", out[0].cost);
    assert_eq!(out[0].violation, horizon as f64);
    // The prior changed the controls: the state cost is not the prior-free one.
    assert!((direct.state_cost - simulate_directly(&pm, &x0, &controls, None, &c).state_cost).abs() > 1e-6);
}

/// (cost bits, violation bits, diverged) of each sample.
fn bits(out: &[SampleOutcome]) -> Vec<(u64, u64, bool)> {
    out.iter().map(|o| (o.cost.to_bits(), o.violation.to_bits(), o.diverged)).collect()
}

#[test]
fn results_are_identical_for_one_two_and_three_threads() {
    for physics in physics_modes() {
        results_are_identical_for_one_two_and_three_threads_with(model_with(ObjectSpec::Prism, physics));
    }
}

fn results_are_identical_for_one_two_and_three_threads_with(pm: Arc<PushModel>) {
    // With a prior, a task steps a chunk of samples in lockstep: N = 13 splits into one
    // chunk of 13, 8 + 5 (the default), 5 + 5 + 3, 4 + 4 + 4 + 1 or chunks of 1, on 1-3
    // threads.
    let x0 = pushing_state(&pm);
    let (n, horizon) = (13, 8);
    let controls: Vec<f32> = (0..n * horizon * 7).map(|k| ((k as f32) * 0.731).sin()).collect();
    let c = cost_params();
    for prior in [None, Some(&ObsPrior as &dyn Prior)] {
        let run = |threads, samples_per_task| {
            let mut out = Vec::new();
            RolloutEngine::new(threads)
                .unwrap()
                .with_samples_per_task(samples_per_task)
                .rollout(&*pm, &batch(&x0, &controls, n, horizon, &c, prior.is_some()), prior, &mut out)
                .unwrap();
            out
        };
        let one = run(1, 13);
        for (threads, per_task) in [(2, 13), (1, 8), (2, 8), (3, 5), (2, 4), (3, 1)] {
            assert_eq!(
                bits(&one),
                bits(&run(threads, per_task)),
                "prior: {}, {threads} threads, {per_task} samples per task",
                prior.is_some()
            );
        }
        // samples differ from each other (the test is not vacuous)
        assert!(one.iter().any(|o| o.cost != one[0].cost));
    }
}

#[test]
fn every_sample_of_a_prior_batch_matches_its_own_direct_simulation() {
    // The prior-batched path (one chunk of 5 samples, 3 + 2, 2 + 2 + 1 and chunks of 1,
    // on one and two threads) against each sample simulated alone: catches a mixed-up
    // row of the observation, mean, Sigma^-1, state, control or mjData buffers.
    let pm = model(ObjectSpec::Prism);
    let x0 = pushing_state(&pm);
    let (n, horizon) = (5, 6);
    // Residuals up to +-1.2 around an ObsPrior mean: u is often clipped.
    let controls: Vec<f32> = (0..n * horizon * 7).map(|k| 1.2 * ((k as f32) * 1.913).sin()).collect();
    let c = CostParams {
        terminal_weight: 3.0,
        workspace: Workspace { x_min: 0.3, x_max: 0.6, y_min: -0.5, y_max: 0.7 },
        ..cost_params()
    };
    let seq = |i: usize| &controls[i * horizon * 7..(i + 1) * horizon * 7];
    let direct: Vec<Direct> =
        (0..n).map(|i| simulate_directly(&pm, &x0, seq(i), Some(&ObsPrior), &c)).collect();
    for (threads, per_task) in [(1, 5), (2, 3), (1, 2), (2, 1)] {
        let (mut out, mut applied) = (Vec::new(), Vec::new());
        RolloutEngine::new(threads)
            .unwrap()
            .with_samples_per_task(per_task)
            .rollout_recorded(
                &*pm,
                &batch(&x0, &controls, n, horizon, &c, true),
                Some(&ObsPrior),
                &mut out,
                &mut applied,
            )
            .unwrap();
        assert_eq!(out.len(), n);
        // The recorded actions are the ones each direct simulation applied, bit for bit.
        let direct_applied: Vec<f64> = direct.iter().flat_map(|d| d.applied.iter().copied()).collect();
        assert_eq!(applied, direct_applied, "{threads} threads, {per_task} per task: recorded actions");
        for (i, (o, d)) in out.iter().zip(&direct).enumerate() {
            let want = d.state_cost + d.kl;
            assert!(
                close(o.cost, want),
                "{threads} threads, {per_task} per task, sample {i}: J {} vs direct {want}",
                o.cost
            );
            assert_eq!(o.violation, d.violation, "{threads} threads, {per_task} per task, sample {i}");
            assert!(!o.diverged);
        }
    }
    // The samples are really different, and some leave the workspace (C > 0).
    assert!(direct.iter().any(|d| (d.state_cost - direct[0].state_cost).abs() > 1e-6));
    assert!(direct.iter().any(|d| d.violation > 0.0), "no sample left the workspace");
    assert!(direct.iter().any(|d| d.kl > 0.0));
}

#[test]
fn a_diverged_rollout_scores_infinity_and_the_engine_recovers() {
    // Every velocity at 1e5: the first control step trips the divergence test
    // (|qvel| >= 1e4), so every sample gets J = C = +inf, with and without a prior.
    // (A NaN control does not diverge: MuJoCo zeroes a bad ctrl and warns.)
    let pm = model(ObjectSpec::Prism);
    let x0 = pushing_state(&pm);
    let mut wild = x0.clone();
    let nq = pm.model.nq();
    wild[1 + nq..1 + nq + pm.model.nv()].fill(1e5);
    let (n, horizon) = (3, 4);
    let controls: Vec<f32> = (0..n * horizon * 7).map(|k| 0.5 * ((k as f32) * 0.59).sin()).collect();
    let c = cost_params();
    let engine = RolloutEngine::new(1).unwrap();
    let diverged = SampleOutcome { cost: f64::INFINITY, violation: f64::INFINITY, diverged: true };
    for prior in [None, Some(&ObsPrior as &dyn Prior)] {
        let mut out = Vec::new();
        engine
            .rollout(&*pm, &batch(&wild, &controls, n, horizon, &c, prior.is_some()), prior, &mut out)
            .unwrap();
        assert_eq!(out, vec![diverged; n], "prior: {}", prior.is_some());
        // The same engine (and its reused mjData) then rolls out normally.
        engine
            .rollout(&*pm, &batch(&x0, &controls, n, horizon, &c, prior.is_some()), prior, &mut out)
            .unwrap();
        for (i, o) in out.iter().enumerate() {
            let d = simulate_directly(&pm, &x0, &controls[i * horizon * 7..(i + 1) * horizon * 7], prior, &c);
            assert!(close(o.cost, d.state_cost + d.kl), "sample {i}: {} vs {}", o.cost, d.state_cost + d.kl);
            assert!(!o.diverged);
        }
    }
}

/// A broken prior: Sigma^-1 is NaN for every row.
struct NanPrior;

impl Prior for NanPrior {
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn eval_batch(&self, _obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        mean[..batch * 7].fill(0.0);
        inv_var[..batch * 7].fill(f32::NAN);
    }
    fn checksum(&self) -> u64 {
        3
    }
}

#[test]
fn a_nan_cost_counts_as_divergence() {
    // The physics stays finite (C is finite) but the KL term makes J NaN: the
    // sample is reported diverged with J = C = +inf, never with a NaN.
    let pm = model(ObjectSpec::Prism);
    let x0 = pushing_state(&pm);
    let controls = vec![0.1f32; 2 * 3 * 7];
    let mut out = Vec::new();
    RolloutEngine::new(1)
        .unwrap()
        .rollout(&*pm, &batch(&x0, &controls, 2, 3, &cost_params(), true), Some(&NanPrior), &mut out)
        .unwrap();
    let diverged = SampleOutcome { cost: f64::INFINITY, violation: f64::INFINITY, diverged: true };
    assert_eq!(out, vec![diverged; 2]);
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

#[test]
fn the_exported_replay_reproduces_the_batch_final_states_step_by_step() {
    // `pgcem bench-rollout --export` hands a peer engine the torques of every physics step
    // of one with-prior batch and the final states they reach. A plain loop that sets ctrl
    // and steps (with the scene's own compensation) must end there bit for bit. On MuJoCo
    // 2.2.2 pgcem calls mj_kinematics after every control step (for the costs and the
    // observation), which renormalises the free joint's quaternion in qpos, so the loop does
    // it too. On 4.1 the rollout engine takes the poses from the next step's mj_step1, and a
    // plain loop - as MuJoCo 4's Python `rollout` runs - must match with implicitfast +
    // gravcomp, the physics the peer replays (results/bench/engines.sh).
    use pgcem_worker::bench::{export_replay, ReplayInfo};
    for physics in physics_modes() {
        let pm = model_with(ObjectSpec::Prism, physics);
        let x0 = pushing_state(&pm);
        let (n, horizon) = (3, 5);
        let dir = std::env::temp_dir().join(format!("pgcem-replay-{}-{physics}", std::process::id()));
        let controls = pgcem_worker::bench::bench_controls(n, horizon);
        export_replay(
            pm.clone(),
            &batch(&x0, &controls, n, horizon, &cost_params(), true),
            2,
            &ObsPrior,
            &dir,
        )
        .unwrap();
        let info: ReplayInfo =
            serde_json::from_str(&std::fs::read_to_string(dir.join("replay.json")).unwrap()).unwrap();
        assert_eq!((info.n, info.steps, info.nu), (n, horizon * 4, pm.model.nu()));
        assert_eq!(info.manual_compensation, physics.manual_compensation());
        let f64s = |name: &str| -> Vec<f64> {
            std::fs::read(dir.join(name))
                .unwrap()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect()
        };
        let (ctrl, finals) = (f64s(&info.ctrl_file), f64s(&info.final_file));
        std::fs::remove_dir_all(&dir).ok();
        let (nu, nq, nv) = (info.nu, info.nq, info.nv);
        assert_eq!(ctrl.len(), n * info.steps * nu);
        assert_eq!(finals.len(), n * (nq + nv));
        let m = &pm.model;
        let replay = |i: usize, kinematics_every_control_step: bool| -> Vec<f64> {
            let mut d = pgcem_worker::mujoco::Data::new(m);
            pgcem_worker::task::state::restore(m, &mut d, &x0, &mut [0.0; ACTION_DIM]);
            for k in 0..info.steps {
                let at = (i * info.steps + k) * nu;
                d.ctrl_mut().copy_from_slice(&ctrl[at..at + nu]);
                d.step1(m);
                if info.manual_compensation {
                    for &dof in &pm.arm_dof {
                        let bias = d.qfrc_bias()[dof];
                        d.qfrc_applied_mut()[dof] = bias;
                    }
                }
                d.step2(m);
                if kinematics_every_control_step && (k + 1) % 4 == 0 {
                    d.kinematics(m);
                }
            }
            [d.qpos(), d.qvel()].concat()
        };
        for i in 0..n {
            let want = &finals[i * (nq + nv)..(i + 1) * (nq + nv)];
            assert_eq!(replay(i, true), want, "{physics}, sample {i}");
            if physics == Physics::ImplicitGravcomp {
                assert_eq!(replay(i, false), want, "{physics}, sample {i}, plain mj_step loop");
            }
        }
        // the samples went different ways (the check is not vacuous)
        assert_ne!(finals[..nq], finals[nq + nv..2 * nq + nv]);
    }
}

/// A linear value of one observation entry: V(obs) = 0.5 + 3 obs[k] (no hidden layer,
/// identity normaliser, target mean 0.5 and std 1).
fn linear_value(k: usize) -> ValueNet {
    let mut params = vec![0f32; OBS_DIM + 1];
    params[k] = 3.0;
    let mlp = Mlp::from_params(&[OBS_DIM, 1], params).unwrap();
    ValueNet::new(
        mlp,
        ObsNormaliser::identity(OBS_DIM),
        Features::None,
        OBS_DIM,
        0.5,
        1.0,
        "playground-push-48",
    )
    .unwrap()
}

#[test]
fn a_learned_terminal_value_replaces_or_adds_to_the_terminal_cost_by_hand() {
    let pm = model(ObjectSpec::Prism);
    let x0 = pushing_state(&pm);
    let horizon = 10;
    let controls: Vec<f32> = (0..horizon * 7).map(|k| ((k as f32) * 0.37).sin() * 0.3).collect();
    let c = CostParams {
        terminal_weight: 2.5,
        workspace: Workspace { x_min: 0.0, x_max: 0.2, y_min: -0.5, y_max: 0.5 },
        ..cost_params()
    };
    let direct = simulate_directly(&pm, &x0, &controls, None, &c);
    // The entry of the observation that moves most over the last control step: a value of
    // x_{T-1} (or of any earlier state) instead of x_T would show.
    let k = (0..OBS_DIM)
        .max_by(|&a, &b| {
            let da = (direct.final_obs[a] - direct.obs_before_last[a]).abs();
            let db = (direct.final_obs[b] - direct.obs_before_last[b]).abs();
            da.total_cmp(&db)
        })
        .unwrap();
    assert!((direct.final_obs[k] - direct.obs_before_last[k]).abs() > 1e-4, "nothing moved");
    let value = linear_value(k);
    let v_t = f64::from(0.5f32 + 3.0f32 * direct.final_obs[k]); // V is computed in f32
    let engine = RolloutEngine::new(1).unwrap();
    let mut out = Vec::new();
    // phi(x_T) = w V(x_T) in place of terminal_weight * l(x_T), w = 2; C unchanged
    let w = 2.0;
    let valued = Batch { value_weight: w, ..batch(&x0, &controls, 1, horizon, &c, false) };
    engine.rollout_with_value(&*pm, &valued, None, Some(&value), &mut out).unwrap();
    let want = direct.state_cost - direct.terminal_cost + w * v_t;
    assert!(close(out[0].cost, want), "J = {} but the stage costs + w V(x_T) = {want}", out[0].cost);
    assert_eq!(out[0].violation, horizon as f64);
    // `task+value`: phi(x_T) = terminal_weight * l(x_T) + w V(x_T), the terminal cost kept
    let summed = Batch { value_adds: true, ..valued };
    engine.rollout_with_value(&*pm, &summed, None, Some(&value), &mut out).unwrap();
    let want = direct.state_cost + w * v_t;
    assert!(close(out[0].cost, want), "J = {} but all task costs + w V(x_T) = {want}", out[0].cost);
    assert!(direct.terminal_cost.abs() > 1e-3, "the terminal cost must count for the two cases to differ");
    // the value given but a weight of 0: the task's terminal cost, as without it
    engine
        .rollout_with_value(&*pm, &batch(&x0, &controls, 1, horizon, &c, false), None, Some(&value), &mut out)
        .unwrap();
    assert_eq!(out[0].cost, direct.state_cost);

    // with the prior: the KL terms stay, the terminal term is the value's
    let prior =
        ConstPrior { mean: [0.2, 0.9, -0.3, 0.0, 0.5, -0.6, 0.1], inv_var: [1., 2., 3., 4., 5., 6., 7.] };
    let direct = simulate_directly(&pm, &x0, &controls, Some(&prior), &c);
    let v_t = f64::from(0.5f32 + 3.0f32 * direct.final_obs[k]); // V is computed in f32
    let valued = Batch { value_weight: w, ..batch(&x0, &controls, 1, horizon, &c, true) };
    engine.rollout_with_value(&*pm, &valued, Some(&prior), Some(&value), &mut out).unwrap();
    let want = direct.state_cost - direct.terminal_cost + direct.kl + w * v_t;
    assert!(close(out[0].cost, want), "J = {} but stage + KL + w V(x_T) = {want}", out[0].cost);
}

#[test]
fn a_valued_batch_is_the_same_for_any_thread_count_and_refused_without_its_value() {
    let pm = model(ObjectSpec::Prism);
    let x0 = pushing_state(&pm);
    let (n, horizon) = (13, 6);
    let controls: Vec<f32> = (0..n * horizon * 7).map(|k| ((k as f32) * 0.61).sin() * 0.4).collect();
    let c = cost_params();
    let value = linear_value(3);
    let valued = Batch { value_weight: 1.5, ..batch(&x0, &controls, n, horizon, &c, false) };
    let mut first = None;
    for threads in [1, 2, 3] {
        let mut out = Vec::new();
        RolloutEngine::new(threads)
            .unwrap()
            .rollout_with_value(&*pm, &valued, None, Some(&value), &mut out)
            .unwrap();
        let b = bits(&out);
        assert_eq!(first.get_or_insert(b.clone()), &b, "{threads} threads differ");
    }
    let engine = RolloutEngine::new(1).unwrap();
    let mut out = Vec::new();
    let e = engine.rollout_with_value(&*pm, &valued, None, None, &mut out).unwrap_err().to_string();
    assert!(e.contains("asks for the terminal value") && e.contains("none is loaded"), "{e}");
    let negative = Batch { value_weight: -1.0, ..valued };
    let e = engine.rollout_with_value(&*pm, &negative, None, Some(&value), &mut out).unwrap_err().to_string();
    assert!(e.contains("value_weight must be finite and >= 0"), "{e}");
}
