//! A minimal, safe binding of MuJoCo 2.2 (Debian's `libmujoco-dev`), behind the `mujoco` feature.
//!
//! Rust never reads MuJoCo's structs: the C shim `trainer/csrc/pucl_mujoco.c` (compiled by
//! `build.rs` against the installed headers) exposes plain functions, so no struct offset is
//! hard-coded here. The shim also replaces MuJoCo's fatal-error handler (which calls `exit`) by one
//! that jumps back into the shim, so every engine error becomes a [`MujocoError`].
//!
//! [`Model`] is immutable after loading and shared between threads; simulation scratch space
//! (`mjData`) comes from a mutex-guarded pool, one per concurrent caller, and is reset before every
//! use, so [`Model::step_state`] is a pure function of its inputs. The reset clears only what
//! `mj_step` reads (the shim's `pucl_reset`), bit-identical in effect to `mj_resetData`
//! ([`Model::step_state_full_reset`]) and much cheaper than clearing the whole buffer.

use std::ffi::{c_char, c_int, CStr, CString};
use std::sync::{Mutex, Once};

mod ffi {
    use std::ffi::{c_char, c_int};

    /// `mjModel` (opaque).
    #[repr(C)]
    pub struct MjModel {
        _private: [u8; 0],
    }
    /// `mjData` (opaque).
    #[repr(C)]
    pub struct MjData {
        _private: [u8; 0],
    }

    pub const OK: c_int = 0;
    pub const ENGINE_ERROR: c_int = 1;
    pub const UNSTABLE: c_int = 2;

    extern "C" {
        pub fn pucl_mj_header_version() -> c_int;
        pub fn pucl_mj_library_version() -> c_int;
        pub fn pucl_mj_install_handlers();
        pub fn pucl_mj_last_error() -> *const c_char;
        pub fn pucl_mj_load_xml(
            xml: *const c_char,
            err: *mut c_char,
            err_size: c_int,
        ) -> *mut MjModel;
        pub fn pucl_mj_delete_model(m: *mut MjModel);
        pub fn pucl_mj_nq(m: *const MjModel) -> c_int;
        pub fn pucl_mj_nv(m: *const MjModel) -> c_int;
        pub fn pucl_mj_nu(m: *const MjModel) -> c_int;
        pub fn pucl_mj_na(m: *const MjModel) -> c_int;
        pub fn pucl_mj_nbody(m: *const MjModel) -> c_int;
        pub fn pucl_mj_timestep(m: *const MjModel) -> f64;
        pub fn pucl_mj_qpos0(m: *const MjModel, out: *mut f64);
        pub fn pucl_mj_ctrlrange(m: *const MjModel, out: *mut f64) -> c_int;
        pub fn pucl_mj_make_data(m: *const MjModel) -> *mut MjData;
        pub fn pucl_mj_delete_data(d: *mut MjData);
        pub fn pucl_mj_step_state(
            m: *const MjModel,
            d: *mut MjData,
            qpos: *const f64,
            qvel: *const f64,
            ctrl: *const f64,
            nstep: c_int,
            qpos_out: *mut f64,
            qvel_out: *mut f64,
            cfrc_ext_out: *mut f64,
            full_reset: c_int,
            warning: *mut c_int,
        ) -> c_int;
        pub fn pucl_mj_raise_error(msg: *const c_char) -> c_int;
    }
}

/// What can go wrong in MuJoCo.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MujocoError {
    /// The MuJoCo library loaded at run time is not the version the shim was compiled against.
    #[error("MuJoCo library version {library} does not match the headers the trainer was built with ({header})")]
    VersionMismatch {
        /// `mjVERSION_HEADER` at build time.
        header: i32,
        /// `mj_version()` at run time.
        library: i32,
    },
    /// The model XML did not compile (the message is MuJoCo's).
    #[error("MuJoCo cannot load the model: {0}")]
    Load(String),
    /// The model compiled but is not the one the caller needs (wrong dimensions, no control range).
    #[error("MuJoCo model: {0}")]
    WrongModel(String),
    /// MuJoCo raised an error (`mju_error`), e.g. out of memory in `mj_makeData`.
    #[error("MuJoCo error: {0}")]
    Engine(String),
    /// The simulation became unstable: MuJoCo flagged a bad number, or the state reached is not
    /// finite.
    #[error("MuJoCo simulation unstable: {0}")]
    Unstable(String),
    /// The inputs have the wrong length.
    #[error("MuJoCo input: {0}")]
    BadInput(String),
}

struct DataPtr(*mut ffi::MjData);
// SAFETY: an mjData is plain memory; the pool hands each one to a single user at a time.
unsafe impl Send for DataPtr {}

/// A compiled MuJoCo model plus a pool of simulation scratch buffers. `Send + Sync`.
pub struct Model {
    raw: *mut ffi::MjModel,
    pool: Mutex<Vec<DataPtr>>,
    nq: usize,
    nv: usize,
    nu: usize,
    nbody: usize,
}

// SAFETY: the mjModel is never written after loading (MuJoCo only reads it during simulation), and
// every mjData is used by one thread at a time (taken from and returned to the mutex-guarded pool).
unsafe impl Send for Model {}
unsafe impl Sync for Model {}

static HANDLERS: Once = Once::new();

fn install_handlers() -> Result<(), MujocoError> {
    HANDLERS.call_once(|| unsafe { ffi::pucl_mj_install_handlers() });
    let (header, library) = unsafe {
        (
            ffi::pucl_mj_header_version(),
            ffi::pucl_mj_library_version(),
        )
    };
    if header != library {
        return Err(MujocoError::VersionMismatch { header, library });
    }
    Ok(())
}

fn last_error() -> String {
    unsafe { CStr::from_ptr(ffi::pucl_mj_last_error()) }
        .to_string_lossy()
        .into_owned()
}

/// MuJoCo's version as `mj_version()` reports it (222 for 2.2.2).
pub fn library_version() -> i32 {
    unsafe { ffi::pucl_mj_library_version() }
}

/// Raises an engine error through `mju_error` (tests of the error path: the process must not exit).
pub fn raise_error_for_test(message: &str) -> Result<(), MujocoError> {
    install_handlers()?;
    let msg =
        CString::new(message).map_err(|_| MujocoError::BadInput("message contains NUL".into()))?;
    match unsafe { ffi::pucl_mj_raise_error(msg.as_ptr()) } {
        ffi::OK => Ok(()),
        _ => Err(MujocoError::Engine(last_error())),
    }
}

impl Model {
    /// Compiles a model from MJCF XML text.
    pub fn from_xml(xml: &str) -> Result<Model, MujocoError> {
        install_handlers()?;
        let text = CString::new(xml)
            .map_err(|_| MujocoError::Load("the XML contains a NUL byte".into()))?;
        let mut err = vec![0 as c_char; 1024];
        let raw =
            unsafe { ffi::pucl_mj_load_xml(text.as_ptr(), err.as_mut_ptr(), err.len() as c_int) };
        if raw.is_null() {
            let msg = unsafe { CStr::from_ptr(err.as_ptr()) }.to_string_lossy();
            return Err(MujocoError::Load(
                msg.split_whitespace().collect::<Vec<_>>().join(" "),
            ));
        }
        let (nq, nv, nu, na, nbody) = unsafe {
            (
                ffi::pucl_mj_nq(raw),
                ffi::pucl_mj_nv(raw),
                ffi::pucl_mj_nu(raw),
                ffi::pucl_mj_na(raw),
                ffi::pucl_mj_nbody(raw),
            )
        };
        let model = Model {
            raw,
            pool: Mutex::new(Vec::new()),
            nq: nq as usize,
            nv: nv as usize,
            nu: nu as usize,
            nbody: nbody as usize,
        };
        if na != 0 {
            // Actuator activations would be state that the (qpos, qvel) vector does not hold.
            return Err(MujocoError::WrongModel(format!(
                "{na} actuator activations (stateful actuators are not supported)"
            )));
        }
        Ok(model)
    }

    /// Number of position coordinates.
    pub fn nq(&self) -> usize {
        self.nq
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.nv
    }
    /// Number of actuators.
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Number of bodies, the world body included (the rows of `cfrc_ext`).
    pub fn nbody(&self) -> usize {
        self.nbody
    }
    /// The simulation timestep in seconds.
    pub fn timestep(&self) -> f64 {
        unsafe { ffi::pucl_mj_timestep(self.raw) }
    }
    /// The reference configuration `qpos0`.
    pub fn qpos0(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.nq];
        unsafe { ffi::pucl_mj_qpos0(self.raw, out.as_mut_ptr()) };
        out
    }
    /// `(low, high)` of each actuator's control, or `None` if any control is unlimited.
    pub fn ctrl_range(&self) -> Option<Vec<(f64, f64)>> {
        let mut out = vec![0.0; 2 * self.nu];
        let limited = unsafe { ffi::pucl_mj_ctrlrange(self.raw, out.as_mut_ptr()) };
        (limited != 0).then(|| out.chunks_exact(2).map(|p| (p[0], p[1])).collect())
    }

    fn take_data(&self) -> Result<DataPtr, MujocoError> {
        if let Some(d) = self.pool.lock().unwrap_or_else(|p| p.into_inner()).pop() {
            return Ok(d);
        }
        let d = unsafe { ffi::pucl_mj_make_data(self.raw) };
        if d.is_null() {
            return Err(MujocoError::Engine(last_error()));
        }
        Ok(DataPtr(d))
    }

    fn give_back(&self, d: DataPtr) {
        self.pool.lock().unwrap_or_else(|p| p.into_inner()).push(d);
    }

    /// Simulates `nstep` timesteps from `(qpos, qvel)` with the controls `ctrl` held constant and
    /// writes the state reached into `(qpos_out, qvel_out)`.
    ///
    /// Pure: the scratch `mjData` is reset first (time 0, no solver warm start), so equal inputs give
    /// bit-identical outputs on any thread. Non-finite inputs or a simulation that MuJoCo flags as
    /// diverging give [`MujocoError::Unstable`]; the outputs are then unspecified.
    pub fn step_state(
        &self,
        qpos: &[f64],
        qvel: &[f64],
        ctrl: &[f64],
        nstep: usize,
        qpos_out: &mut [f64],
        qvel_out: &mut [f64],
    ) -> Result<(), MujocoError> {
        self.step_state_with_contact(qpos, qvel, ctrl, nstep, qpos_out, qvel_out, None)
    }

    /// [`step_state`](Self::step_state) that also writes MuJoCo's `cfrc_ext` of the last timestep
    /// into `cfrc_ext_out` (`nbody × 6`: the contact torque and force on each body, in MuJoCo's
    /// `[torque; force]` order, world body first) when it is given.
    ///
    /// MuJoCo 2.x computes `cfrc_ext` only in `mj_rnePostConstraint`, which `mj_step` skips unless a
    /// force sensor needs it (so Gym's Ant saw zeros there under mujoco-py 2.x); the shim calls it
    /// after the last timestep, from the constraint forces that timestep solved for.
    #[allow(clippy::too_many_arguments)]
    pub fn step_state_with_contact(
        &self,
        qpos: &[f64],
        qvel: &[f64],
        ctrl: &[f64],
        nstep: usize,
        qpos_out: &mut [f64],
        qvel_out: &mut [f64],
        cfrc_ext_out: Option<&mut [f64]>,
    ) -> Result<(), MujocoError> {
        self.step_impl(
            qpos,
            qvel,
            ctrl,
            nstep,
            qpos_out,
            qvel_out,
            cfrc_ext_out,
            false,
        )
    }

    /// [`step_state_with_contact`](Self::step_state_with_contact) with MuJoCo's own `mj_resetData`
    /// before the step instead of the shim's reset of only what `mj_step` reads: slower (it clears
    /// the whole `mjData` buffer), the reference that the fast reset must match bit for bit.
    #[allow(clippy::too_many_arguments)]
    pub fn step_state_full_reset(
        &self,
        qpos: &[f64],
        qvel: &[f64],
        ctrl: &[f64],
        nstep: usize,
        qpos_out: &mut [f64],
        qvel_out: &mut [f64],
        cfrc_ext_out: Option<&mut [f64]>,
    ) -> Result<(), MujocoError> {
        self.step_impl(
            qpos,
            qvel,
            ctrl,
            nstep,
            qpos_out,
            qvel_out,
            cfrc_ext_out,
            true,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn step_impl(
        &self,
        qpos: &[f64],
        qvel: &[f64],
        ctrl: &[f64],
        nstep: usize,
        qpos_out: &mut [f64],
        qvel_out: &mut [f64],
        cfrc_ext_out: Option<&mut [f64]>,
        full_reset: bool,
    ) -> Result<(), MujocoError> {
        if let Some(c) = &cfrc_ext_out {
            if c.len() != 6 * self.nbody {
                return Err(MujocoError::BadInput(format!(
                    "cfrc_ext_out has {} entries, the model has {} bodies × 6",
                    c.len(),
                    self.nbody
                )));
            }
        }
        let cfrc_ptr = cfrc_ext_out.map_or(std::ptr::null_mut(), |c| c.as_mut_ptr());
        let lengths = [
            (qpos.len(), self.nq),
            (qvel.len(), self.nv),
            (ctrl.len(), self.nu),
        ];
        let outs = [(qpos_out.len(), self.nq), (qvel_out.len(), self.nv)];
        if lengths.iter().chain(&outs).any(|(a, b)| a != b) {
            return Err(MujocoError::BadInput(format!(
                "qpos/qvel/ctrl/qpos_out/qvel_out lengths {}/{}/{}/{}/{}, model has nq {} nv {} nu {}",
                qpos.len(), qvel.len(), ctrl.len(), qpos_out.len(), qvel_out.len(), self.nq, self.nv, self.nu
            )));
        }
        if let Some(i) = ctrl.iter().position(|c| !c.is_finite()) {
            return Err(MujocoError::Unstable(format!("control {i} is not finite")));
        }
        let data = self.take_data()?;
        let mut warning: c_int = -1;
        let status = unsafe {
            ffi::pucl_mj_step_state(
                self.raw,
                data.0,
                qpos.as_ptr(),
                qvel.as_ptr(),
                ctrl.as_ptr(),
                nstep as c_int,
                qpos_out.as_mut_ptr(),
                qvel_out.as_mut_ptr(),
                cfrc_ptr,
                full_reset as c_int,
                &mut warning,
            )
        };
        let result = match status {
            ffi::OK => Ok(()),
            ffi::UNSTABLE => Err(MujocoError::Unstable(last_error())),
            ffi::ENGINE_ERROR => Err(MujocoError::Engine(last_error())),
            other => Err(MujocoError::Engine(format!("unknown shim status {other}"))),
        };
        if status == ffi::ENGINE_ERROR {
            // The mjData may be left inconsistent after an interrupted call: do not reuse it.
            unsafe { ffi::pucl_mj_delete_data(data.0) };
        } else {
            self.give_back(data);
        }
        result
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        let pool = std::mem::take(self.pool.get_mut().unwrap_or_else(|p| p.into_inner()));
        for d in pool {
            unsafe { ffi::pucl_mj_delete_data(d.0) };
        }
        unsafe { ffi::pucl_mj_delete_model(self.raw) };
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq)
            .field("nv", &self.nv)
            .field("nu", &self.nu)
            .field("nbody", &self.nbody)
            .finish()
    }
}
