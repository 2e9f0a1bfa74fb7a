//! A logged episode shows the whole robot: `/scene/entities` holds every geom of the
//! model with finite poses at every plan step, the object's entity follows the
//! logged object pose, and `--log-samples` writes one batch per plan step.

use std::sync::Arc;

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::condition::Condition;
use pgcem_planner::config::PlannerConfig;
use pgcem_planner::episode::{run_episode, EpisodeSetup, PlantSource};
use pgcem_planner::foxglove::PLANNED_PATH_ID;
use pgcem_planner::mcap_log::{read_topic, TOPIC_ENTITIES, TOPIC_SAMPLES, TOPIC_STEP};
use pgcem_planner::out_dir::OutDir;
use pgcem_worker::assets::{default_policy_path, ObjectSpec};
use pgcem_worker::policy::{load_prior, Prior};
use pgcem_worker::task::push::sampling::TargetSampling;
use pgcem_worker::task::push::PushModel;
use serde_json::Value;

fn finite(v: &Value) -> bool {
    v.as_f64().is_some_and(f64::is_finite)
}

fn pose_is_finite(pose: &Value) -> bool {
    let (p, q) = (&pose["position"], &pose["orientation"]);
    ["x", "y", "z"].iter().all(|k| finite(&p[*k])) && ["x", "y", "z", "w"].iter().all(|k| finite(&q[*k]))
}

#[test]
fn the_log_draws_every_geom_and_the_samples_of_every_step() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let prior: Arc<dyn Prior> = Arc::new(load_prior(&default_policy_path()).unwrap());
    let config = PlannerConfig::from_toml_str(
        "[planner]\nn_samples = 12\nn_elites = 3\n[episode]\nduration_s = 0.1\n",
    )
    .unwrap();
    config.validate().unwrap();
    let setup = EpisodeSetup {
        config,
        object: ObjectSpec::Prism,
        condition: Condition::Nominal,
        seed: 4,
        target_sampling: TargetSampling::Standard,
        out_dir: Some(Arc::new(OutDir::lock(dir.path()).unwrap())),
        log_samples: true,
        cancel: None,
        plant: PlantSource::Thread,
    };
    let mut backend = InProcessBackend::new(nominal.clone(), Some(prior.clone()), 1).unwrap();
    let summary = run_episode(&setup, &nominal, Some(prior), &mut backend).unwrap();
    let log = dir.path().join("plan.mcap");
    let steps = read_topic(&log, Some(TOPIC_STEP)).unwrap();
    let scenes = read_topic(&log, Some(TOPIC_ENTITIES)).unwrap();
    let samples = read_topic(&log, Some(TOPIC_SAMPLES)).unwrap();
    assert_eq!(steps.len() as u64, summary.plan_steps);
    assert_eq!(scenes.len(), steps.len());
    assert_eq!(samples.len(), steps.len(), "one /plan/samples message per plan step");

    let ngeom = nominal.model.ngeom();
    for (scene, step) in scenes.iter().zip(&steps) {
        assert_eq!(scene.log_time_ns, step.log_time_ns);
        let entities = scene.json["entities"].as_array().unwrap();
        let geoms: Vec<&Value> = entities.iter().filter(|e| e["id"] != PLANNED_PATH_ID).collect();
        assert_eq!(geoms.len(), ngeom, "one entity per geom");
        for e in &geoms {
            let prims: Vec<&Value> = ["cubes", "spheres", "cylinders"]
                .iter()
                .flat_map(|k| e[*k].as_array().unwrap().iter())
                .collect();
            assert!(!prims.is_empty(), "geom {} is drawn", e["id"]);
            assert!(prims.iter().all(|p| pose_is_finite(&p["pose"])), "geom {} has finite poses", e["id"]);
        }
        // The object's box sits where the step record says the object is (one
        // physics step of lag at most: geom poses come from the step's last forward pass).
        let object = geoms.iter().find(|e| e["id"] == "object").expect("the object geom is named");
        let p = &object["cubes"][0]["pose"]["position"];
        let logged = step.json["object_pos"].as_array().unwrap();
        for (axis, k) in ["x", "y", "z"].iter().enumerate() {
            let d = p[*k].as_f64().unwrap() - logged[axis].as_f64().unwrap();
            assert!(d.abs() < 2e-3, "object entity {axis} off by {d}");
        }
        let path = entities.iter().find(|e| e["id"] == PLANNED_PATH_ID).expect("planned path");
        let points = path["lines"][0]["points"].as_array().unwrap();
        assert_eq!(points.len(), 26, "x_0 and the T = 25 predicted object positions");
    }
    for s in &samples {
        assert_eq!(s.json["samples"].as_array().unwrap().len(), 12 * 25 * 7);
        assert_eq!(s.json["costs"].as_array().unwrap().len(), 12);
    }
}
