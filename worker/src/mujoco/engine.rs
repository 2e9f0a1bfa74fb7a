//! Everything that differs between the two MuJoCo engines pgcem builds against,
//! in one place: Debian's 2.2.2 (the default) and, with the `mujoco4` feature,
//! MuJoCo 4.1 from the PyPI `mujoco-core` wheel (see docs/mujoco4.md).
//!
//! The rest of the safe layer is written once against the items below; the raw
//! bindings of each engine come from its own headers (`ffi.rs`, `ffi4.rs`).

use std::ffi::CStr;
use std::os::raw::{c_char, c_int};

use super::{ffi, Model};

/// Compile-time edits of a scene that its MJCF file does not carry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SceneEdits<'a> {
    /// Replace the scene's integrator by `implicitfast`.
    pub implicitfast: bool,
    /// Bodies to compensate gravity of in the engine (MJCF `gravcomp="1"`).
    pub gravcomp_bodies: &'a [&'a str],
}

impl SceneEdits<'_> {
    /// No edit: the scene as its file says.
    pub const NONE: SceneEdits<'static> = SceneEdits { implicitfast: false, gravcomp_bodies: &[] };

    pub fn is_none(&self) -> bool {
        *self == SceneEdits::NONE
    }
}

/// `mj_version()` of the headers the bindings were generated from; the loaded library must match.
pub const REQUIRED_VERSION: i32 = ffi::mjVERSION_HEADER as i32;

pub use imp::*;

#[cfg(not(feature = "mujoco4"))]
mod imp {
    use super::*;

    /// How to get the library this build expects.
    pub const INSTALL_HINT: &str = "install Debian's libmujoco-dev 2.2.2 (bash deploy/setup.sh)";
    /// Whether [`SceneEdits`] (implicitfast, body gravcomp) are available: MuJoCo 2.2.2 has neither.
    pub const SCENE_EDITS: bool = false;
    /// Whether `mj_kinematics` writes back into `qpos`: 2.2.2 renormalises a free
    /// joint's quaternion there, and a second renormalisation (the next `mj_step1`'s)
    /// can change its last bits, so whether kinematics ran between two steps is part of
    /// the trajectory.
    pub const KINEMATICS_WRITES_QPOS: bool = true;
    /// The type of `mjModel`'s size fields, and how many there are from `nq` to `nbuffer`.
    pub type Size = c_int;
    pub const SIZE_FIELDS: usize = 58;

    pub const OBJ_BODY: c_int = ffi::mjtObj__mjOBJ_BODY as c_int;
    pub const OBJ_JOINT: c_int = ffi::mjtObj__mjOBJ_JOINT as c_int;
    pub const OBJ_GEOM: c_int = ffi::mjtObj__mjOBJ_GEOM as c_int;
    pub const OBJ_SITE: c_int = ffi::mjtObj__mjOBJ_SITE as c_int;
    pub const JNT_FREE: c_int = ffi::mjtJoint__mjJNT_FREE as c_int;
    /// `mjtGeom`: plane, sphere, capsule, ellipsoid, cylinder, box.
    pub const GEOM_TYPES: [c_int; 6] = [
        ffi::mjtGeom__mjGEOM_PLANE as c_int,
        ffi::mjtGeom__mjGEOM_SPHERE as c_int,
        ffi::mjtGeom__mjGEOM_CAPSULE as c_int,
        ffi::mjtGeom__mjGEOM_ELLIPSOID as c_int,
        ffi::mjtGeom__mjGEOM_CYLINDER as c_int,
        ffi::mjtGeom__mjGEOM_BOX as c_int,
    ];
    /// Warnings that mean the simulation diverged (MuJoCo then resets the data itself).
    pub const DIVERGENCE_WARNINGS: [usize; 3] = [
        ffi::mjtWarning__mjWARN_BADQPOS as usize,
        ffi::mjtWarning__mjWARN_BADQVEL as usize,
        ffi::mjtWarning__mjWARN_BADQACC as usize,
    ];

    /// Loads and compiles an MJCF file; `Err` carries MuJoCo's message.
    /// The caller checked [`SCENE_EDITS`] before asking for edits.
    ///
    /// # Safety
    /// Not thread-safe (MuJoCo's parser): the caller serialises loads.
    pub unsafe fn load_xml(path: &CStr, _edits: &SceneEdits) -> Result<*mut ffi::mjModel, String> {
        let mut err = [0 as c_char; 1000];
        let m = ffi::mj_loadXML(path.as_ptr(), std::ptr::null(), err.as_mut_ptr(), err.len() as c_int);
        if m.is_null() {
            Err(CStr::from_ptr(err.as_ptr()).to_string_lossy().trim().to_string())
        } else {
            Ok(m)
        }
    }

    /// `body_gravcomp` (MuJoCo 2.2.2 has none: 0).
    pub fn body_gravcomp(_m: &Model, _body: usize) -> f64 {
        0.0
    }

    /// Whether the model integrates with `implicitfast` (not in 2.2.2).
    pub fn is_implicitfast(_m: &ffi::mjModel) -> bool {
        false
    }

    /// Number of state values MuJoCo keeps beyond those the flat state x captures
    /// (see `task::state`): 2.2.2 has none for any model.
    pub fn uncaptured_state_len(_m: &Model) -> usize {
        0
    }
}

#[cfg(feature = "mujoco4")]
mod imp {
    use super::*;
    use std::ffi::CString;

    pub const INSTALL_HINT: &str =
        "this build links MuJoCo 4.1.0 from PyPI's mujoco-core wheel (bash deploy/setup.sh --mujoco4)";
    pub const SCENE_EDITS: bool = true;
    /// 4.1's `mj_kinematics` leaves `qpos` as it is (a plain `mj_step` loop and one
    /// with kinematics after every control step end in the same bits:
    /// `worker/tests/physics.rs`).
    pub const KINEMATICS_WRITES_QPOS: bool = false;
    pub type Size = ffi::mjtSize;
    pub const SIZE_FIELDS: usize = 99;

    pub const OBJ_BODY: c_int = ffi::mjtObj_mjOBJ_BODY as c_int;
    pub const OBJ_JOINT: c_int = ffi::mjtObj_mjOBJ_JOINT as c_int;
    pub const OBJ_GEOM: c_int = ffi::mjtObj_mjOBJ_GEOM as c_int;
    pub const OBJ_SITE: c_int = ffi::mjtObj_mjOBJ_SITE as c_int;
    pub const JNT_FREE: c_int = ffi::mjtJoint_mjJNT_FREE as c_int;
    /// `mjtGeom`: plane, sphere, capsule, ellipsoid, cylinder, box.
    pub const GEOM_TYPES: [c_int; 6] = [
        ffi::mjtGeom_mjGEOM_PLANE as c_int,
        ffi::mjtGeom_mjGEOM_SPHERE as c_int,
        ffi::mjtGeom_mjGEOM_CAPSULE as c_int,
        ffi::mjtGeom_mjGEOM_ELLIPSOID as c_int,
        ffi::mjtGeom_mjGEOM_CYLINDER as c_int,
        ffi::mjtGeom_mjGEOM_BOX as c_int,
    ];
    pub const DIVERGENCE_WARNINGS: [usize; 3] = [
        ffi::mjtWarning_mjWARN_BADQPOS as usize,
        ffi::mjtWarning_mjWARN_BADQVEL as usize,
        ffi::mjtWarning_mjWARN_BADQACC as usize,
    ];

    /// State components of `mj_getState` that the flat state x does not hold:
    /// history buffers, plugin and plastic state, equality activation, user data.
    const UNCAPTURED: c_int = (ffi::mjtState_mjSTATE_HISTORY
        | ffi::mjtState_mjSTATE_PLUGIN
        | ffi::mjtState_mjSTATE_PLASTIC
        | ffi::mjtState_mjSTATE_EQ_ACTIVE
        | ffi::mjtState_mjSTATE_USERDATA) as c_int;

    /// Loads an MJCF file: `mj_loadXML` as it is, or parsed into an `mjSpec`,
    /// edited and compiled when `edits` asks for something.
    ///
    /// # Safety
    /// Not thread-safe (MuJoCo's parser): the caller serialises loads.
    pub unsafe fn load_xml(path: &CStr, edits: &SceneEdits) -> Result<*mut ffi::mjModel, String> {
        let mut err = [0 as c_char; 1000];
        let message = |err: &[c_char]| CStr::from_ptr(err.as_ptr()).to_string_lossy().trim().to_string();
        if edits.is_none() {
            let m = ffi::mj_loadXML(path.as_ptr(), std::ptr::null(), err.as_mut_ptr(), err.len() as c_int);
            return if m.is_null() { Err(message(&err)) } else { Ok(m) };
        }
        let spec = ffi::mj_parseXML(path.as_ptr(), std::ptr::null(), err.as_mut_ptr(), err.len() as c_int);
        if spec.is_null() {
            return Err(message(&err));
        }
        let result = edit_and_compile(spec, edits);
        ffi::mj_deleteSpec(spec);
        result
    }

    /// # Safety
    /// `spec` is a valid spec from mj_parseXML, not yet deleted.
    unsafe fn edit_and_compile(
        spec: *mut ffi::mjSpec,
        edits: &SceneEdits,
    ) -> Result<*mut ffi::mjModel, String> {
        if edits.implicitfast {
            (*spec).option.integrator = ffi::mjtIntegrator_mjINT_IMPLICITFAST as c_int;
        }
        for &name in edits.gravcomp_bodies {
            let cname = CString::new(name).map_err(|_| format!("body name {name:?} contains NUL"))?;
            let body = ffi::mjs_findBody(spec, cname.as_ptr());
            if body.is_null() {
                return Err(format!("gravcomp: the scene has no body named '{name}'"));
            }
            (*body).gravcomp = 1.0;
        }
        let m = ffi::mj_compile(spec, std::ptr::null());
        if m.is_null() {
            Err(CStr::from_ptr(ffi::mjs_getError(spec)).to_string_lossy().trim().to_string())
        } else {
            Ok(m)
        }
    }

    pub fn body_gravcomp(m: &Model, body: usize) -> f64 {
        assert!(body < m.nbody(), "body {body} out of range");
        // SAFETY: body_gravcomp holds nbody values of the live model, and body < nbody (asserted).
        unsafe { *m.raw().body_gravcomp.add(body) }
    }

    pub fn is_implicitfast(m: &ffi::mjModel) -> bool {
        m.opt.integrator == ffi::mjtIntegrator_mjINT_IMPLICITFAST as c_int
    }

    pub fn uncaptured_state_len(m: &Model) -> usize {
        // SAFETY: a valid model, only read; the signature is a combination of mjtState bits.
        unsafe { ffi::mj_stateSize(m.raw(), UNCAPTURED) as usize }
    }
}
