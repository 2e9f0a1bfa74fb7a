fn main() {
    println!("cargo:rustc-link-lib=dylib=mujoco");
    println!("cargo:rerun-if-changed=build.rs");
}
