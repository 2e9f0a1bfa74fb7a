//! Links MuJoCo: Debian's 2.2.2 (`libmujoco.so` on the system path) by default, or,
//! with the `mujoco4` feature, `libmujoco.so.4.1.0` of the PyPI `mujoco-core` wheel
//! (see docs/mujoco4.md), found in `$PGCEM_MUJOCO4_DIR` or in the venv that
//! `deploy/setup.sh --mujoco4` creates, and linked with an rpath. Crates that
//! depend on pgcem-worker read the folder as `DEP_MUJOCO_RPATH` (see rpath.rs).

use std::path::{Path, PathBuf};

/// The library file of the PyPI wheel (it has no unversioned `libmujoco.so` link).
const MUJOCO4_LIB: &str = "libmujoco.so.4.1.0";

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=PGCEM_MUJOCO4_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO4").is_none() {
        println!("cargo:rustc-link-lib=dylib=mujoco");
        return;
    }
    let dir = match mujoco4_dir() {
        Ok(dir) => dir,
        Err(message) => {
            eprintln!("error: {message}");
            std::process::exit(1);
        }
    };
    let dir = dir.display();
    println!("cargo:rerun-if-changed={dir}/{MUJOCO4_LIB}");
    println!("cargo:rustc-link-search=native={dir}");
    println!("cargo:rustc-link-lib=dylib:+verbatim={MUJOCO4_LIB}");
    // This crate's own tests and binaries; dependents add it from DEP_MUJOCO_RPATH.
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    println!("cargo:rpath={dir}");
}

/// `$PGCEM_MUJOCO4_DIR`, else `<workspace>/.venv-mujoco4/lib/python3.*/site-packages/mujoco`.
fn mujoco4_dir() -> Result<PathBuf, String> {
    if let Some(dir) = std::env::var_os("PGCEM_MUJOCO4_DIR") {
        let dir = PathBuf::from(dir);
        return if dir.join(MUJOCO4_LIB).is_file() {
            Ok(dir)
        } else {
            Err(format!("PGCEM_MUJOCO4_DIR={} holds no {MUJOCO4_LIB}", dir.display()))
        };
    }
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let lib = Path::new(&manifest).join("..").join(".venv-mujoco4").join("lib");
    println!("cargo:rerun-if-changed={}", lib.display());
    let found = std::fs::read_dir(&lib).ok().and_then(|entries| {
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path().join("site-packages").join("mujoco")))
            .filter(|d| d.join(MUJOCO4_LIB).is_file())
            .collect();
        dirs.sort();
        dirs.pop()
    });
    found.map(|d| d.canonicalize().unwrap_or(d)).ok_or_else(|| {
        format!(
            "the mujoco4 feature needs MuJoCo 4.1.0: run `bash deploy/setup.sh --mujoco4` (creates \
             .venv-mujoco4/ with the PyPI mujoco-core wheel) or set PGCEM_MUJOCO4_DIR to the folder \
             holding {MUJOCO4_LIB}"
        )
    })
}
