//! Build script of the crates whose binaries and tests link pgcem-worker
//! (`build = "../worker/rpath.rs"`): with the `mujoco4` feature, pgcem-worker's
//! build script reports the folder of `libmujoco.so.4.1.0` as `DEP_MUJOCO_RPATH`,
//! and this adds it as an rpath (a library crate's link arguments do not reach
//! the binaries of its dependents). Does nothing for Debian's MuJoCo 2.2.2.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_MUJOCO_RPATH");
    if let Ok(dir) = std::env::var("DEP_MUJOCO_RPATH") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
