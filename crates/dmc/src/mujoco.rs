//! The bridge to MuJoCo's C library: a compiled model and its simulation data, with the handful of
//! functions the tasks need (load, reset, forward, step) and access to the arrays they read.
//!
//! Struct fields are reached through src/shim.c, compiled against the installed headers, so nothing
//! here depends on MuJoCo's struct layouts; the C functions are declared below by hand.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::Path;
use std::ptr::NonNull;
use std::sync::Once;

/// The MuJoCo release the golden episodes and the task files were made with (4.0.1).
pub const MUJOCO_VERSION: c_int = 4_000_001;

#[repr(C)]
struct MjModel {
    _opaque: [u8; 0],
}

#[repr(C)]
struct MjData {
    _opaque: [u8; 0],
}

extern "C" {
    fn mj_loadXML(
        filename: *const c_char,
        vfs: *const c_void,
        error: *mut c_char,
        error_size: c_int,
    ) -> *mut MjModel;
    fn mj_deleteModel(m: *mut MjModel);
    fn mj_makeData(m: *const MjModel) -> *mut MjData;
    fn mj_deleteData(d: *mut MjData);
    fn mj_resetData(m: *const MjModel, d: *mut MjData);
    fn mj_forward(m: *const MjModel, d: *mut MjData);
    fn mj_step(m: *const MjModel, d: *mut MjData);
    fn mj_step1(m: *const MjModel, d: *mut MjData);
    fn mj_name2id(m: *const MjModel, object_type: c_int, name: *const c_char) -> c_int;
    fn mj_version() -> c_int;

    fn ff_count(m: *const MjModel, which: c_int) -> c_int;
    fn ff_array(
        m: *const MjModel,
        d: *mut MjData,
        which: c_int,
        rows: *mut c_int,
        cols: *mut c_int,
    ) -> *mut f64;
    fn ff_int(m: *const MjModel, which: c_int, index: c_int) -> c_int;
    fn ff_object_type(which: c_int) -> c_int;
    fn ff_joint_kind(jnt_type: c_int) -> c_int;
    fn ff_timestep(m: *const MjModel) -> f64;
    fn ff_time(d: *const MjData) -> f64;
    fn ff_set_time(d: *mut MjData, time: f64);
    fn ff_ncon(d: *const MjData) -> c_int;
    fn ff_header_version() -> c_int;
    fn ff_install_log_handler();
}

/// MuJoCo's log messages, forwarded from the shim's handler.
#[no_mangle]
extern "C" fn fragflow_dmc_log(level: c_int, subject: *const c_char) {
    // SAFETY: MuJoCo passes the NUL-terminated subject of its log message.
    let message = unsafe { CStr::from_ptr(subject) }.to_string_lossy();
    match level {
        2 => tracing::error!(target: "mujoco", "{message}"),
        1 => tracing::warn!(target: "mujoco", "{message}"),
        _ => tracing::debug!(target: "mujoco", "{message}"),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    #[error("MuJoCo {found} is loaded, but fragflow-dmc was built for 4.0.1 (headers {header}): re-run scripts/bootstrap.sh")]
    Version { found: c_int, header: c_int },
    #[error("MuJoCo could not load {path}: {message}")]
    Load { path: String, message: String },
    #[error("MuJoCo could not allocate the simulation data of {0}")]
    Data(String),
    #[error("the model has no {kind} named {name:?}")]
    Name { kind: &'static str, name: String },
}

/// An array field of the model or of the data (mirrors the enum in src/shim.c).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    Qpos,
    Qvel,
    Act,
    Ctrl,
    QaccWarmstart,
    Sensordata,
    Xpos,
    Xmat,
    Xipos,
    GeomXpos,
    SiteXpos,
    GeomPos,
    GeomSize,
    SiteSize,
    DofDamping,
    JntRange,
}

impl Field {
    /// The model fields a task's reset may overwrite, by their MjModel names (the golden files'
    /// `model_overrides`), with the kind of object that names their rows.
    pub fn model_field(name: &str) -> Option<(Field, Object)> {
        Some(match name {
            "geom_pos" => (Field::GeomPos, Object::Geom),
            "geom_size" => (Field::GeomSize, Object::Geom),
            "site_size" => (Field::SiteSize, Object::Site),
            // A degree of freedom is named by its joint (a hinge or a slide has one).
            "dof_damping" => (Field::DofDamping, Object::Joint),
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Copy)]
enum IntField {
    JntType,
    JntLimited,
    JntQposadr,
    JntDofadr,
    SensorAdr,
    SensorDim,
}

/// A count of the model (mirrors the enum in src/shim.c).
#[derive(Debug, Clone, Copy)]
pub enum Count {
    Nq,
    Nv,
    Nu,
    Na,
    Nbody,
    Njnt,
    Ngeom,
    Nsite,
    Nsensor,
    Nsensordata,
}

/// The kinds of named object the tasks look up (mirrors the enum in src/shim.c).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Object {
    Body,
    Joint,
    Geom,
    Site,
    Sensor,
}

impl Object {
    fn label(self) -> &'static str {
        match self {
            Object::Body => "body",
            Object::Joint => "joint",
            Object::Geom => "geom",
            Object::Site => "site",
            Object::Sensor => "sensor",
        }
    }
}

/// MuJoCo's joint types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    Free,
    Ball,
    Slide,
    Hinge,
}

/// A joint as the reset randomisers see it.
#[derive(Debug, Clone, Copy)]
pub struct Joint {
    pub kind: JointType,
    pub limited: bool,
    pub range: [f64; 2],
    pub qpos_address: usize,
    pub dof_address: usize,
}

/// A compiled model with its data: one simulation. Owns both and frees them on drop.
pub struct Physics {
    model: NonNull<MjModel>,
    data: NonNull<MjData>,
}

// SAFETY: a model and its data are plain memory owned by this value; MuJoCo keeps no reference to
// them between calls, so moving them to another thread is safe (they are not shared: no Sync).
unsafe impl Send for Physics {}

impl Drop for Physics {
    fn drop(&mut self) {
        // SAFETY: both pointers came from mj_loadXML / mj_makeData and are freed once, here.
        unsafe {
            mj_deleteData(self.data.as_ptr());
            mj_deleteModel(self.model.as_ptr());
        }
    }
}

fn install_log_handler() {
    static ONCE: Once = Once::new();
    // SAFETY: sets a process-wide function pointer once, before any model is loaded.
    ONCE.call_once(|| unsafe { ff_install_log_handler() });
}

/// The version of the loaded library, checked against the headers the shim was compiled with.
pub fn check_version() -> Result<(), MujocoError> {
    // SAFETY: plain getters without arguments.
    let (found, header) = unsafe { (mj_version(), ff_header_version()) };
    if found != MUJOCO_VERSION || header != MUJOCO_VERSION {
        return Err(MujocoError::Version { found, header });
    }
    Ok(())
}

impl Physics {
    /// Compiles an MJCF file (its includes resolve relative to it) into a fresh simulation.
    pub fn from_xml(path: &Path) -> Result<Physics, MujocoError> {
        install_log_handler();
        check_version()?;
        let shown = path.display().to_string();
        let c_path =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| MujocoError::Load {
                path: shown.clone(),
                message: "the path contains a NUL byte".into(),
            })?;
        let mut error = vec![0 as c_char; 1000];
        // SAFETY: a NUL-terminated path, no virtual file system, and an error buffer of the given size.
        let model = unsafe {
            mj_loadXML(
                c_path.as_ptr(),
                std::ptr::null(),
                error.as_mut_ptr(),
                error.len() as c_int,
            )
        };
        let Some(model) = NonNull::new(model) else {
            // SAFETY: MuJoCo wrote a NUL-terminated message into the buffer.
            let message = unsafe { CStr::from_ptr(error.as_ptr()) }
                .to_string_lossy()
                .into_owned();
            return Err(MujocoError::Load {
                path: shown,
                message,
            });
        };
        // SAFETY: a valid model.
        let data = NonNull::new(unsafe { mj_makeData(model.as_ptr()) });
        let Some(data) = data else {
            // SAFETY: the model is ours and not yet owned by a Physics.
            unsafe { mj_deleteModel(model.as_ptr()) };
            return Err(MujocoError::Data(shown));
        };
        Ok(Physics { model, data })
    }

    fn m(&self) -> *const MjModel {
        self.model.as_ptr()
    }

    fn d(&self) -> *mut MjData {
        self.data.as_ptr()
    }

    pub fn count(&self, which: Count) -> usize {
        // SAFETY: a valid model; the shim returns the count of a known field.
        unsafe { ff_count(self.m(), which as c_int) }.max(0) as usize
    }

    /// The field's array and its row length.
    fn raw(&self, field: Field) -> (*mut f64, usize, usize) {
        let (mut rows, mut cols) = (0, 0);
        // SAFETY: a valid model and data; the shim returns the field's pointer and shape.
        let ptr = unsafe { ff_array(self.m(), self.d(), field as c_int, &mut rows, &mut cols) };
        (ptr, rows.max(0) as usize, cols.max(0) as usize)
    }

    /// A whole array field, row-major (rows × row length).
    pub fn array(&self, field: Field) -> &[f64] {
        let (ptr, rows, cols) = self.raw(field);
        if ptr.is_null() || rows * cols == 0 {
            return &[];
        }
        // SAFETY: MuJoCo allocated rows × cols doubles for the field; the borrow of self keeps the
        // model and data alive and no &mut borrow can coexist.
        unsafe { std::slice::from_raw_parts(ptr, rows * cols) }
    }

    pub fn array_mut(&mut self, field: Field) -> &mut [f64] {
        let (ptr, rows, cols) = self.raw(field);
        if ptr.is_null() || rows * cols == 0 {
            return &mut [];
        }
        // SAFETY: as in `array`, with the exclusive borrow of self.
        unsafe { std::slice::from_raw_parts_mut(ptr, rows * cols) }
    }

    /// Row `row` of a field with rows of `width` elements (3 for positions, 9 for matrices).
    pub fn row(&self, field: Field, row: usize) -> &[f64] {
        let (_, _, cols) = self.raw(field);
        &self.array(field)[row * cols..(row + 1) * cols]
    }

    pub fn row_mut(&mut self, field: Field, row: usize) -> &mut [f64] {
        let (_, _, cols) = self.raw(field);
        &mut self.array_mut(field)[row * cols..(row + 1) * cols]
    }

    /// The index of a named object.
    pub fn id(&self, object: Object, name: &str) -> Result<usize, MujocoError> {
        let missing = || MujocoError::Name {
            kind: object.label(),
            name: name.to_owned(),
        };
        let c_name = CString::new(name).map_err(|_| missing())?;
        // SAFETY: a valid model and a NUL-terminated name.
        let id = unsafe { mj_name2id(self.m(), ff_object_type(object as c_int), c_name.as_ptr()) };
        usize::try_from(id).map_err(|_| missing())
    }

    /// A named sensor's values: `(address, dimension)` into `sensordata`.
    pub fn sensor(&self, name: &str) -> Result<(usize, usize), MujocoError> {
        let id = self.id(Object::Sensor, name)? as c_int;
        // SAFETY: a valid sensor index.
        let (adr, dim) = unsafe {
            (
                ff_int(self.m(), IntField::SensorAdr as c_int, id),
                ff_int(self.m(), IntField::SensorDim as c_int, id),
            )
        };
        Ok((adr as usize, dim as usize))
    }

    /// Joint `index`: its type, limits and addresses in `qpos` and in `qvel`.
    pub fn joint(&self, index: usize) -> Joint {
        let j = index as c_int;
        let range = self.row(Field::JntRange, index);
        // SAFETY: a valid joint index.
        unsafe {
            let kind = match ff_joint_kind(ff_int(self.m(), IntField::JntType as c_int, j)) {
                0 => JointType::Free,
                1 => JointType::Ball,
                2 => JointType::Slide,
                _ => JointType::Hinge,
            };
            Joint {
                kind,
                limited: ff_int(self.m(), IntField::JntLimited as c_int, j) == 1,
                range: [range[0], range[1]],
                qpos_address: ff_int(self.m(), IntField::JntQposadr as c_int, j) as usize,
                dof_address: ff_int(self.m(), IntField::JntDofadr as c_int, j) as usize,
            }
        }
    }

    pub fn timestep(&self) -> f64 {
        // SAFETY: a valid model.
        unsafe { ff_timestep(self.m()) }
    }

    pub fn time(&self) -> f64 {
        // SAFETY: valid data.
        unsafe { ff_time(self.d()) }
    }

    pub fn set_time(&mut self, time: f64) {
        // SAFETY: valid data.
        unsafe { ff_set_time(self.d(), time) }
    }

    /// The number of contacts found by the last forward pass.
    pub fn contacts(&self) -> usize {
        // SAFETY: valid data.
        unsafe { ff_ncon(self.d()) }.max(0) as usize
    }

    /// `mj_resetData`: the model's initial state, zero time and controls.
    pub fn reset(&mut self) {
        // SAFETY: valid model and data.
        unsafe { mj_resetData(self.m(), self.d()) }
    }

    /// `mj_forward`: every derived quantity of the current state, without integrating.
    pub fn forward(&mut self) {
        // SAFETY: valid model and data.
        unsafe { mj_forward(self.m(), self.d()) }
    }

    /// dm_control's ("legacy") stepping: `n` full `mj_step`s, then `mj_step1`, so that positions,
    /// velocities and every pose and position/velocity sensor agree with the new state.
    pub fn step(&mut self, n: usize) {
        // SAFETY: valid model and data.
        unsafe {
            for _ in 0..n {
                mj_step(self.m(), self.d());
            }
            mj_step1(self.m(), self.d());
        }
    }
}
