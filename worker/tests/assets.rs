//! Every shipped scene compiles with MuJoCo's own `mujoco-compile` (Debian's
//! libmujoco-samples, installed by deploy/setup.sh) and with pgcem's loader.

use pgcem_worker::assets::{assets_dir, ObjectSpec};
use pgcem_worker::task::push::PushModel;

#[test]
fn every_scene_compiles_with_mujoco_compile() {
    let dir = assets_dir();
    let scenes: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name().unwrap().to_string_lossy().starts_with("push_")
                && p.extension().is_some_and(|e| e == "xml")
        })
        .filter(|p| !p.ends_with("push_base.xml"))
        .collect();
    assert_eq!(scenes.len(), 3, "expected the prism, cube and tblock scenes in {}", dir.display());
    let out = tempfile::tempdir().unwrap();
    for (i, scene) in scenes.iter().enumerate() {
        let mjb = out.path().join(format!("scene{i}.mjb"));
        let status = std::process::Command::new("mujoco-compile")
            .arg(scene)
            .arg(&mjb)
            .output()
            .expect("mujoco-compile not found: run deploy/setup.sh (libmujoco-samples)");
        let text =
            String::from_utf8_lossy(&status.stdout).to_string() + &String::from_utf8_lossy(&status.stderr);
        assert!(status.status.success() && text.contains("Done"), "{}: {text}", scene.display());
        assert!(mjb.metadata().unwrap().len() > 0);
    }
}

#[test]
fn builtin_objects_load_with_their_own_geometry() {
    for (object, ngeoms) in [(ObjectSpec::Prism, 1), (ObjectSpec::Cube, 1), (ObjectSpec::TBlock, 2)] {
        let pm = PushModel::load(&object).unwrap();
        assert_eq!(pm.object_geoms.len(), ngeoms, "{object}");
        assert_eq!(pm.model.nq(), 14, "7 arm joints + a free object");
        assert_eq!(pm.model.nu(), 7);
    }
}
