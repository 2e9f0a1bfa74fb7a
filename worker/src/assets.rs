//! Locating the shipped MJCF assets and choosing the object to push.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The object a scene contains: one of the three shipped ones or a user MJCF file
/// with exactly one free body. Serialized as its [`ObjectSpec::label`].
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(from = "String", into = "String")]
pub enum ObjectSpec {
    /// The rectangular prism: the nominal (training) object.
    Prism,
    /// A cube (unseen during training).
    Cube,
    /// A T-block of two boxes (unseen, asymmetric).
    TBlock,
    /// A user MJCF file (`<mujoco><worldbody><body><freejoint/>...`).
    Path(PathBuf),
}

impl ObjectSpec {
    /// The short name used in summaries and logs.
    pub fn label(&self) -> String {
        match self {
            ObjectSpec::Prism => "prism".into(),
            ObjectSpec::Cube => "cube".into(),
            ObjectSpec::TBlock => "tblock".into(),
            ObjectSpec::Path(p) => p.display().to_string(),
        }
    }
}

impl FromStr for ObjectSpec {
    type Err = std::convert::Infallible;
    /// `prism`, `cube`, `tblock` (or `t-block`); anything else is a path.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "prism" | "rectangular-prism" => ObjectSpec::Prism,
            "cube" => ObjectSpec::Cube,
            "tblock" | "t-block" => ObjectSpec::TBlock,
            other => ObjectSpec::Path(PathBuf::from(other)),
        })
    }
}

impl ObjectSpec {
    /// The shipped objects, in the paper's order (Fig. 3).
    pub const SHIPPED: [ObjectSpec; 3] = [ObjectSpec::Prism, ObjectSpec::Cube, ObjectSpec::TBlock];
}

impl From<String> for ObjectSpec {
    fn from(s: String) -> Self {
        match s.parse() {
            Ok(spec) => spec,
            Err(never) => match never {},
        }
    }
}

impl From<ObjectSpec> for String {
    fn from(o: ObjectSpec) -> String {
        o.label()
    }
}

impl fmt::Display for ObjectSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.label())
    }
}

/// The assets folder, the first of: `$PGCEM_ASSETS`; `$PGCEM_HOME/assets`; the
/// `assets/` of the nearest folder above the running executable that has one
/// (`target/release/pgcem` in a checkout, or a copy of `bin/` and `assets/` on
/// another host); the checkout the binary was built in, if it is still there.
/// Without any, `$PGCEM_HOME/assets` or `assets/` beside the executable's folder,
/// so that the error names a place to put them.
pub fn assets_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("PGCEM_ASSETS") {
        return PathBuf::from(dir);
    }
    if let Some(home) = std::env::var_os("PGCEM_HOME") {
        return PathBuf::from(home).join("assets");
    }
    let exe = std::env::current_exe().ok().and_then(|e| e.canonicalize().ok());
    let holds_assets = |dir: &Path| dir.join("assets").join(SCENE_MARKER).is_file();
    if let Some(found) = exe.as_deref().and_then(|e| e.ancestors().skip(1).find(|d| holds_assets(d))) {
        return found.join("assets");
    }
    let built_in = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if holds_assets(&built_in) {
        return built_in.join("assets");
    }
    let beside = exe.as_deref().and_then(Path::parent).and_then(Path::parent).unwrap_or(Path::new("."));
    beside.join("assets")
}

/// A file every assets folder holds: how [`assets_dir`] recognises one.
const SCENE_MARKER: &str = "push_prism.xml";

/// The scene file of a shipped object.
pub fn builtin_scene(object: &ObjectSpec) -> Option<PathBuf> {
    let name = match object {
        ObjectSpec::Prism => "push_prism.xml",
        ObjectSpec::Cube => "push_cube.xml",
        ObjectSpec::TBlock => "push_tblock.xml",
        ObjectSpec::Path(_) => return None,
    };
    Some(assets_dir().join(name))
}

/// The default policy file shipped in `assets/policy/`.
pub fn default_policy_path() -> PathBuf {
    assets_dir().join("policy").join("push_prism.safetensors")
}
