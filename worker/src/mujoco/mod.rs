//! A small safe layer over MuJoCo: Debian's 2.2.2 (`libmujoco-dev`) by default,
//! MuJoCo 4.1 (PyPI `mujoco-core`) with the `mujoco4` feature. What differs between
//! the two lives in [`engine`]; this module is written once for both.
//!
//! * [`Model`] owns an `mjModel` and frees it on drop. After loading it is only
//!   read by the simulation, so it is `Send + Sync` and one model is shared by
//!   every rollout thread of a domain (as in MuJoCo MPC).
//! * [`Data`] owns an `mjData`; it is `Send` (moved between threads) but not
//!   `Sync`: each thread steps its own. It steps only with a model of the sizes
//!   it was made for (checked: MuJoCo indexes the data by the model's sizes).
//! * [`init`] checks the library version and installs error and warning
//!   handlers so MuJoCo never exits the process silently.

pub mod engine;
#[cfg_attr(not(feature = "mujoco4"), path = "ffi.rs")]
#[cfg_attr(feature = "mujoco4", path = "ffi4.rs")]
#[rustfmt::skip]
pub mod ffi;

use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_int};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

pub use engine::SceneEdits;

/// Errors raised by the MuJoCo layer.
#[derive(Debug, thiserror::Error)]
pub enum MjError {
    #[error("MuJoCo version mismatch: this pgcem build needs mj_version() == {}, the loaded library reports {found}; {}", engine::REQUIRED_VERSION, engine::INSTALL_HINT)]
    Version { found: i32 },
    #[error("model file {path} does not exist")]
    MissingFile { path: PathBuf },
    #[error("MuJoCo could not load {path}: {message}")]
    Load { path: PathBuf, message: String },
    /// A user object file that cannot be an MJCF file (`problem`: "is empty", ...).
    #[error("object file {path} {problem}")]
    BadObjectFile { path: PathBuf, problem: String },
    #[error("model has no {kind} named '{name}'")]
    MissingName { kind: &'static str, name: String },
    #[error("{0}")]
    Model(String),
    #[error("{what} needs MuJoCo 4 (this build runs {}): build with --features pgcem-worker/mujoco4, see docs/mujoco4.md", engine_version())]
    Unsupported { what: String },
}

pub use engine::{KINEMATICS_WRITES_QPOS, REQUIRED_VERSION};

static INIT: Once = Once::new();

unsafe extern "C" fn on_mujoco_error(msg: *const c_char) {
    // MuJoCo requires that this handler never returns. A MuJoCo error here is
    // a programming error (e.g. a stack overflow): print it and abort loudly.
    let text = if msg.is_null() {
        "(no message)".to_string()
    } else {
        CStr::from_ptr(msg).to_string_lossy().into_owned()
    };
    eprintln!("fatal MuJoCo error: {text}");
    std::process::abort();
}

unsafe extern "C" fn on_mujoco_warning(_msg: *const c_char) {
    // Warnings are counted in `mjData::warning` and checked after every step
    // (see [`Data::diverged`]); printing them from every rollout thread would
    // flood the terminal and MuJoCo's default writes MUJOCO_LOG.TXT into the cwd.
}

/// Checks `mj_version()` against the bindings' headers and installs the error and warning handlers.
/// Idempotent; every entry point that loads a model calls it.
pub fn init() -> Result<(), MjError> {
    // SAFETY: mj_version has no preconditions.
    let found = unsafe { ffi::mj_version() };
    if found != REQUIRED_VERSION {
        return Err(MjError::Version { found });
    }
    // SAFETY: written once, before any model exists (every model comes from `from_xml_with`,
    // which calls this first), so no MuJoCo call reads the handlers meanwhile.
    INIT.call_once(|| unsafe {
        ffi::mju_user_error = Some(on_mujoco_error);
        ffi::mju_user_warning = Some(on_mujoco_warning);
    });
    Ok(())
}

/// Object kinds for [`Model::id`].
#[derive(Clone, Copy, Debug)]
pub enum ObjType {
    Body,
    Joint,
    Geom,
    Site,
}

impl ObjType {
    fn raw(self) -> c_int {
        match self {
            ObjType::Body => engine::OBJ_BODY,
            ObjType::Joint => engine::OBJ_JOINT,
            ObjType::Geom => engine::OBJ_GEOM,
            ObjType::Site => engine::OBJ_SITE,
        }
    }
    fn label(self) -> &'static str {
        match self {
            ObjType::Body => "body",
            ObjType::Joint => "joint",
            ObjType::Geom => "geom",
            ObjType::Site => "site",
        }
    }
}

/// An owned, compiled MuJoCo model.
pub struct Model {
    /// Non-null, owned: from mj_loadXML or mj_copyModel, freed only in `Drop`.
    ptr: *mut ffi::mjModel,
    /// The model's sizes (see [`sizes`]); MuJoCo never changes them.
    sizes: Arc<[i64]>,
}

// SAFETY: the mjModel is heap memory owned by this value alone, which any thread may free.
unsafe impl Send for Model {}
// SAFETY: `&Model` only reads (MuJoCo takes `const mjModel*`); writes need `&mut Model`.
unsafe impl Sync for Model {}

/// A model's size fields, `nq` to `nbuffer`: all that the layout of an `mjData`
/// made for it (array lengths, buffer size) depends on.
fn sizes(m: &ffi::mjModel) -> Arc<[i64]> {
    const FIRST: usize = std::mem::offset_of!(ffi::mjModel, nq);
    const LAST: usize = std::mem::offset_of!(ffi::mjModel, nbuffer);
    const WIDTH: usize = std::mem::size_of::<engine::Size>();
    const _: () =
        assert!((LAST - FIRST).is_multiple_of(WIDTH) && (LAST - FIRST) / WIDTH + 1 == engine::SIZE_FIELDS);
    let _: (&engine::Size, &engine::Size) = (&m.nq, &m.nbuffer);
    // SAFETY: the `repr(C)` mjModel's fields nq..=nbuffer are SIZE_FIELDS consecutive
    // `engine::Size` integers (checked just above), all inside `*m`.
    let fields = unsafe {
        let first = std::ptr::from_ref(m).cast::<u8>().add(FIRST).cast::<engine::Size>();
        std::slice::from_raw_parts(first, engine::SIZE_FIELDS)
    };
    fields.iter().map(|&n| i64::from(n)).collect()
}

/// A read-only accessor of a model array (`$len` entries); with `$name_mut`, a mutable
/// one too: only for plain values, never for an index or a type MuJoCo addresses memory by.
macro_rules! slice_field {
    ($name:ident, $field:ident, $ty:ty, $len:expr) => {
        #[doc = concat!("`mjModel::", stringify!($field), "`.")]
        pub fn $name(&self) -> &[$ty] {
            let n = $len(self.raw()) as usize;
            // SAFETY: MuJoCo points the array into the model's buffer (non-null, aligned, even
            // when empty) with this many entries, alive and unchanged while `self` is borrowed.
            unsafe { std::slice::from_raw_parts(self.raw().$field, n) }
        }
    };
    ($name:ident, $name_mut:ident, $field:ident, $ty:ty, $len:expr) => {
        slice_field!($name, $field, $ty, $len);
        #[doc = concat!("Mutable `mjModel::", stringify!($field), "`.")]
        pub fn $name_mut(&mut self) -> &mut [$ty] {
            let n = $len(self.raw()) as usize;
            // SAFETY: as for the read-only slice, and `&mut self` makes the access exclusive;
            // MuJoCo reads these values only as numbers, so any value is memory-safe.
            unsafe { std::slice::from_raw_parts_mut((*self.ptr).$field, n) }
        }
    };
}

impl Model {
    /// Loads and compiles an MJCF (or MJB-less XML) file. Errors carry MuJoCo's own message.
    pub fn from_xml(path: impl AsRef<Path>) -> Result<Model, MjError> {
        Self::from_xml_with(path, &SceneEdits::NONE)
    }

    /// Loads and compiles an MJCF file with compile-time `edits` (MuJoCo 4 only,
    /// unless there is none).
    pub fn from_xml_with(path: impl AsRef<Path>, edits: &SceneEdits) -> Result<Model, MjError> {
        init()?;
        let path = path.as_ref();
        if !edits.is_none() && !engine::SCENE_EDITS {
            return Err(MjError::Unsupported {
                what: "the implicitfast integrator and body gravcomp".into(),
            });
        }
        if !path.is_file() {
            return Err(MjError::MissingFile { path: path.to_path_buf() });
        }
        let cpath = CString::new(path.to_string_lossy().as_bytes())
            .map_err(|_| MjError::Model(format!("path {} contains a NUL byte", path.display())))?;
        // mj_loadXML is not thread-safe: serialise loads.
        static LOAD_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = LOAD_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        // SAFETY: loads are serialised by LOAD_LOCK, held until the end of this function.
        let ptr = unsafe { engine::load_xml(&cpath, edits) }
            .map_err(|message| MjError::Load { path: path.to_path_buf(), message })?;
        // SAFETY: load_xml returned a non-null model, which nothing else holds.
        let sizes = sizes(unsafe { &*ptr });
        Ok(Model { ptr, sizes })
    }

    /// A deep copy (`mj_copyModel`), e.g. for one randomized domain.
    pub fn try_clone(&self) -> Result<Model, MjError> {
        // SAFETY: `self.ptr` is a valid model; a null destination makes MuJoCo allocate a new one.
        let ptr = unsafe { ffi::mj_copyModel(std::ptr::null_mut(), self.ptr) };
        if ptr.is_null() {
            return Err(MjError::Model("mj_copyModel failed".into()));
        }
        // mj_copyModel copies the sizes too.
        Ok(Model { ptr, sizes: Arc::clone(&self.sizes) })
    }

    /// Writes the compiled model as an MJB file (`mj_saveModel`; only the same MuJoCo
    /// version reads it back).
    pub fn save_mjb(&self, path: impl AsRef<Path>) -> Result<(), MjError> {
        let path = path.as_ref();
        let cpath = CString::new(path.to_string_lossy().as_bytes())
            .map_err(|_| MjError::Model(format!("path {} contains a NUL byte", path.display())))?;
        // mj_saveModel reports no error: judge by the file, so an old one must go first.
        let _ = std::fs::remove_file(path);
        // SAFETY: a valid model and a NUL-terminated path alive for the call; no buffer (null, 0).
        unsafe { ffi::mj_saveModel(self.ptr, cpath.as_ptr(), std::ptr::null_mut(), 0) };
        if path.is_file() {
            Ok(())
        } else {
            Err(MjError::Model(format!("mj_saveModel could not write {}", path.display())))
        }
    }

    /// A 64-bit content hash of the compiled model: FNV-1a of its MJB bytes
    /// (`mj_saveModel` into memory). Two processes that compiled the same scene with
    /// the same engine get the same hash; any difference in the object, the scene or
    /// the physics mode changes it. Planner and workers compare it in the handshake.
    pub fn content_hash(&self) -> u64 {
        // SAFETY: `self.ptr` is a valid model (owned by `self`, freed only in Drop).
        let size = unsafe { ffi::mj_sizeModel(self.ptr) }.max(0) as usize;
        let mut bytes = vec![0u8; size];
        // SAFETY: the buffer holds exactly the mj_sizeModel bytes mj_saveModel writes.
        unsafe { ffi::mj_saveModel(self.ptr, std::ptr::null(), bytes.as_mut_ptr().cast(), size as _) };
        let mut h = crate::checksum::Fnv1a::default();
        h.update(&bytes);
        h.finish()
    }

    /// Recomputes the model's derived constants (`mj_setConst`) after a
    /// parameter edit, using a scratch data at the model's default pose.
    pub fn set_const(&mut self) {
        let d = Data::new(self);
        // SAFETY: `d` was just made for this model, and `&mut self` makes the model's update exclusive.
        unsafe { ffi::mj_setConst(self.ptr, d.ptr) };
    }

    /// The raw model, for read access to fields without a wrapper.
    pub fn raw(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is non-null and owned by `self` until Drop; no `&mut` to it can
        // coexist with the returned borrow of `self`.
        unsafe { &*self.ptr }
    }

    pub(crate) fn as_ptr(&self) -> *const ffi::mjModel {
        self.ptr
    }

    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub fn na(&self) -> usize {
        self.raw().na as usize
    }
    pub fn nmocap(&self) -> usize {
        self.raw().nmocap as usize
    }
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    /// Physics time step (s).
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    /// Id of a named object, or a clear error naming what is missing.
    pub fn id(&self, kind: ObjType, name: &str) -> Result<usize, MjError> {
        let cname = CString::new(name).map_err(|_| MjError::Model("name contains NUL".into()))?;
        // SAFETY: a valid model, a known object type and a NUL-terminated name alive for the call.
        let id = unsafe { ffi::mj_name2id(self.ptr, kind.raw(), cname.as_ptr()) };
        if id < 0 {
            Err(MjError::MissingName { kind: kind.label(), name: name.to_string() })
        } else {
            Ok(id as usize)
        }
    }

    /// Name of object `id` of `kind` (empty if unnamed).
    pub fn name(&self, kind: ObjType, id: usize) -> String {
        // SAFETY: a valid model and a known type; MuJoCo returns null for an id out of range.
        let p = unsafe { ffi::mj_id2name(self.ptr, kind.raw(), id as c_int) };
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: a non-null name is a NUL-terminated string in the model's buffer, alive
            // while `self` is borrowed (and copied out here).
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    }

    slice_field!(body_pos, body_pos, f64, |m: &ffi::mjModel| 3 * m.nbody);
    slice_field!(body_mass, body_mass_mut, body_mass, f64, |m: &ffi::mjModel| m.nbody);
    slice_field!(body_inertia, body_inertia_mut, body_inertia, f64, |m: &ffi::mjModel| 3 * m.nbody);
    // Indices and types (which address memory): read-only.
    slice_field!(body_parentid, body_parentid, c_int, |m: &ffi::mjModel| m.nbody);
    slice_field!(body_jntadr, body_jntadr, c_int, |m: &ffi::mjModel| m.nbody);
    slice_field!(body_jntnum, body_jntnum, c_int, |m: &ffi::mjModel| m.nbody);
    slice_field!(body_mocapid, body_mocapid, c_int, |m: &ffi::mjModel| m.nbody);
    slice_field!(jnt_type, jnt_type, c_int, |m: &ffi::mjModel| m.njnt);
    slice_field!(jnt_qposadr, jnt_qposadr, c_int, |m: &ffi::mjModel| m.njnt);
    slice_field!(jnt_dofadr, jnt_dofadr, c_int, |m: &ffi::mjModel| m.njnt);
    slice_field!(geom_bodyid, geom_bodyid, c_int, |m: &ffi::mjModel| m.ngeom);
    slice_field!(geom_friction, geom_friction_mut, geom_friction, f64, |m: &ffi::mjModel| 3 * m.ngeom);
    slice_field!(dof_damping, dof_damping_mut, dof_damping, f64, |m: &ffi::mjModel| m.nv);
    slice_field!(dof_frictionloss, dof_frictionloss_mut, dof_frictionloss, f64, |m: &ffi::mjModel| m.nv);

    /// Whether joint `j` is a free joint.
    pub fn is_free_joint(&self, j: usize) -> bool {
        self.jnt_type()[j] == engine::JNT_FREE
    }
    /// `mjModel::body_gravcomp` (0 on MuJoCo 2.2.2, which has no gravcomp).
    pub fn body_gravcomp(&self, body: usize) -> f64 {
        engine::body_gravcomp(self, body)
    }
    /// Whether the model integrates with `implicitfast` (MuJoCo 4 only).
    pub fn is_implicitfast(&self) -> bool {
        engine::is_implicitfast(self.raw())
    }
    /// State MuJoCo keeps that the task's flat state does not capture (history,
    /// plugins, equality activation, user data); must be 0 for exact restores.
    pub fn uncaptured_state_len(&self) -> usize {
        engine::uncaptured_state_len(self)
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: the model is owned by `self` and freed only here, once; no borrow outlives `self`.
        unsafe { ffi::mj_deleteModel(self.ptr) }
    }
}

/// An owned `mjData` for one model. It steps only with a model of the sizes it was
/// made for (that model, a copy of it, or the same scene loaded again): the
/// methods that take a model panic otherwise.
pub struct Data {
    /// Non-null, owned: from mj_makeData, freed only in `Drop`.
    ptr: *mut ffi::mjData,
    /// The sizes of the model it was made for.
    sizes: Arc<[i64]>,
    nq: usize,
    nv: usize,
    nu: usize,
    na: usize,
    nmocap: usize,
    nbody: usize,
    nsite: usize,
}

// SAFETY: an mjData is plain memory owned by this value; moving it to another
// thread is fine, sharing it is not (no Sync).
unsafe impl Send for Data {}

macro_rules! data_slice {
    ($name:ident, $name_mut:ident, $field:ident, $len:ident, $mul:expr) => {
        #[doc = concat!("`mjData::", stringify!($field), "`.")]
        pub fn $name(&self) -> &[f64] {
            // SAFETY: mj_makeData pointed the array into the data's buffer (non-null, aligned,
            // even when empty) with `$len * $mul` values for the model it was made for.
            unsafe { std::slice::from_raw_parts((*self.ptr).$field, self.$len * $mul) }
        }
        #[doc = concat!("Mutable `mjData::", stringify!($field), "`.")]
        pub fn $name_mut(&mut self) -> &mut [f64] {
            // SAFETY: as for the read-only slice, and `&mut self` makes the access exclusive.
            unsafe { std::slice::from_raw_parts_mut((*self.ptr).$field, self.$len * $mul) }
        }
    };
}

impl Data {
    /// Allocates data for `model` (`mj_makeData`), at the model's default pose.
    pub fn new(model: &Model) -> Data {
        // SAFETY: `model` is a valid model; MuJoCo allocates a new data for it.
        let ptr = unsafe { ffi::mj_makeData(model.as_ptr()) };
        assert!(!ptr.is_null(), "mj_makeData failed: out of memory");
        let m = model.raw();
        Data {
            ptr,
            sizes: Arc::clone(&model.sizes),
            nq: m.nq as usize,
            nv: m.nv as usize,
            nu: m.nu as usize,
            na: m.na as usize,
            nmocap: m.nmocap as usize,
            nbody: m.nbody as usize,
            nsite: m.nsite as usize,
        }
    }

    /// The raw data, for fields without a wrapper.
    pub fn raw(&self) -> &ffi::mjData {
        // SAFETY: the pointer is non-null and owned by `self` until Drop; no `&mut` to it can
        // coexist with the returned borrow of `self`.
        unsafe { &*self.ptr }
    }

    /// Whether `model` has the sizes this data was made for, so that it may step it.
    pub fn fits(&self, model: &Model) -> bool {
        Arc::ptr_eq(&self.sizes, &model.sizes) || self.sizes == model.sizes
    }

    /// Panics unless [`Data::fits`] `model`: MuJoCo would index this data by its sizes.
    fn check(&self, model: &Model) {
        assert!(self.fits(model), "this mjData was made for a model of other sizes than the one given");
    }

    pub fn time(&self) -> f64 {
        self.raw().time
    }
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: the data is valid and owned by `self`; `&mut self` makes the write exclusive.
        unsafe { (*self.ptr).time = t }
    }

    data_slice!(qpos, qpos_mut, qpos, nq, 1);
    data_slice!(qvel, qvel_mut, qvel, nv, 1);
    data_slice!(act, act_mut, act, na, 1);
    data_slice!(ctrl, ctrl_mut, ctrl, nu, 1);
    data_slice!(qacc_warmstart, qacc_warmstart_mut, qacc_warmstart, nv, 1);
    data_slice!(qfrc_applied, qfrc_applied_mut, qfrc_applied, nv, 1);
    data_slice!(qfrc_bias, qfrc_bias_mut, qfrc_bias, nv, 1);
    data_slice!(xfrc_applied, xfrc_applied_mut, xfrc_applied, nbody, 6);
    data_slice!(mocap_pos, mocap_pos_mut, mocap_pos, nmocap, 3);
    data_slice!(mocap_quat, mocap_quat_mut, mocap_quat, nmocap, 4);
    data_slice!(xpos, xpos_mut, xpos, nbody, 3);
    data_slice!(xquat, xquat_mut, xquat, nbody, 4);
    data_slice!(xmat, xmat_mut, xmat, nbody, 9);
    data_slice!(site_xpos, site_xpos_mut, site_xpos, nsite, 3);
    data_slice!(site_xmat, site_xmat_mut, site_xmat, nsite, 9);

    /// Number of active contacts after the last step.
    pub fn ncon(&self) -> usize {
        self.raw().ncon as usize
    }

    /// The geom pairs `(geom1, geom2)` of the active contacts (`contact[..ncon]`).
    pub fn contact_geoms(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let d = self.raw();
        (0..self.ncon()).map(move |i| {
            // SAFETY: MuJoCo keeps `ncon` valid contacts at `contact`, unchanged while `self` is
            // borrowed (stepping needs `&mut self`).
            let c = unsafe { &*d.contact.add(i) };
            (c.geom1 as usize, c.geom2 as usize)
        })
    }

    /// `mj_step`: one full physics step.
    pub fn step(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_step(model.as_ptr(), self.ptr) }
    }
    /// `mj_step1`: position/velocity stages (fills `qfrc_bias`), before controls are set.
    pub fn step1(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_step1(model.as_ptr(), self.ptr) }
    }
    /// `mj_step2`: force stages and integration, after controls are set.
    pub fn step2(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_step2(model.as_ptr(), self.ptr) }
    }
    /// `mj_forward`: all derived quantities for the current state.
    pub fn forward(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_forward(model.as_ptr(), self.ptr) }
    }
    /// `mj_kinematics`: body and site poses for the current `qpos` and `mocap_*`.
    pub fn kinematics(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_kinematics(model.as_ptr(), self.ptr) }
    }
    /// `mj_resetData`: back to the model's default state.
    pub fn reset(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: a valid model, and this data (exclusive through `&mut self`) has its sizes (checked).
        unsafe { ffi::mj_resetData(model.as_ptr(), self.ptr) }
    }

    /// Translational Jacobian (3 x nv, row-major) of a site's position (`mj_jacSite`);
    /// body poses must be current.
    pub fn jac_site(&mut self, model: &Model, site: usize, jacp: &mut [f64]) {
        assert_eq!(jacp.len(), 3 * self.nv, "jacobian buffer must be 3 x nv");
        assert!(site < self.nsite, "site {site} out of range ({} sites)", self.nsite);
        self.check(model);
        // SAFETY: data of the model's sizes (checked), an existing site, and a 3 x nv buffer
        // for jacp (asserted); MuJoCo skips the rotational Jacobian when it is null.
        unsafe {
            ffi::mj_jacSite(model.as_ptr(), self.ptr, jacp.as_mut_ptr(), std::ptr::null_mut(), site as c_int)
        }
    }

    /// Total count of divergence warnings (bad qpos/qvel/qacc) so far.
    pub fn divergence_count(&self) -> i64 {
        let w = &self.raw().warning;
        // MuJoCo then silently calls `mj_resetData`: check after every step.
        engine::DIVERGENCE_WARNINGS.iter().map(|&i| w[i].number as i64).sum()
    }

    /// Clears MuJoCo's warning counters.
    pub fn clear_warnings(&mut self) {
        // SAFETY: the data is valid and owned by `self`; `&mut self` makes the writes exclusive.
        unsafe {
            for w in (*self.ptr).warning.iter_mut() {
                w.number = 0;
                w.lastinfo = 0;
            }
        }
    }

    /// True if the simulation diverged since the last [`Data::clear_warnings`].
    pub fn diverged(&self) -> bool {
        self.divergence_count() > 0
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: the data is owned by `self` and freed only here, once; no borrow outlives `self`.
        unsafe { ffi::mj_deleteData(self.ptr) }
    }
}

/// The MuJoCo version string reported by the loaded library (e.g. `2.2.2`, `4.1.0`).
pub fn version_string() -> String {
    // SAFETY: mj_versionString returns a static NUL-terminated string.
    unsafe { CStr::from_ptr(ffi::mj_versionString()) }.to_string_lossy().into_owned()
}

/// The engine this build runs, e.g. `MuJoCo 4.1.0`: what `pgcem --version`,
/// `summary.json`, the MCAP header and the planner-worker handshake report.
pub fn engine_version() -> String {
    format!("MuJoCo {}", version_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A free body with `geoms` spheres (nq = 7, nv = 6 whatever `geoms`) and a site.
    fn scene(dir: &Path, name: &str, geoms: usize) -> Model {
        let geoms: String =
            (0..geoms).map(|i| format!(r#"<geom type="sphere" size="0.1" pos="{i} 0 0"/>"#)).collect();
        let xml = format!(
            r#"<mujoco><worldbody><site name="s" pos="0 0 1"/><body pos="0 0 1"><freejoint/>{geoms}</body></worldbody></mujoco>"#
        );
        let path = dir.join(name);
        std::fs::write(&path, xml).unwrap();
        Model::from_xml(&path).unwrap()
    }

    #[test]
    fn sizes_run_from_nq_to_nbuffer() {
        let dir = tempfile::tempdir().unwrap();
        let m = scene(dir.path(), "one.xml", 1);
        let s = sizes(m.raw());
        assert_eq!(s.len(), engine::SIZE_FIELDS);
        assert_eq!(s[0], m.nq() as i64);
        assert_eq!(s[1], m.nv() as i64);
        assert_eq!(*s.last().unwrap(), i64::from(m.raw().nbuffer));
    }

    #[test]
    fn data_fits_models_of_its_sizes_only() {
        let dir = tempfile::tempdir().unwrap();
        let one = scene(dir.path(), "one.xml", 1);
        let again = scene(dir.path(), "again.xml", 1);
        let three = scene(dir.path(), "three.xml", 3);
        let mut d = Data::new(&one);
        assert!(d.fits(&one) && d.fits(&one.try_clone().unwrap()) && d.fits(&again));
        // The same nq and nv, but other geom arrays: stepping would write past them.
        assert_eq!((three.nq(), three.nv()), (one.nq(), one.nv()));
        assert!(!d.fits(&three));
        d.step(&again);
        assert!(!d.diverged());
    }

    #[test]
    #[should_panic(expected = "made for a model of other sizes")]
    fn stepping_with_a_model_of_other_sizes_panics() {
        let dir = tempfile::tempdir().unwrap();
        let one = scene(dir.path(), "one.xml", 1);
        let three = scene(dir.path(), "three.xml", 3);
        Data::new(&one).step(&three);
    }

    #[test]
    #[should_panic(expected = "the data was made for a model of other sizes")]
    fn geom_poses_of_a_model_of_other_sizes_panics() {
        let dir = tempfile::tempdir().unwrap();
        let one = scene(dir.path(), "one.xml", 1);
        let three = scene(dir.path(), "three.xml", 3);
        crate::task::scene::geom_poses(&three, &Data::new(&one));
    }

    #[test]
    #[should_panic(expected = "site 1 out of range")]
    fn jacobian_of_a_site_out_of_range_panics() {
        let dir = tempfile::tempdir().unwrap();
        let m = scene(dir.path(), "one.xml", 1);
        let mut d = Data::new(&m);
        d.forward(&m);
        let mut jacp = vec![0.0; 3 * m.nv()];
        d.jac_site(&m, 0, &mut jacp);
        d.jac_site(&m, 1, &mut jacp);
    }
}
